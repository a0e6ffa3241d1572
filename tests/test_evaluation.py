"""The evaluation protocol: paired placement of starts and victims, and the same episodes for every planner."""

from __future__ import annotations

import json

import numpy as np

from rl_sar.config import EnvConfig
from rl_sar.env.sar_env import SAREnv
from rl_sar.evaluation import EvalConfig, place_episode, run_evaluation
from rl_sar.llm.directions import parse_direction
from rl_sar.mission import MissionConfig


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
