"""Several ``SAREnv`` stepped together, over ``gymnasium.vector``.

Autoreset mode: ``AutoresetMode.SAME_STEP``. On the step that ends an episode
the vector env resets that sub-env at once: it returns the *reset*
observation, and the episode's real last observation is in
``info["final_obs"]`` (and its info in ``info["final_info"]``). Every step is
then a real transition, and the trainer takes ``next_obs`` from
``final_obs`` where an episode ended (Gymnasium docs, "Autoreset modes"),
so no reset observation ever enters the replay buffer as a next state.

Sync, worker or async: the trainer uses ``worker`` (all envs in one worker process that
steps while the learner learns, observations in shared memory). An
``AsyncVectorEnv`` round trip (one process per env, observations pickled
through pipes) costs more than this env's step (``bench/env_throughput.py``).
"""

from __future__ import annotations

from typing import Callable, Literal, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

from rl_sar.config import MAX_EPISODE_STEPS, EnvConfig
from rl_sar.env.sar_env import SAREnv


VECTOR_MODES = ("sync", "lean", "worker", "async")


def make_env(config: EnvConfig | None = None, max_episode_steps: int | None = None, camera: bool = True) -> SAREnv:
    """One bare ``SAREnv`` (no wrappers): the step limit is enforced by the env itself.

    ``camera=False``: a LiDAR-only env, much cheaper to build arenas in (see :class:`SAREnv`).
    """
    cfg = config or EnvConfig()
    if cfg.max_episode_steps is None:
        import dataclasses
        cfg = dataclasses.replace(cfg, max_episode_steps=max_episode_steps or MAX_EPISODE_STEPS)
    return SAREnv(cfg, camera=camera)


def vector_seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """One reset seed per sub-env, as ``SyncVectorEnv`` hands them out: None for all, s + i from an int."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed: a list of {n} seeds (one per env), got {len(seeds)}")
    return seeds


LEAN_INFO_KEYS = {"reward_terms", "goal_reached", "termination_reason"}
"""The step info keys an ``SAREnv`` with ``full_info=False`` still gives."""


class KeepInfo(gym.Wrapper):
    """Passes on only the named ``info`` keys.

    ``SyncVectorEnv`` merges every key of every sub-env's info into arrays on
    every step, which costs about 120 us per env step with the full info
    (``bench/env_throughput.py``), as much as the env step itself. The trainer
    needs only the episode's end reason, so it keeps just that.
    """

    def __init__(self, env: gym.Env, keys: Sequence[str]) -> None:
        super().__init__(env)
        self.keys = tuple(keys)
        if set(self.keys) <= LEAN_INFO_KEYS and isinstance(env.unwrapped, SAREnv):
            env.unwrapped.full_info = False  # nothing else is passed on, so the env need not build it
        # Only the end reason wanted, straight from an SAREnv: step_into needs no info dict at all.
        self._reason_only = set(self.keys) <= {"termination_reason"} and isinstance(env, SAREnv)
        self._keep_reason = "termination_reason" in self.keys

    def _filter(self, info: dict) -> dict:
        return {k: info[k] for k in self.keys if k in info}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs, self._filter(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._filter(info)

    def step_into(self, action, obs_out: np.ndarray) -> tuple[float, bool, bool, dict]:
        """:meth:`step` with the observation written into ``obs_out``: ``(reward, terminated, truncated, info)``."""
        if self._reason_only:
            reward, terminated, truncated, reason = self.env.step_into(action, obs_out)
            return reward, terminated, truncated, ({"termination_reason": reason}
                                                   if reason is not None and self._keep_reason else {})
        obs, reward, terminated, truncated, info = self.step(action)
        obs_out[...] = obs
        return reward, terminated, truncated, info


def sub_env_step(env: gym.Env) -> Callable[[int, np.ndarray], tuple[float, bool, bool, dict]]:
    """How a vector env steps ``env``: ``step(action, obs_out) -> (reward, terminated, truncated, info)``,
    the observation written into ``obs_out``. Bind it once per sub-env.

    A :class:`KeepInfo` env that keeps only the end reason steps without building an observation array or
    an info dict (``SAREnv.step_into``).
    """
    if isinstance(env, KeepInfo):
        return env.step_into

    def step(action: int, obs_out: np.ndarray) -> tuple[float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = env.step(action)
        obs_out[...] = obs
        return reward, terminated, truncated, info

    return step


def make_kept_env(config: EnvConfig | None, max_episode_steps: int | None,
                  info_keys: Sequence[str] | None, camera: bool = True) -> gym.Env:
    """One env of a vector env: ``make_env``, passing on only ``info_keys`` when given."""
    env = make_env(config, max_episode_steps, camera)
    return env if info_keys is None else KeepInfo(env, info_keys)


def make_vector_env(
    n: int,
    config: EnvConfig | None = None,
    mode: Literal["sync", "lean", "worker", "async"] = "sync",
    max_episode_steps: int | None = None,
    info_keys: Sequence[str] | None = None,
    n_workers: int = 1,
    camera: bool = True,
) -> gym.vector.VectorEnv:
    """``n`` independent envs with ``AutoresetMode.SAME_STEP``.

    Seed them with ``vec.reset(seed=s)``: sub-env i gets seed s + i, so each
    starts in its own arena and draws its own later arenas from its own rng.
    ``info_keys``: keep only these info keys (all when None); see :class:`KeepInfo`.
    ``mode``: ``sync`` (gymnasium's SyncVectorEnv, all in this process), ``lean``
    (:class:`~rl_sar.env.lean_vector.LeanVectorEnv`: the same in one plain loop, faster), ``worker``
    (:class:`~rl_sar.env.worker_vector.WorkerVectorEnv`: the envs in ``n_workers``
    processes, observations in shared memory) or ``async`` (gymnasium's AsyncVectorEnv,
    one process per env). ``camera=False``: LiDAR-only envs (the trainer's; see :class:`SAREnv`).
    """
    if n <= 0:
        raise ValueError(f"n must be > 0, got {n}")
    if mode not in VECTOR_MODES:
        raise ValueError(f"mode must be one of {', '.join(repr(m) for m in VECTOR_MODES)}, got {mode!r}")
    if mode == "lean":
        from rl_sar.env.lean_vector import LeanVectorEnv
        return LeanVectorEnv(n, config, max_episode_steps, info_keys, camera=camera)
    if mode == "worker":
        from rl_sar.env.worker_vector import WorkerVectorEnv
        return WorkerVectorEnv(n, config, max_episode_steps, info_keys, n_workers=n_workers, camera=camera)
    fns = [lambda: make_kept_env(config, max_episode_steps, info_keys, camera) for _ in range(n)]
    cls = SyncVectorEnv if mode == "sync" else AsyncVectorEnv
    return cls(fns, autoreset_mode=AutoresetMode.SAME_STEP)
