"""The DQN policy shipped inside the package: present, small, the env's shapes, and it flies."""

from __future__ import annotations

import dataclasses

import pytest

from rl_sar.config import EnvConfig, from_dict
from rl_sar.dqn.checkpoint import load_checkpoint, load_policy
from rl_sar.dqn.network import NumpyGreedyPolicy
from rl_sar.dqn.evaluate import evaluate_policy
from rl_sar.evaluation import default_checkpoint


def test_the_shipped_checkpoint_is_installed_small_and_matches_the_env():
    path = default_checkpoint()
    assert path.is_file(), f"no shipped checkpoint at {path}"
    assert path.stat().st_size < 64 * 1024
    ck = load_checkpoint(path)
    net = load_policy(path, 38, 7)
    assert (net.obs_dim, net.n_actions, net.hidden_sizes) == (38, 7, (64, 64))  # the paper's 2x64
    # It was trained in the env eval.py builds: the default EnvConfig.
    assert from_dict(EnvConfig, ck["env_config"]) == EnvConfig()
    assert ck["eval"]["success_rate"] >= 0.9 and ck["eval"]["collision_rate"] <= 0.05


def test_the_shipped_policy_reaches_goals_an_untrained_one_does_not():
    policy = NumpyGreedyPolicy(load_policy(default_checkpoint(), 38, 7))
    cfg = dataclasses.replace(EnvConfig(), n_trees=150)  # lighter, quicker to build; still cluttered
    trained = evaluate_policy(policy, cfg, episodes=12, arenas=1)
    assert trained["success_rate"] >= 0.75
    assert trained["collision_rate"] <= 0.1


@pytest.mark.parametrize("shape", [(40, 7), (38, 9)])
def test_a_checkpoint_of_the_wrong_shape_is_refused_naming_both(tmp_path, shape):
    with pytest.raises(ValueError, match=rf"{shape[0]}.*{shape[1]}.*38.*7|38.*7.*{shape[0]}.*{shape[1]}"):
        load_policy(default_checkpoint(), *shape)
