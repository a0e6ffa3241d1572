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

from rl_sar.config import MAX_EPISODE_STEPS, DQNConfig, EnvConfig, TrainConfig, from_dict, to_dict
from rl_sar.dqn.agent import DQNAgent
from rl_sar.dqn.checkpoint import CHECKPOINT_FORMAT, load_checkpoint, rng_state, save_atomic, set_rng_state
from rl_sar.dqn.evaluate import TRAIN_SEED_LIMIT, evaluate_policy, format_row, snapshot_name, test_run
from rl_sar.dqn.replay_buffer import ReplayBuffer
from rl_sar.dqn.schedules import exponential_epsilon
from rl_sar.env.vector import make_env, make_vector_env

logger = logging.getLogger(__name__)

RESUME_FILE = "resume.pt"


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
                                   max_episode_steps=MAX_EPISODE_STEPS, info_keys=("termination_reason",))
        obs_dim = int(np.prod(self.vec.single_observation_space.shape))
        n_actions = int(self.vec.single_action_space.n)
        self.agent = DQNAgent(obs_dim, n_actions, dqn_config, self.agent_rng, device=train_config.device)
        self.buffer = ReplayBuffer(dqn_config.buffer_size, obs_dim, self.buffer_rng)
        # One env per validation arena: each is built once, not at every evaluation.
        self.eval_envs = [make_env(env_config, MAX_EPISODE_STEPS) for _ in range(train_config.eval_arenas)]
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
            "buffer_rng": rng_state(self.buffer_rng),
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
        set_rng_state(self.buffer_rng, ck["buffer_rng"])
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
        # Both stay below TRAIN_SEED_LIMIT, under the validation and test arenas' seeds.
        env_seed = (cfg.seed * 1000) % (TRAIN_SEED_LIMIT - n_envs) if not resume else int(
            np.random.SeedSequence([cfg.seed, self.step]).generate_state(1)[0] % (TRAIN_SEED_LIMIT - n_envs))
        obs, _ = self.vec.reset(seed=env_seed)
        overlap = cfg.vector_mode in ("async", "worker")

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
                # The gradient steps due at this vector step learn from the buffer as it was before the
                # step (a delay of n_envs transitions out of buffer_size). Taking them while the envs step
                # makes no difference to what is learned, so every vector mode fills the same buffer with
                # the same transitions; with "worker" the envs step on the other core meanwhile.
                if overlap:
                    self.vec.step_async(actions)
                    learn(prev, prev + n_envs)
                    next_obs, rewards, terminated, truncated, infos = self.vec.step_wait()
                else:
                    learn(prev, prev + n_envs)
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
            train_wall_s = time.perf_counter() - t_start
            test_rows = self._test(writer)
        finally:
            bar.close()
            writer.close()
        return {"step": self.step, "best": self.best, "last_eval": self.last_eval, "test": test_rows,
                "wall_time_s": train_wall_s, "test_wall_s": time.perf_counter() - t_start - train_wall_s}

    def _test(self, writer) -> list[dict]:
        """best.pt and final.pt on the test set (held-out arenas); rows appended to test.jsonl."""
        if not self.cfg.test_episodes:
            return []
        rows = test_run(self.run_dir, snapshots=False, episodes=self.cfg.test_episodes,
                        arenas=self.cfg.test_arenas)
        for row in rows:
            for key in ("success_rate", "collision_rate", "timeout_rate"):
                writer.add_scalar(f"test/{row['checkpoint']}_{key}", row[key], row["step"])
            logger.info("test set: %s", format_row(row))
        return rows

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
        # A small policy snapshot per validation: the test-set learning curve is measured on these later
        # (python -m rl_sar.dqn.evaluate RUN_DIR --snapshots), not here, to keep training fast.
        save_atomic({"format": CHECKPOINT_FORMAT, "q_net": self.agent.q_net.state_dict(), "step": self.step,
                     "env_config": to_dict(self.env_config), "dqn_config": to_dict(self.dqn_config), "eval": record},
                    self.ckpt_dir / f"{snapshot_name(self.step)}.pt")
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
