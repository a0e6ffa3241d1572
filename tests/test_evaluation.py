"""The mission controller, the evaluation protocol and eval.py's output contract."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rl_sar.config import EnvConfig
from rl_sar.env.sar_env import SAREnv
from rl_sar.env.world import Obstacle, World
from rl_sar.evaluation import EvalConfig, default_checkpoint, place_episode, run_evaluation
from rl_sar.llm import Navigator, OfflinePlanner, PlannerConfig
from rl_sar.llm.directions import parse_direction
from rl_sar.mission import BoundaryOnly, MissionConfig, MissionController

REPO = Path(__file__).resolve().parent.parent

METRICS_KEYS = ("story", "direction", "planner", "episodes", "success_rate", "collision_rate", "timeout_rate",
                "abort_rate", "mean_time_to_rescue_s", "median_time_to_rescue_s", "spl", "coverage_ratio",
                "path_length_m", "llm_calls", "llm_latency_p50_s", "llm_latency_p95_s", "hallucination_rate",
                "hallucinations_by_rule", "fallbacks", "invalid_waypoints_executed")


def toward_goal_policy(env: SAREnv):
    """A scripted pilot for open arenas: the axis move that most reduces the distance to the goal."""
    def policy(obs: np.ndarray) -> np.ndarray:
        delta = env.goal[:2] - env.position[:2]
        if abs(delta[0]) >= abs(delta[1]):
            return np.array([1 if delta[0] > 0 else 2])
        return np.array([3 if delta[1] > 0 else 4])
    return policy


@pytest.fixture
def open_env():
    env = SAREnv(EnvConfig(obstacle_density=0.0, terminate_on_goal=False, max_episode_steps=800))
    env.reset(seed=123)
    yield env
    env.close()


def test_offline_mission_with_a_victim_on_the_mission_direction_ends_in_a_detection(open_env, tmp_path):
    env = open_env
    controller = MissionController(env, toward_goal_policy(env), MissionConfig(max_steps=800))
    nav = Navigator(OfflinePlanner(), PlannerConfig())
    start = (0.0, 0.0, 1.5)
    victim = (14.0, 14.0)  # ~20 m north-east
    result = controller.run(nav, "search north-east for a missing hiker", start, [victim], arena_seed=123,
                            snapshot_path=str(tmp_path / "snap.png"))
    assert result.outcome == "success"
    assert result.time_to_rescue_s == pytest.approx(result.detection["step"] * env.config.dt)
    est = np.asarray(result.detection["estimated_position"][:2])
    assert np.linalg.norm(est - np.asarray(victim)) < 1.0  # the depth-buffer estimate lands on the victim
    assert (tmp_path / "snap.png").is_file()
    assert nav.stats.invalid_waypoints_executed == 0
    # the drone set off along the story's direction, and a victim in plain view ahead is seen at once
    moved = result.positions[-1, :2] - np.asarray(start[:2])
    assert moved @ np.array([1.0, 1.0]) > 0
    assert result.detection["step"] <= 20


def test_mission_without_a_victim_follows_the_lateral_pattern_to_the_boundary(open_env):
    env = open_env
    controller = MissionController(env, toward_goal_policy(env), MissionConfig(max_steps=3000))
    nav = Navigator(OfflinePlanner(), PlannerConfig())
    result = controller.run(nav, "search east", (30.0, 0.0, 1.5), [], arena_seed=123)
    assert result.outcome in ("exhausted", "timeout")
    kinds = [e["kind"] for e in result.events if e["event"] == "reached"]
    assert kinds[:4] == ["left", "centre", "right", "centre"]  # paper 6.3's pattern around the first waypoint
    ys = result.positions[:, 1]
    assert ys.max() == pytest.approx(3.0, abs=0.5) and ys.min() == pytest.approx(-3.0, abs=0.5)


def test_stuck_resolution_skips_an_unreachable_waypoint():
    # A wall across the path, and a pilot that never moves: no progress, so the stuck prompt fires.
    wall = Obstacle("barrier", "box", (5.0, 0.0, 1.5), half_extents=(0.2, 8.0, 1.5))
    world = World.from_obstacles(50.0, [wall], (0.7, 2.3))
    env = SAREnv(EnvConfig(terminate_on_goal=False, max_episode_steps=600, arena_every=10**6))
    env.reset(options={"world": world, "start": (0.0, 0.0), "goal": (2.0, 0.0)})
    calls = []

    class RecordingNav(Navigator):
        def resolve_stuck(self, *args, **kwargs):
            calls.append(args)
            return super().resolve_stuck(*args, **kwargs)

    planner_cfg = PlannerConfig(stuck_steps=10)
    nav = RecordingNav(OfflinePlanner(), planner_cfg)
    controller = MissionController(env, lambda obs: np.array([0]), MissionConfig(max_steps=200), planner_cfg)
    try:
        result = controller.run(nav, "search east", (0.0, 0.0, 1.5), [], arena_seed=None)
    finally:
        env.close()
    assert calls, "the stuck prompt was never sent"
    position, target, stuck_steps, close = calls[0]
    assert stuck_steps >= 10
    assert all(e["decision"] == "skip" for e in result.stuck_events)  # the offline planner's answer
    assert result.targets_skipped == len(result.stuck_events) > 0
    assert result.outcome in ("exhausted", "timeout")


def test_placement_is_paired_across_planners_and_follows_the_protocol():
    cfg = EvalConfig(episodes=3, seed=7)
    env = SAREnv(EnvConfig())
    try:
        parse = parse_direction("head south-west")
        seen = []
        for i in range(3):
            env.reset(seed=1000 + i)
            a = place_episode(env.world, parse.vector, i, 1000 + i, cfg, parse.direction)
            b = place_episode(env.world, parse.vector, i, 1000 + i, cfg, parse.direction)
            assert a == b  # the same seed gives every planner the same start and victim
            start, victim = np.asarray(a.start[:2]), np.asarray(a.victim)
            assert np.linalg.norm(start) <= cfg.start_radius_m
            along = float((victim - start) @ parse.vector[:2])
            d = victim - start
            across = float(parse.vector[0] * d[1] - parse.vector[1] * d[0])
            assert along > 0 and abs(across) <= cfg.victim_lateral_m + 1e-9 or np.abs(victim).max() >= 48 - 1e-9
            assert env.world.clearance(victim)[()] > 0.25
            seen.append(a)
        assert len({s.victim for s in seen}) == 3
    finally:
        env.close()


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """The shipped checkpoint if it is there, else an untrained one (these tests check plumbing, not skill)."""
    shipped = default_checkpoint()
    if shipped.is_file():
        return str(shipped)
    import torch
    from rl_sar.config import DQNConfig, to_dict
    from rl_sar.dqn.checkpoint import CHECKPOINT_FORMAT
    from rl_sar.dqn.network import QNetwork
    path = tmp_path_factory.mktemp("ck") / "untrained.pt"
    torch.manual_seed(0)
    torch.save({"format": CHECKPOINT_FORMAT, "q_net": QNetwork(38, 7).state_dict(), "step": 0,
                "env_config": to_dict(EnvConfig()), "dqn_config": to_dict(DQNConfig())}, path)
    return str(path)


def test_baseline_and_planner_see_identical_episodes(tmp_path, checkpoint):
    cfg = EvalConfig(episodes=2, seed=3)
    mission = MissionConfig(max_steps=60)
    story = "search north for a lost child"
    a = run_evaluation([story], "offline", tmp_path / "offline", checkpoint=checkpoint, eval_config=cfg,
                       mission_config=mission, progress=False, figures=False)
    b = run_evaluation([story], "none", tmp_path / "none", checkpoint=checkpoint, eval_config=cfg,
                       mission_config=mission, progress=False, figures=False)
    ea = [json.loads(l) for l in (tmp_path / "offline" / "episodes.jsonl").read_text().splitlines()]
    eb = [json.loads(l) for l in (tmp_path / "none" / "episodes.jsonl").read_text().splitlines()]
    for x, y in zip(ea, eb):
        assert (x["arena_seed"], x["start"], x["victim"]) == (y["arena_seed"], y["start"], y["victim"])
    assert b["llm_calls"] == 0 and a["llm_calls"] > 0
    # the baseline flies straight at the boundary point: no waypoints but that one
    assert all(len(e["waypoints"]) == 1 for e in eb)


def test_eval_py_smoke_run_writes_the_whole_contract(tmp_path, checkpoint):
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, str(REPO / "eval.py"), "--story", "search north-east for a missing hiker",
         "--episodes", "2", "--max-steps", "150", "--checkpoint", checkpoint, "--out", str(out), "--no-progress"],
        capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "success rate" in proc.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    for key in METRICS_KEYS:
        assert key in metrics, key
    assert metrics["invalid_waypoints_executed"] == 0
    assert metrics["episodes"] == 2 and metrics["direction"] == "northeast"
    assert metrics["placement"]["victim_distance_m"] == [15.0, 45.0]
    episodes = [json.loads(l) for l in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(episodes) == 2
    for ep in episodes:
        for key in ("outcome", "positions", "actions", "rewards", "waypoints", "victim", "start", "steps"):
            assert key in ep
        assert len(ep["positions"]) == ep["steps"] + 1 == len(ep["actions"]) + 1
    calls = [json.loads(l) for l in (out / "llm_calls.jsonl").read_text().splitlines()]
    assert calls and all("verdict" in c and "latency_s" in c for c in calls)
    for name in ("trajectories_2d.png", "trajectory_3d.png", "llm_latency_hist.png"):
        assert (out / name).stat().st_size > 1000


@pytest.mark.parametrize("argv, message", [
    (["--story", "   "], "must not be empty"),
    (["--planner", "gpt-9"], "unknown planner"),
    (["--checkpoint", "/nonexistent/ck.pt"], "checkpoint not found"),
    (["--planner", "replay"], "--cassette"),
])
def test_eval_py_rejects_bad_input_clearly(tmp_path, argv, message):
    proc = subprocess.run([sys.executable, str(REPO / "eval.py"), "--episodes", "1", "--out", str(tmp_path / "o"),
                           *argv], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 2
    assert message in proc.stderr


def test_unreachable_llm_server_falls_back_and_says_so(tmp_path, checkpoint):
    import socket
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()  # nothing listens there now
    proc = subprocess.run(
        [sys.executable, str(REPO / "eval.py"), "--planner", "llm", "--base-url", f"http://127.0.0.1:{port}/v1",
         "--episodes", "1", "--max-steps", "60", "--max-attempts", "1", "--checkpoint", checkpoint,
         "--out", str(tmp_path / "o"), "--no-progress", "--no-figures"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["fallbacks"] >= 1 and metrics["invalid_waypoints_executed"] == 0
    assert "fall" in (proc.stdout + proc.stderr).lower()
