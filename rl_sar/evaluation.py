"""The evaluation protocol of paper 6.4 and DESIGN.md: paired episodes, mission metrics, outputs, figures.

Per episode, from the evaluation seed and the episode's index: a new arena
(seed ``EVAL_ARENA_SEED_BASE + 1000 * seed + index``: neither a training nor a
validation arena); a start drawn within ``start_radius_m`` of the centre; a
victim at a distance drawn from ``victim_distance_m`` along the story's
direction with a lateral offset drawn from +-``victim_lateral_m``, clipped
inside the walls, never inside or touching an obstacle (it may be hidden
behind one). The planner is given the story and the start, never the victim.
Placement draws from its own rng (seed, index, direction), so every planner
(offline, llm, local, replay, none) sees the same arenas, starts and victims
for the same seed: the comparison is paired.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from rl_sar.config import EnvConfig
from rl_sar.dqn.checkpoint import checkpoint_env_config, load_checkpoint, load_policy
from rl_sar.dqn.network import NumpyGreedyPolicy
from rl_sar.env.sar_env import SAREnv
from rl_sar.env.world import VICTIM_RADIUS_M, World
from rl_sar.llm.directions import DIRECTIONS, parse_direction
from rl_sar.metrics import (EpisodeRecord, OccupancyGrid, shortest_path_length, summarize_episodes,
                            summarize_llm)
from rl_sar.mission import BoundaryOnly, MissionConfig, MissionController, MissionResult

logger = logging.getLogger(__name__)

EVAL_ARENA_SEED_BASE = 2**30
PLANNERS = ("offline", "llm", "local", "replay", "none")


def default_checkpoint() -> Path:
    """The checkpoint shipped inside the package (installed as package data)."""
    from importlib import resources
    return Path(str(resources.files("rl_sar") / "checkpoints" / "sar_dqn.pt"))


@dataclass(frozen=True)
class EvalConfig:
    """The placement of starts and victims (DESIGN.md, "Evaluation protocol")."""

    episodes: int = 20
    """Episodes per story (paper 6.4: 20), episodes."""
    seed: int = 0
    """Seed of the arenas and placements; the same seed gives every planner the same episodes."""
    start_radius_m: float = 10.0
    """Starts are drawn within this distance of the arena's centre, m."""
    victim_distance_m: tuple[float, float] = (15.0, 45.0)
    """Range of the victim's distance along the story's direction from the start, m."""
    victim_lateral_m: float = 8.0
    """The victim's offset across the direction is drawn from +-this, m."""
    victim_bounds_m: float = 48.0
    """Victims are clipped to |x|, |y| <= this (inside the walls), m."""
    victim_clearance_m: float = 0.3
    """Free space required around the victim's cylinder, m."""
    start_clearance_m: float = 0.5
    """Free space required around the drone's sphere at the start, m."""

    def __post_init__(self) -> None:
        if not isinstance(self.episodes, int) or self.episodes <= 0:
            raise ValueError(f"episodes must be an integer > 0, got {self.episodes!r}")
        lo, hi = self.victim_distance_m
        if not 0 < lo <= hi:
            raise ValueError(f"victim_distance_m must satisfy 0 < low <= high, got {self.victim_distance_m}")
        for name in ("start_radius_m", "victim_lateral_m", "victim_clearance_m", "start_clearance_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Episode:
    """One evaluation episode: where the arena, the start and the victim are."""

    index: int
    arena_seed: int
    start: tuple[float, float, float]
    victim: tuple[float, float]


def place_episode(world: World, direction: np.ndarray, index: int, arena_seed: int, cfg: EvalConfig,
                  direction_name: str, drone_radius: float = 0.3, altitude: float = 1.5) -> Episode:
    """Draw the start and the victim of episode ``index`` (see the module docstring)."""
    names = list(DIRECTIONS)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, index, names.index(direction_name)]))
    start = world.sample_free(rng, drone_radius + cfg.start_clearance_m, centre=(0.0, 0.0),
                              radius=cfg.start_radius_m)[0]
    d = np.asarray(direction, float)[:2]
    across = np.array([-d[1], d[0]])
    for _ in range(2000):
        dist = rng.uniform(*cfg.victim_distance_m)
        lateral = rng.uniform(-cfg.victim_lateral_m, cfg.victim_lateral_m)
        victim = np.clip(start + dist * d + lateral * across, -cfg.victim_bounds_m, cfg.victim_bounds_m)
        if world.clearance(victim)[()] > VICTIM_RADIUS_M + cfg.victim_clearance_m:
            return Episode(index, arena_seed, (float(start[0]), float(start[1]), altitude),
                           (float(victim[0]), float(victim[1])))
    raise RuntimeError(f"no free victim position for episode {index} in arena {arena_seed}")


def occupancy_grid(world: World) -> OccupancyGrid:
    """The flight-level obstacle map on a 1 m grid (for SPL, coverage and the plots)."""
    h = world.half_size
    return OccupancyGrid.from_shapes((-h, h, -h, h), 1.0, world.circles, world.rects)


# --------------------------------------------------------------------------------------------------
# Planners
# --------------------------------------------------------------------------------------------------

def make_planner(kind: str, out_dir: Path, *, llm_config=None, planner_config=None, cassette=None,
                 rng_seed: int = 0):
    """(planner, closer) for ``kind`` in PLANNERS; ``closer()`` releases what the planner holds."""
    from rl_sar.llm import CallLog, ChatClient, HTTPBackend, LLMConfig, Navigator, OfflinePlanner, PlannerConfig
    from rl_sar.llm.replay import ReplayBackend

    if kind not in PLANNERS:
        raise ValueError(f"unknown planner {kind!r}; choose one of {', '.join(PLANNERS)}")
    planner_config = planner_config or PlannerConfig()
    if kind == "none":
        return BoundaryOnly(planner_config.bounds_m, planner_config.altitude_m), (lambda: None)
    log = CallLog(out_dir / "llm_calls.jsonl")
    if kind == "offline":
        return Navigator(OfflinePlanner(), planner_config, log=log), (lambda: None)
    if kind == "replay":
        if not cassette:
            raise ValueError("--planner replay needs --cassette FILE (an llm_calls.jsonl)")
        if Path(cassette).resolve() == (out_dir / "llm_calls.jsonl").resolve():
            raise ValueError(f"--cassette {cassette} is the file this run writes; use another --out")
        return Navigator(ReplayBackend(cassette), planner_config, log=log), (lambda: None)
    if kind == "local":
        raise ValueError("the local planner is an llm planner on a server run_evaluation starts; "
                         "pass kind='llm' with that server's LLMConfig")
    llm_config = llm_config or LLMConfig()
    client = ChatClient(llm_config, rng=np.random.default_rng(rng_seed))
    backend = HTTPBackend(client)
    return Navigator(backend, planner_config, log=log), backend.close


# --------------------------------------------------------------------------------------------------
# Running an evaluation
# --------------------------------------------------------------------------------------------------

def mission_env_config(checkpoint_env: dict, mission: MissionConfig) -> EnvConfig:
    """The env the checkpoint was trained in, with the goal moving on and the mission's step budget."""
    base = checkpoint_env_config(checkpoint_env)
    return dataclasses.replace(base, terminate_on_goal=False, max_episode_steps=mission.max_steps)


def evaluate_story(story: str, planner, env: SAREnv, controller: MissionController, cfg: EvalConfig,
                   out_dir: Path, call_log=None, progress: bool = True, label: str = "") -> dict[str, Any]:
    """Run ``cfg.episodes`` missions of ``story`` and return the per-episode results."""
    from tqdm import tqdm

    if not isinstance(story, str) or not story.strip():
        raise ValueError(f"the story must be a non-empty text, got {story!r}")
    parse = parse_direction(story)
    direction = parse.direction
    episodes_out = []
    records = []
    grids = {}
    snapshots = out_dir / "snapshots"
    bar = tqdm(range(cfg.episodes), desc=label or direction, unit="ep", disable=not progress, dynamic_ncols=True)
    for i in bar:
        arena_seed = EVAL_ARENA_SEED_BASE + 1000 * cfg.seed + i
        env.reset(seed=arena_seed)
        world = env.world
        ep = place_episode(world, parse.vector, i, arena_seed, cfg, direction, env.config.drone_radius_m,
                           env.config.altitude_m)
        grid = occupancy_grid(world)
        grids[arena_seed] = np.asarray(grid.occupied)
        shortest = shortest_path_length(grid.inflate(env.config.drone_radius_m), ep.start[:2], ep.victim)
        if call_log is not None:
            call_log.episode = f"{direction}/{i}"
        result: MissionResult = controller.run(
            planner, story, ep.start, [ep.victim], arena_seed, grid=grid,
            snapshot_path=str(snapshots / f"{direction}_ep{i:02d}.png"))
        record = EpisodeRecord(outcome=result.outcome, time_to_rescue_s=result.time_to_rescue_s,
                               shortest_path_m=shortest, path_length_m=result.path_length_m,
                               coverage_ratio=result.coverage_ratio)
        records.append(record)
        line = {"episode": i, "story": story, "direction": direction, "arena_seed": arena_seed,
                "start": list(ep.start), "victim": list(ep.victim),
                "shortest_path_m": shortest if math.isfinite(shortest) else None, **result.to_json()}
        episodes_out.append(line)
        bar.set_postfix(outcome=result.outcome, steps=result.steps)
    return {"direction": direction, "direction_found": parse.found, "records": records, "episodes": episodes_out,
            "grids": grids}


def summarize(story: str, direction: str, planner_kind: str, records: Sequence[EpisodeRecord],
              nav_stats: Optional[dict], cfg: EvalConfig, mission: MissionConfig, extra: dict) -> dict:
    """metrics.json: every key of DESIGN.md's contract, plus what the numbers were measured on."""
    ep = summarize_episodes(records)
    stats = nav_stats or {"latencies_s": [], "outputs": 0, "hallucinations": 0, "hallucinations_by_rule": {},
                          "fallbacks": 0, "invalid_waypoints_executed": 0}
    llm = summarize_llm(stats["latencies_s"], stats["outputs"], stats["hallucinations"],
                        stats["hallucinations_by_rule"], stats["fallbacks"])
    metrics = {
        "story": story,
        "direction": direction,
        "planner": planner_kind,
        "episodes": ep["episodes"],
        "success_rate": ep["success_rate"],
        "collision_rate": ep["collision_rate"],
        "timeout_rate": ep["timeout_rate"],
        "abort_rate": ep["abort_rate"],
        "exhausted_rate": ep["exhausted_rate"],
        "mean_time_to_rescue_s": ep["mean_time_to_rescue_s"],
        "median_time_to_rescue_s": ep["median_time_to_rescue_s"],
        # Over all episodes, a victim not found counting as found at the end of the budget: a lower
        # bound that does not reward a planner for succeeding only on the easy episodes.
        "median_time_to_rescue_censored_s": float(np.median([
            r.time_to_rescue_s if r.success else mission.max_steps * extra.get("step_dt_s", 0.1) for r in records])),
        "rescues_found": ep["rescues_found"],
        "rescues_censored": ep["rescues_censored"],
        "spl": ep["spl"],
        "spl_episodes": ep["spl_episodes"],
        "coverage_ratio": ep["coverage_ratio"],
        "path_length_m": ep["path_length_m"],
        **llm,
        "llm_outputs": stats["outputs"],
        "invalid_waypoints_executed": stats["invalid_waypoints_executed"],
        "placement": dataclasses.asdict(cfg),
        "mission": dataclasses.asdict(mission),
        **extra,
    }
    if metrics["invalid_waypoints_executed"] != 0:
        raise AssertionError(f"{metrics['invalid_waypoints_executed']} invalid waypoints were executed")
    return metrics


RESULT_ROWS = (  # (metrics.json key, label, format): eval.py's table and scripts/results_table.py
    ("success_rate", "success rate", "{:.2f}"),
    ("collision_rate", "collision rate", "{:.2f}"),
    ("timeout_rate", "timeout rate", "{:.2f}"),
    ("abort_rate", "abort rate", "{:.2f}"),
    ("exhausted_rate", "boundary reached, not found", "{:.2f}"),
    ("mean_time_to_rescue_s", "mean time to rescue (s)", "{:.1f}"),
    ("median_time_to_rescue_s", "median time to rescue (s)", "{:.1f}"),
    ("median_time_to_rescue_censored_s", "median, not found = budget (s)", "{:.1f}"),
    ("rescues_censored", "not found (censored)", "{}"),
    ("spl", "SPL", "{:.3f}"),
    ("coverage_ratio", "coverage ratio", "{:.4f}"),
    ("path_length_m", "path length (m)", "{:.1f}"),
    ("llm_calls", "LLM calls", "{}"),
    ("llm_outputs", "LLM replies validated", "{}"),
    ("llm_latency_p50_s", "LLM latency p50 (s)", "{:.3f}"),
    ("llm_latency_p95_s", "LLM latency p95 (s)", "{:.3f}"),
    ("hallucination_rate", "hallucination rate", "{:.3f}"),
    ("fallbacks", "fallbacks", "{}"),
    ("invalid_waypoints_executed", "invalid waypoints executed", "{}"),
    ("wall_time_s", "wall time (s)", "{:.0f}"),
)


def format_table(columns: dict[str, dict]) -> str:
    """A plain-text table: one row per metric, one column per named metrics dict."""
    names = list(columns)
    width = max(len(label) for _, label, _ in RESULT_ROWS) + 2
    colw = max(12, *(len(n) + 2 for n in names))
    lines = ["metric".ljust(width) + "".join(n.rjust(colw) for n in names)]
    lines.append("-" * len(lines[0]))
    for key, label, fmt in RESULT_ROWS:
        cells = []
        for n in names:
            v = columns[n].get(key)
            cells.append(("-" if v is None else fmt.format(v)).rjust(colw))
        lines.append(label.ljust(width) + "".join(cells))
    return "\n".join(lines)


def run_evaluation(stories: Sequence[str], planner_kind: str, out_dir: str | Path, *,
                   checkpoint: Optional[str] = None, eval_config: EvalConfig = EvalConfig(),
                   mission_config: MissionConfig = MissionConfig(), llm_config=None, planner_config=None,
                   cassette: Optional[str] = None, local_model: Optional[str] = None, gui: bool = False,
                   progress: bool = True, figures: bool = True) -> dict[str, Any]:
    """Evaluate one planner on ``stories``; writes the ``--out`` directory and returns metrics.json's content."""
    from rl_sar.llm import PlannerConfig

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for story in stories:
        if not isinstance(story, str) or not story.strip():
            raise ValueError(f"the story must be a non-empty text, got {story!r}")
    if planner_kind not in PLANNERS:
        raise ValueError(f"unknown planner {planner_kind!r}; choose one of {', '.join(PLANNERS)}")
    ck_path = Path(checkpoint) if checkpoint else default_checkpoint()
    ck = load_checkpoint(ck_path)
    env_cfg = mission_env_config(ck["env_config"], mission_config)
    env = SAREnv(env_cfg, render_mode="human" if gui else None)
    net = load_policy(ck_path, int(np.prod(env.observation_space.shape)), int(env.action_space.n))
    planner_config = planner_config or PlannerConfig()
    for name in ("episodes.jsonl", "llm_calls.jsonl"):
        if (out_dir / name).exists():
            (out_dir / name).unlink()  # a rerun into the same --out starts these files afresh
    server = None
    try:
        if planner_kind == "local":
            from rl_sar.llm import LLMConfig
            from rl_sar.llm.local_server import LocalLLMServer
            server = LocalLLMServer(local_model, log_path=out_dir / "llm_server.log")
            server.start()
            # No API key goes to a local server, whatever $OPENROUTER_API_KEY holds.
            llm_config = server.llm_config(llm_config or LLMConfig())
            kind_for_backend = "llm"
        else:
            kind_for_backend = planner_kind
        planner, closer = make_planner(kind_for_backend, out_dir, llm_config=llm_config,
                                       planner_config=planner_config, cassette=cassette, rng_seed=eval_config.seed)
        controller = MissionController(env, NumpyGreedyPolicy(net), mission_config, planner_config)
        call_log = getattr(planner, "log", None)
        per_direction = {}
        all_records, all_episodes, all_grids = [], [], {}
        try:
            for story in stories:
                stats_before = planner.stats.to_dict() if hasattr(planner, "stats") else None
                res = evaluate_story(story, planner, env, controller, eval_config, out_dir, call_log,
                                     progress, label=f"{planner_kind}:{parse_direction(story).direction}")
                stats_after = planner.stats.to_dict() if hasattr(planner, "stats") else None
                nav = _stats_delta(stats_before, stats_after)
                per_direction[res["direction"]] = summarize(
                    story, res["direction"], planner_kind, res["records"], nav, eval_config, mission_config,
                    {"step_dt_s": env_cfg.dt})
                all_records += res["records"]
                all_episodes += res["episodes"]
                all_grids.update(res["grids"])
                with open(out_dir / "episodes.jsonl", "a") as fh:
                    for line in res["episodes"]:
                        fh.write(json.dumps(line, allow_nan=False) + "\n")
        finally:
            closer()
        nav_total = planner.stats.to_dict() if hasattr(planner, "stats") else None
    finally:
        if server is not None:
            server.stop()
        env.close()
    wall = time.perf_counter() - t0
    story_field = stories[0] if len(stories) == 1 else list(stories)
    direction_field = next(iter(per_direction)) if len(per_direction) == 1 else "all"
    extra = {
        "step_dt_s": env_cfg.dt,
        "wall_time_s": wall,
        "checkpoint": str(ck_path),
        "checkpoint_step": ck.get("step"),
        "model": (llm_config.model if llm_config is not None and planner_kind in ("llm", "local") else None),
        "json_schema": bool(getattr(llm_config, "json_schema", False)) if planner_kind in ("llm", "local") else None,
        "schema_style": getattr(llm_config, "schema_style", None) if planner_kind in ("llm", "local") else None,
    }
    metrics = summarize(story_field, direction_field, planner_kind, all_records, nav_total, eval_config,
                        mission_config, extra)
    if len(per_direction) > 1:
        metrics["per_direction"] = per_direction
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False))
    if figures:
        from rl_sar.plots import write_figures
        write_figures(out_dir, all_episodes, all_grids, (nav_total or {}).get("latencies_s", []))
    return metrics


def _stats_delta(before: Optional[dict], after: Optional[dict]) -> Optional[dict]:
    """Navigator stats accumulated between two snapshots (per story)."""
    if after is None:
        return None
    if before is None:
        return after
    by_rule = {k: after["hallucinations_by_rule"].get(k, 0) - before["hallucinations_by_rule"].get(k, 0)
               for k in after["hallucinations_by_rule"]}
    return {
        "latencies_s": after["latencies_s"][len(before["latencies_s"]):],
        "outputs": after["outputs"] - before["outputs"],
        "hallucinations": after["hallucinations"] - before["hallucinations"],
        "hallucinations_by_rule": by_rule,
        "fallbacks": after["fallbacks"] - before["fallbacks"],
        "invalid_waypoints_executed": after["invalid_waypoints_executed"] - before["invalid_waypoints_executed"],
    }


def all_direction_stories(template: str = "search {direction} for a missing hiker") -> list[str]:
    """One story per compass direction (the paper's Fig. 11 per direction)."""
    spelled = {"northeast": "north-east", "southeast": "south-east", "southwest": "south-west",
               "northwest": "north-west"}
    return [template.format(direction=spelled.get(name, name)) for name in DIRECTIONS]
