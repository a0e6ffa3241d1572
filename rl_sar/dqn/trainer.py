"""The training loop of paper Fig. 3: a vector of SAR envs, epsilon-greedy DQN, replay, evaluation, resume.

This is where the DQN meets the environment (DESIGN.md's layering rule): the
agent and the buffer see only arrays; this module builds the envs.

Counting: a *step* is one transition, as Stable-Baselines3 counts
``total_timesteps``; with 4 envs one vector step is 4 steps. ``train_freq``,
``learning_starts``, ``target_update_interval``, ``eval_freq`` and the epsilon
schedule all count transitions.
"""

from __future__ import annotations

import collections
import json
import logging
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np
import torch

from rl_sar.config import DQNConfig, EnvConfig, TrainConfig, from_dict, to_dict
from rl_sar.dqn.agent import (CHECKPOINT_FORMAT, DQNAgent, _rng_state, _set_rng_state, load_checkpoint,
                              save_atomic)
from rl_sar.dqn.replay_buffer import ReplayBuffer
from rl_sar.dqn.schedules import exponential_epsilon
from rl_sar.env.vector import make_env, make_vector_env

logger = logging.getLogger(__name__)

# Validation arenas use seeds that training never draws: training arenas come from [0, 2**30)
# (SAREnv draws them there) and from the small seeds given to the vector env's reset.
VALIDATION_SEED_BASE = 2**31 - 2**20
EVAL_MAX_EPISODE_STEPS = 200
RESUME_FILE = "resume.pt"


# --------------------------------------------------------------------------------------------------
# Evaluation on a fixed validation set
# --------------------------------------------------------------------------------------------------

def evaluate_policy(policy: Callable[[np.ndarray], np.ndarray], env_config: EnvConfig, episodes: int,
                    arenas: int, seed_base: int = VALIDATION_SEED_BASE, env=None,
                    envs: Optional[Sequence] = None) -> dict[str, Any]:
    """Greedy rollouts on a fixed set of episodes: the same arenas, starts and goals every call.

    Episodes are spread over ``arenas`` arenas (seeds ``seed_base + k``); in
    each, the first reset gets the arena's seed and later resets continue its
    rng, so the set is fixed. Outcomes are counted once per episode, on its
    last step (the public code counted success per step and reported 0.0).
    ``envs``: one env per arena, kept between calls so that no arena is rebuilt
    (an env resets a seed it already holds without building it again).
    """
    own_env = env is None and envs is None
    if own_env:
        env = make_env(env_config, EVAL_MAX_EPISODE_STEPS)
    per_arena = [episodes // arenas + (1 if k < episodes % arenas else 0) for k in range(arenas)]
    returns, lengths, reasons = [], [], collections.Counter()
    action_counts = np.zeros((env or envs[0]).action_space.n, dtype=np.int64)
    try:
        for k, n_ep in enumerate(per_arena):
            if envs is not None:
                env = envs[k]
            for e in range(n_ep):
                obs, _ = env.reset(seed=seed_base + k) if e == 0 else env.reset()
                ep_return, ep_len, done = 0.0, 0, False
                while not done:
                    action = int(policy(obs[None])[0])
                    action_counts[action] += 1
                    obs, reward, terminated, truncated, info = env.step(action)
                    ep_return += reward
                    ep_len += 1
                    done = terminated or truncated
                returns.append(ep_return)
                lengths.append(ep_len)
                reasons[info["termination_reason"]] += 1
    finally:
        if own_env:
            env.close()
    n = len(returns)
    return {
        "mean_reward": float(np.mean(returns)),
        "mean_ep_length": float(np.mean(lengths)),
        "success_rate": reasons["success"] / n,
        "collision_rate": reasons["collision"] / n,
        "timeout_rate": reasons["timeout"] / n,
        "out_of_bounds_rate": reasons["out_of_bounds"] / n,
        "hover_fraction": float(action_counts[0] / max(1, action_counts.sum())),
        "action_histogram": action_counts.tolist(),
        "episodes": n,
    }


# --------------------------------------------------------------------------------------------------
# The trainer
# --------------------------------------------------------------------------------------------------

class Trainer:
    """Runs (or resumes) one training run into ``run_dir``."""

    def __init__(self, env_config: EnvConfig, dqn_config: DQNConfig, train_config: TrainConfig,
                 run_dir: str | os.PathLike) -> None:
        self.env_config, self.dqn_config, self.cfg = env_config, dqn_config, train_config
        self.run_dir = Path(run_dir)
        self.ckpt_dir = self.run_dir / "checkpoints"
        torch.set_num_threads(train_config.torch_threads)
        seeds = np.random.SeedSequence(train_config.seed).spawn(2)
        self.agent_rng = np.random.default_rng(seeds[0])
        self.buffer_rng = np.random.default_rng(seeds[1])
        torch.manual_seed(train_config.seed)
        self.vec = make_vector_env(train_config.n_envs, env_config, mode=train_config.vector_mode,
                                   max_episode_steps=EVAL_MAX_EPISODE_STEPS, info_keys=("termination_reason",))
        obs_dim = int(np.prod(self.vec.single_observation_space.shape))
        n_actions = int(self.vec.single_action_space.n)
        self.agent = DQNAgent(obs_dim, n_actions, dqn_config, self.agent_rng, device=train_config.device)
        self.buffer = ReplayBuffer(dqn_config.buffer_size, obs_dim, self.buffer_rng)
        # One env per validation arena: each is built once, not at every evaluation.
        self.eval_envs = [make_env(env_config, EVAL_MAX_EPISODE_STEPS) for _ in range(train_config.eval_arenas)]
        self.step = 0
        self.episodes = 0
        self.best: dict[str, Any] | None = None
        self.recent_returns: collections.deque = collections.deque(maxlen=100)
        self.recent_lengths: collections.deque = collections.deque(maxlen=100)
        self.recent_success: collections.deque = collections.deque(maxlen=100)
        self.last_eval: dict[str, Any] | None = None

    # --- files -----------------------------------------------------------------------------------

    def _config_payload(self) -> dict:
        return {
            "env": to_dict(self.env_config),
            "dqn": to_dict(self.dqn_config),
            "train": to_dict(self.cfg),
            "rl_sar_version": _version(),
            "torch_version": torch.__version__,
            "python": platform.python_version(),
            "command": " ".join(sys.argv),
            "step_unit": "transition (as SB3's total_timesteps); target_update_interval counts transitions",
            "autoreset_mode": "SAME_STEP",
        }

    def _checkpoint(self, with_buffer: bool) -> dict:
        ck = {
            "format": CHECKPOINT_FORMAT,
            "step": self.step,
            "episodes": self.episodes,
            "env_config": to_dict(self.env_config),
            "dqn_config": to_dict(self.dqn_config),
            "train_config": to_dict(self.cfg),
            "torch_rng": torch.get_rng_state(),
            "buffer_rng": _rng_state(self.buffer_rng),
            "best": self.best,
            "last_eval": self.last_eval,
            "recent": {"returns": list(self.recent_returns), "lengths": list(self.recent_lengths),
                       "success": list(self.recent_success)},
            **self.agent.state_dict(),
        }
        if with_buffer:
            ck["replay_buffer"] = self.buffer.state_dict()
        return ck

    def _restore(self, ck: dict) -> None:
        self.agent.load_state_dict(ck)
        if "replay_buffer" in ck:
            self.buffer.load_state_dict(ck["replay_buffer"])
        _set_rng_state(self.buffer_rng, ck["buffer_rng"])
        torch.set_rng_state(ck["torch_rng"])
        self.step = int(ck["step"])
        self.episodes = int(ck["episodes"])
        self.best = ck.get("best")
        self.last_eval = ck.get("last_eval")
        recent = ck.get("recent") or {}
        self.recent_returns.extend(recent.get("returns", []))
        self.recent_lengths.extend(recent.get("lengths", []))
        self.recent_success.extend(recent.get("success", []))

    # --- the loop -------------------------------------------------------------------------------

    def run(self, resume: bool = False) -> dict[str, Any]:
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        cfg, dcfg = self.cfg, self.dqn_config
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        eval_path = self.run_dir / "eval.jsonl"
        resume_path = self.ckpt_dir / RESUME_FILE
        if resume:
            if not resume_path.is_file():
                raise FileNotFoundError(f"--resume: no {resume_path}; nothing to resume in {self.run_dir}")
            self._restore(load_checkpoint(resume_path))
            _truncate_eval_history(eval_path, self.step)
            logger.info("resumed %s at step %d (%d transitions in the replay buffer)",
                        self.run_dir, self.step, len(self.buffer))
        else:
            if resume_path.exists() or eval_path.exists():
                raise FileExistsError(f"{self.run_dir} already holds a run; pass --resume to continue it "
                                      f"or choose another --run-dir")
            self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "config.json").write_text(json.dumps(self._config_payload(), indent=2))

        writer = SummaryWriter(str(self.run_dir), purge_step=self.step if resume else None)
        if not resume:
            writer.add_text("hyperparameters", _markdown_table(self._config_payload()), 0)

        n_envs = cfg.n_envs
        # A resumed run restarts its episodes; the seed depends on the step so arenas differ from the start's.
        env_seed = cfg.seed * 1000 if not resume else int(np.random.SeedSequence([cfg.seed, self.step])
                                                          .generate_state(1)[0] % 2**30)
        obs, _ = self.vec.reset(seed=env_seed)
        overlap = cfg.vector_mode == "async"

        def learn(before: int, after: int) -> None:
            """The gradient steps due between transition counts ``before`` and ``after``."""
            if after < dcfg.learning_starts:
                return
            n_rounds = after // dcfg.train_freq - before // dcfg.train_freq
            for _ in range(n_rounds * dcfg.gradient_steps):
                stats = self.agent.update(self.buffer.sample(dcfg.batch_size))
                losses.append(stats["loss"])
                q_means.append(stats["q_mean"])
        ep_return = np.zeros(n_envs)
        ep_len = np.zeros(n_envs, dtype=np.int64)
        losses, q_means = [], []
        t_start, step_start = time.perf_counter(), self.step
        bar = tqdm(total=cfg.total_steps, initial=self.step, unit="step", disable=not cfg.progress_bar,
                   dynamic_ncols=True, mininterval=0.5)
        try:
            while self.step < cfg.total_steps:
                epsilon = exponential_epsilon(self.step, dcfg.eps_start, dcfg.eps_min, dcfg.eps_decay)
                actions = self.agent.act(obs, epsilon)
                prev = self.step
                if overlap:
                    # The async envs step in their own processes while this one learns: the gradient
                    # steps due now use the buffer as it was one vector step ago, a one-step delay that
                    # changes nothing in expectation and puts the second CPU core to work.
                    self.vec.step_async(actions)
                    learn(prev, prev + n_envs)
                    next_obs, rewards, terminated, truncated, infos = self.vec.step_wait()
                else:
                    next_obs, rewards, terminated, truncated, infos = self.vec.step(actions)
                done = np.logical_or(terminated, truncated)
                # SAME_STEP autoreset: where an episode ended, next_obs is already the reset observation;
                # the transition's real s' is final_obs. terminated (not truncated) stops bootstrapping.
                real_next = next_obs
                if done.any():
                    real_next = next_obs.copy()
                    for i in np.flatnonzero(done):
                        real_next[i] = infos["final_obs"][i]
                self.buffer.add(obs, actions, rewards, real_next, terminated)
                obs = next_obs
                ep_return += rewards
                ep_len += 1
                if done.any():
                    final_info = infos["final_info"]
                    for i in np.flatnonzero(done):
                        self.recent_returns.append(float(ep_return[i]))
                        self.recent_lengths.append(int(ep_len[i]))
                        self.recent_success.append(final_info["termination_reason"][i] == "success")
                        self.episodes += 1
                    ep_return[done] = 0.0
                    ep_len[done] = 0

                self.step = prev + n_envs
                if not overlap:
                    learn(prev, self.step)
                if self.step // dcfg.target_update_interval > prev // dcfg.target_update_interval:
                    self.agent.sync_target()
                bar.update(n_envs)

                if self.step // cfg.log_freq > prev // cfg.log_freq:
                    fps = (self.step - step_start) / max(1e-9, time.perf_counter() - t_start)
                    writer.add_scalar("train/epsilon", epsilon, self.step)
                    writer.add_scalar("time/fps", fps, self.step)
                    if losses:
                        writer.add_scalar("train/loss", float(np.mean(losses)), self.step)
                        writer.add_scalar("train/q_mean", float(np.mean(q_means)), self.step)
                        losses.clear()
                        q_means.clear()
                    if self.recent_returns:
                        writer.add_scalar("rollout/ep_rew_mean", float(np.mean(self.recent_returns)), self.step)
                        writer.add_scalar("rollout/ep_len_mean", float(np.mean(self.recent_lengths)), self.step)
                        writer.add_scalar("rollout/success_rate", float(np.mean(self.recent_success)), self.step)
                    bar.set_postfix(sps=f"{fps:.0f}", eps=f"{epsilon:.3f}",
                                    eval_success="-" if self.last_eval is None
                                    else f"{self.last_eval['success_rate']:.2f}", refresh=False)

                final = self.step >= cfg.total_steps
                if self.step // cfg.eval_freq > prev // cfg.eval_freq or final:
                    self._evaluate(writer, eval_path, epsilon, time.perf_counter() - t_start)
                if self.step // cfg.checkpoint_freq > prev // cfg.checkpoint_freq or final:
                    save_atomic(self._checkpoint(with_buffer=True), resume_path)
            save_atomic(self._checkpoint(with_buffer=False), self.ckpt_dir / "final.pt")
        finally:
            bar.close()
            writer.close()
        return {"step": self.step, "best": self.best, "last_eval": self.last_eval,
                "wall_time_s": time.perf_counter() - t_start}

    def _evaluate(self, writer, eval_path: Path, epsilon: float, wall_s: float) -> None:
        cfg = self.cfg
        metrics = evaluate_policy(self.agent.greedy, self.env_config, cfg.eval_episodes, cfg.eval_arenas,
                                  envs=self.eval_envs)
        record = {"step": self.step, **{k: metrics[k] for k in (
            "mean_reward", "mean_ep_length", "success_rate", "collision_rate", "timeout_rate",
            "out_of_bounds_rate", "hover_fraction")}, "epsilon": epsilon, "wall_time_s": round(wall_s, 2)}
        with open(eval_path, "a") as fh:
            fh.write(json.dumps(record) + "\n")
        for key in ("mean_reward", "mean_ep_length", "success_rate", "collision_rate", "timeout_rate",
                    "hover_fraction"):
            writer.add_scalar(f"eval/{key}", metrics[key], self.step)
        writer.flush()
        self.last_eval = record
        key = (record["success_rate"], record["mean_reward"])
        if self.best is None or key > (self.best["success_rate"], self.best["mean_reward"]):
            self.best = record
            ck = self._checkpoint(with_buffer=False)
            ck["eval"] = record
            save_atomic(ck, self.ckpt_dir / "best.pt")
        logger.info("step %d: success %.2f collision %.2f timeout %.2f reward %.2f", self.step,
                    record["success_rate"], record["collision_rate"], record["timeout_rate"],
                    record["mean_reward"])

    def close(self) -> None:
        self.vec.close()
        for env in self.eval_envs:
            env.close()


def _truncate_eval_history(path: Path, step: int) -> None:
    """Keep the evaluations up to the resume point; later ones are redone from the restored state."""
    if not path.exists():
        return
    kept = [line for line in path.read_text().splitlines() if line.strip() and json.loads(line)["step"] <= step]
    tmp = path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(line + "\n" for line in kept))
    os.replace(tmp, path)


def _markdown_table(payload: dict) -> str:
    rows = ["| parameter | value |", "|---|---|"]
    for section in ("env", "dqn", "train"):
        for k, v in payload[section].items():
            rows.append(f"| {section}.{k} | {v} |")
    return "\n".join(rows)


def _version() -> str:
    from rl_sar import __version__
    return __version__


def load_run_configs(run_dir: str | os.PathLike) -> tuple[EnvConfig, DQNConfig, TrainConfig]:
    """The configs a run was started with, from its config.json."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"no config.json in {run_dir}: is it a run directory?")
    data = json.loads(path.read_text())
    return from_dict(EnvConfig, data["env"]), from_dict(DQNConfig, data["dqn"]), from_dict(TrainConfig, data["train"])


def export_policy(checkpoint: str | os.PathLike, out: str | os.PathLike) -> dict:
    """Write a small file with only what evaluation needs: the Q-network, the configs, the validation figures."""
    ck = load_checkpoint(checkpoint)
    small = {"format": CHECKPOINT_FORMAT, "q_net": ck["q_net"], "step": ck["step"],
             "env_config": ck["env_config"], "dqn_config": ck["dqn_config"], "eval": ck.get("eval"),
             "source": str(checkpoint)}
    save_atomic(small, out)
    return small
