"""The mission controller: story -> waypoints -> the frozen DQN flies them -> the camera finds the victim.

This is paper sections 3 and 6.3-6.4, and where the parts meet (DESIGN.md's
data flow). The navigator (LLM or offline planner) turns the story into
validated waypoints; each waypoint is expanded *in code* into the lateral
pattern left-centre-right-centre (+-``lateral_offset_m``, no extra LLM calls);
the frozen Q-network flies to the current target, which is the env's goal; the
camera is checked every ``camera_every`` steps; a new segment is requested when
the list runs out and the stuck prompt when the drone makes no progress.

A mission ends on detection (``success``), collision (``collision``; leaving
the arena counts as one), the plan reaching the boundary without a detection
(``exhausted``), an LLM ``abort``, or the step budget (``timeout``).

The pure-RL baseline (``planner="none"`` in the evaluation) runs through the
same loop with :class:`BoundaryOnly` in place of the navigator: the one target
is the boundary point in the story's direction, with no waypoints, no lateral
search and no stuck resolution.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Protocol, Sequence

import numpy as np

from rl_sar.llm.config import PlannerConfig
from rl_sar.llm.directions import boundary_target, parse_direction
from rl_sar.metrics import OccupancyGrid, observe_camera, path_length
from rl_sar.perception import DetectorConfig, detect_humans, estimate_position, magenta_mask, save_snapshot

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class MissionConfig:
    """One mission: its step budget, how often the camera looks, the stuck detector (paper 6.3-6.4)."""

    max_steps: int = 1500
    """Step budget of a mission (0.1 s each), steps."""
    camera_every: int = 5
    """Render the camera and run the detector every this many steps, steps."""
    lateral_search: bool = True
    """Expand each waypoint into left-centre-right-centre, by PlannerConfig.lateral_offset_m (paper 6.3)."""
    progress_eps_m: float = 0.3
    """Getting this much closer to the target than ever before counts as progress (stuck detector), m."""
    max_continues: int = 2
    """After this many 'continue' decisions on one target the controller skips it (no endless loop), decisions."""
    camera_alternates: bool = True
    """Every other camera check looks along the mission's direction instead of the direction of travel (a gimbal): the lateral pattern turns the drone sideways, and a victim ahead is then still seen at once."""
    coverage_range_m: float = 25.0
    """Range of the camera footprint counted as observed (the detector still finds a victim there), m."""

    def __post_init__(self) -> None:
        for name in ("max_steps", "camera_every", "max_continues"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ValueError(f"{name} must be an integer > 0, got {value!r}")
        for name in ("progress_eps_m", "coverage_range_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")


class Planner(Protocol):
    """What the controller needs of a navigator (rl_sar.llm.navigator.Navigator has it)."""

    def start(self, story: str, start_pos: Sequence[float]) -> Any: ...
    def next_segment(self, current_pos: Sequence[float]) -> list[np.ndarray]: ...
    def resolve_stuck(self, current_pos, target, stuck_steps: int, close_obstacles) -> str: ...


class BoundaryOnly:
    """The pure-RL baseline's 'planner': the boundary point in the story's direction, once.

    No LLM, no waypoints, no lateral search; stuck resolution is never asked
    (``resolves_stuck`` is False), so the DQN keeps trying until the budget ends.
    """

    resolves_stuck = False

    def __init__(self, bounds_m: float = 48.0, altitude_m: float = 1.5) -> None:
        self.bounds_m, self.altitude_m = bounds_m, altitude_m
        self.plan = None
        self._given = False

    def start(self, story: str, start_pos: Sequence[float]):
        self.plan = parse_direction(story)
        self.target = boundary_target(np.asarray(start_pos, float), self.plan.vector, self.bounds_m, self.altitude_m)
        self._given = False
        return self.plan

    def next_segment(self, current_pos: Sequence[float]) -> list[np.ndarray]:
        if self._given:
            return []
        self._given = True
        return [self.target.copy()]

    def resolve_stuck(self, current_pos, target, stuck_steps, close_obstacles) -> str:
        raise RuntimeError("the pure-RL baseline never resolves stuck situations")


@dataclass
class Target:
    """One goal handed to the DQN."""

    position: np.ndarray
    kind: str
    """centre (a planner waypoint), left or right (the lateral pattern), boundary (baseline)."""


@dataclass
class MissionResult:
    """Everything a mission did, for episodes.jsonl and the metrics."""

    outcome: str
    steps: int
    sim_time_s: float
    time_to_rescue_s: Optional[float]
    env_reason: Optional[str]
    detection: Optional[dict]
    positions: np.ndarray
    actions: list[int]
    rewards: list[float]
    waypoints: list[list[float]]
    targets_reached: int
    targets_skipped: int
    stuck_events: list[dict]
    coverage_ratio: float
    path_length_m: float
    wall_time_s: float
    snapshot: Optional[str] = None
    camera_frames: int = 0
    events: list[dict] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "outcome": self.outcome, "steps": self.steps, "sim_time_s": round(self.sim_time_s, 3),
            "time_to_rescue_s": self.time_to_rescue_s, "env_reason": self.env_reason,
            "detection": self.detection, "path_length_m": round(self.path_length_m, 3),
            "coverage_ratio": round(self.coverage_ratio, 5), "targets_reached": self.targets_reached,
            "targets_skipped": self.targets_skipped, "stuck_events": self.stuck_events,
            "waypoints": self.waypoints, "camera_frames": self.camera_frames,
            "wall_time_s": round(self.wall_time_s, 3), "snapshot": self.snapshot,
            "positions": np.round(self.positions, 3).tolist(), "actions": self.actions,
            "rewards": [round(r, 4) for r in self.rewards], "events": self.events,
        }


class MissionController:
    """Runs missions of one frozen policy in one env (``terminate_on_goal=False``)."""

    def __init__(self, env, policy: Callable[[np.ndarray], np.ndarray], config: MissionConfig = MissionConfig(),
                 planner_config: PlannerConfig = PlannerConfig(), detector: DetectorConfig = DetectorConfig()) -> None:
        if env.config.terminate_on_goal:
            raise ValueError("the mission env must be built with EnvConfig(terminate_on_goal=False): "
                             "reaching a waypoint moves the goal on instead of ending the episode")
        self.env = env
        self.policy = policy
        self.config = config
        self.planner_config = planner_config
        self.detector = detector

    def _lateral(self, waypoint: np.ndarray, vector: np.ndarray) -> list[tuple[np.ndarray, str]]:
        """left, centre, right, centre around ``waypoint`` (paper 6.3), dropping points beyond the bounds."""
        offset_m, bounds = self.planner_config.lateral_offset_m, self.planner_config.bounds_m
        left = np.array([-vector[1], vector[0], 0.0])
        left /= max(1e-9, float(np.linalg.norm(left)))
        out = []
        for offset, kind in ((offset_m, "left"), (0.0, "centre"), (-offset_m, "right"), (0.0, "centre")):
            p = waypoint + offset * left
            if max(abs(p[0]), abs(p[1])) <= bounds:
                out.append((p, kind))
        return out

    def run(self, planner: Planner, story: str, start: Sequence[float], victims: Sequence[Sequence[float]],
            arena_seed: Optional[int], grid: Optional[OccupancyGrid] = None, snapshot_path: Optional[str] = None,
            on_step: Optional[Callable[[int], None]] = None) -> MissionResult:
        """Fly one mission from ``start`` in the arena ``arena_seed`` with ``victims`` standing in it."""
        cfg, env = self.config, self.env
        t0 = time.perf_counter()
        plan = planner.start(story, start)
        vector = np.asarray(getattr(plan, "vector", np.array([0.0, 1.0, 0.0])), float)
        # The arena is the one of ``arena_seed`` (cached: no rebuild), or the current one for None;
        # the first goal comes below.
        options = {"start": start, "goal": start, "victims": [tuple(v[:2]) for v in victims]}
        if arena_seed is not None:
            options["arena_seed"] = arena_seed
        obs, info = env.reset(options=options)
        pos = info["position"]
        observed = np.zeros(grid.shape, dtype=bool) if grid is not None else None
        queue: list[Target] = []
        waypoints: list[list[float]] = []
        positions, actions, rewards, stuck_events, events = [pos.copy()], [], [], [], []
        reached = skipped = 0
        outcome: Optional[str] = None
        env_reason = None
        detection = None
        snapshot = None
        ttr = None
        frames = 0
        steps = 0
        dt = env.config.dt
        resolves_stuck = getattr(planner, "resolves_stuck", True)

        def refill(p: np.ndarray) -> bool:
            wps = planner.next_segment(p)
            for w in wps:
                w = np.asarray(w, float)
                waypoints.append([round(float(c), 4) for c in w])
                if cfg.lateral_search and resolves_stuck:
                    queue.extend(Target(q, kind) for q, kind in self._lateral(w, vector))
                else:
                    queue.append(Target(w, "centre" if resolves_stuck else "boundary"))
            return bool(wps)

        def look() -> bool:
            nonlocal detection, snapshot, ttr, frames
            gimbal = None
            if cfg.camera_alternates and frames % 2 == 1 and resolves_stuck:
                gimbal = math.atan2(vector[1], vector[0])
            frame = env.camera_frame(gimbal)
            frames += 1
            if observed is not None:
                observe_camera(grid, observed, frame.position[:2], frame.yaw, frame.hfov_deg, cfg.coverage_range_m)
            found = detect_humans(frame.rgb, self.detector)
            if not found:
                return False
            best = found[0]
            try:
                where = estimate_position(best, frame.depth, frame.view_matrix, frame.projection_matrix,
                                          mask=magenta_mask(frame.rgb, self.detector))
                where = [round(float(c), 3) for c in where]
            except ValueError:
                where = None
            ttr = steps * dt
            detection = {"step": steps, "pixel": [float(c) for c in best.center_px], "mask_pixels": int(best.mask_pixels),
                         "estimated_position": where, "drone_position": [round(float(c), 3) for c in env.position]}
            if snapshot_path:
                snapshot = save_snapshot(snapshot_path, frame.rgb, found,
                                         text=f"step {steps}: human at {where}")
            logger.info("human detected at step %d, pixels %s (mask %d), estimated at %s", steps,
                        detection["pixel"], detection["mask_pixels"], where)
            return True

        if look():
            outcome = "success"
        while outcome is None:
            if not queue and not refill(env.position):
                outcome = "exhausted"
                break
            target = queue.pop(0)
            obs = env.set_goal(target.position)
            best = float(np.linalg.norm(env.position - target.position))
            since_progress, continues = 0, 0
            while True:
                action = int(self.policy(obs[None])[0])
                obs, reward, terminated, truncated, info = env.step(action)
                steps += 1
                actions.append(action)
                rewards.append(float(reward))
                positions.append(info["position"].copy())
                if on_step is not None:
                    on_step(steps)
                if terminated or truncated:
                    env_reason = info["termination_reason"]
                    outcome = "timeout" if env_reason == "timeout" else "collision"
                    # A detection on the very step of a collision is not a rescue (DESIGN.md: no collision).
                    break
                if steps % cfg.camera_every == 0 and look():
                    outcome = "success"
                    break
                if steps >= cfg.max_steps:
                    outcome = "timeout"
                    break
                if info["goal_reached"]:
                    reached += 1
                    events.append({"step": steps, "event": "reached", "kind": target.kind,
                                   "target": [round(float(c), 3) for c in target.position]})
                    break
                d = info["distance"]
                if d < best - cfg.progress_eps_m:
                    best, since_progress = d, 0
                else:
                    since_progress += 1
                if since_progress >= self.planner_config.stuck_steps and resolves_stuck:
                    decision = planner.resolve_stuck(env.position, target.position, since_progress,
                                                     self._close_obstacles(planner))
                    if decision == "continue" and continues >= cfg.max_continues:
                        decision = "skip"  # a bounded number of retries on one target
                    stuck_events.append({"step": steps, "target": [round(float(c), 3) for c in target.position],
                                         "kind": target.kind, "decision": decision})
                    if decision == "continue":
                        continues += 1
                        since_progress = 0
                        best = d
                        continue
                    if decision == "abort":
                        outcome = "abort"
                    else:
                        skipped += 1
                    break
        positions_arr = np.asarray(positions)
        return MissionResult(
            outcome=outcome, steps=steps, sim_time_s=steps * dt,
            time_to_rescue_s=ttr if outcome == "success" else None, env_reason=env_reason,
            detection=detection if outcome == "success" else None, positions=positions_arr,
            actions=actions, rewards=rewards, waypoints=waypoints, targets_reached=reached,
            targets_skipped=skipped, stuck_events=stuck_events,
            coverage_ratio=float(observed[grid.free].sum() / max(1, grid.free_cells)) if observed is not None else 0.0,
            path_length_m=path_length(positions_arr[:, :2]), wall_time_s=time.perf_counter() - t0,
            snapshot=snapshot if outcome == "success" else None, camera_frames=frames, events=events)

    def _close_obstacles(self, planner) -> list[tuple[float, float]]:
        """(distance_m, bearing_deg) of the LiDAR returns within range, nearest first (the stuck prompt's)."""
        ranges = self.env.lidar_ranges
        angles = np.degrees(self.env.lidar_angles)
        limit = getattr(getattr(planner, "config", None), "stuck_obstacle_range_m", self.env.config.lidar_range_m)
        hits = [(float(r), float((a + 180.0) % 360.0 - 180.0)) for r, a in zip(ranges, angles)
                if r < min(limit, self.env.config.lidar_range_m) - 1e-6]
        return sorted(hits)
