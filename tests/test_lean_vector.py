"""LeanVectorEnv equals SyncVectorEnv step by step, with full infos and with the trainer's trimmed ones."""

from __future__ import annotations

import numpy as np
import pytest

from rl_sar.config import EnvConfig
from rl_sar.env.lean_vector import LeanVectorEnv
from rl_sar.env.vector import make_vector_env

# A small arena with short episodes: walls and time limits end episodes often, so autoreset is exercised.
SMALL = EnvConfig(obstacle_density=0.05, arena_size_m=20.0, goal_distance_m=(1.5, 4.0))


def assert_infos_equal(a: dict, b: dict, where: str) -> None:
    assert set(a) == set(b), f"{where}: keys {sorted(set(a) ^ set(b))}"
    for key in a:
        if isinstance(a[key], dict):
            assert_infos_equal(a[key], b[key], f"{where}.{key}")
        elif key == "final_obs":
            for x, y in zip(a[key], b[key]):
                assert (x is None) == (y is None), where
                if x is not None:
                    np.testing.assert_array_equal(x, y, err_msg=where)
        else:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{where}.{key}")


@pytest.mark.parametrize("info_keys", [None, ("termination_reason",)])
def test_lean_vector_env_equals_sync_vector_env_step_by_step(info_keys):
    sync = make_vector_env(3, SMALL, max_episode_steps=25, info_keys=info_keys, camera=False)
    lean = make_vector_env(3, SMALL, mode="lean", max_episode_steps=25, info_keys=info_keys)
    try:
        assert isinstance(lean, LeanVectorEnv)
        assert lean.single_observation_space == sync.single_observation_space
        assert lean.observation_space == sync.observation_space and lean.action_space == sync.action_space
        obs_s, info_s = sync.reset(seed=11)
        obs_l, info_l = lean.reset(seed=11)
        np.testing.assert_array_equal(obs_l, obs_s)
        assert_infos_equal(info_l, info_s, "reset")
        rng = np.random.default_rng(0)
        ends = 0
        for t in range(200):
            actions = rng.integers(0, sync.single_action_space.n, size=3)
            out_s, out_l = sync.step(actions), lean.step(actions)
            for a, b in zip(out_s[:4], out_l[:4]):
                np.testing.assert_array_equal(b, a, err_msg=f"step {t}")
                assert a.dtype == b.dtype
            assert_infos_equal(out_l[4], out_s[4], f"step {t}")
            ends += int(np.sum(out_s[2] | out_s[3]))
        assert ends >= 10  # autoreset happened, many times
    finally:
        sync.close()
        lean.close()


def test_trimmed_infos_skip_the_state_copies_but_keep_the_end_reason():
    lean = LeanVectorEnv(2, SMALL, max_episode_steps=5, info_keys=("termination_reason",))
    try:
        assert all(not env.unwrapped.full_info for env in lean.envs)
        lean.reset(seed=0)
        for _ in range(5):
            _, _, terminated, truncated, infos = lean.step(np.array([0, 0]))  # hover: a timeout at step 5
        assert truncated.all() and not terminated.any()
        assert list(infos["final_info"]["termination_reason"]) == ["timeout", "timeout"]
        assert "position" not in infos and "position" not in infos["final_info"]
    finally:
        lean.close()


def test_bad_sizes_are_refused():
    with pytest.raises(ValueError, match="n must be > 0"):
        LeanVectorEnv(0, SMALL)
    lean = LeanVectorEnv(2, SMALL, max_episode_steps=5)
    try:
        lean.reset(seed=0)
        with pytest.raises(ValueError, match=r"shape \(2,\)"):
            lean.step(np.array([0, 0, 0]))
        with pytest.raises(ValueError, match="2 seeds"):
            lean.reset(seed=[1, 2, 3])
    finally:
        lean.close()
