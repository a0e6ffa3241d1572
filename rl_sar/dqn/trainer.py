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
import functools
import json
import logging
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np
import torch

from rl_sar.config import MAX_EPISODE_STEPS, DQNConfig, EnvConfig, TrainConfig, from_dict, to_dict
from rl_sar.dqn.agent import DQNAgent
from rl_sar.dqn.checkpoint import (CHECKPOINT_FORMAT, load_checkpoint_or_previous, previous_path, rng_state,
                                   save_atomic, save_keeping_previous, set_rng_state)
from rl_sar.dqn.evaluate import TRAIN_SEED_LIMIT, evaluate_policy, format_row, snapshot_name, test_run
from rl_sar.dqn.replay_buffer import ReplayBuffer
from rl_sar.dqn.schedules import exponential_epsilon
from rl_sar.env.vector import make_env, make_vector_env
from rl_sar.interrupts import Interrupted, StopSignals
from rl_sar.out_dirs import free_name, make_dir

logger = logging.getLogger(__name__)

RESUME_FILE = "resume.pt"
# TrainConfig fields a resumed run may change: how long, on what hardware, how often it reports.
# Everything else decides what is learned or how it is measured, and stays as the run began.
RESUME_CHANGEABLE = ("total_steps", "run_dir", "device", "torch_threads", "progress_bar", "log_freq",
                     "eval_freq", "checkpoint_freq", "test_episodes", "test_arenas", "vector_mode")


def _abortable(method: Callable) -> Callable:
    """A SIGINT/SIGTERM during ``method`` (an evaluation: redone from the resume checkpoint) stops it at once.

    What the method may have changed before the signal (the best record) is put back, so that the
    resume checkpoint holds the state from before it, and the evaluation can be run again whole.
    """
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        stop = getattr(self, "_stop", None)
        if stop is None:
            return method(self, *args, **kwargs)
        saved = (self.best, self.last_eval)
        try:
            with stop.abortable():
                return method(self, *args, **kwargs)
        except Interrupted as exc:
            self.best, self.last_eval = saved
            exc.phase = method.__name__
            raise
    return wrapper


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
        self._stop: StopSignals | None = None
        self._saved_step: int | None = None  # step of the newest resume checkpoint on disk
        self._eval_pending = False  # an interrupted evaluation at self.step, redone on resume

    # --- files -----------------------------------------------------------------------------------

    def _config_payload(self) -> dict:
        return {
            "env": to_dict(self.env_config),
            "dqn": to_dict(self.dqn_config),
            "train": to_dict(self.cfg),
            "rl_sar_version": _version(),
            "torch_version": torch.__version__,
            "python": platform.python_version(),
            "command": shlex.join(sys.argv),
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

    def _save_resume(self, path: Path) -> None:
        ck = self._checkpoint(with_buffer=True)
        ck["eval_pending"] = self._eval_pending
        save_keeping_previous(ck, path)
        self._saved_step = self.step

    def _start(self, resume: bool, eval_path: Path, resume_path: Path) -> None:
        """The resume-or-restart decision, then config.json with this command appended to its history.

        A run directory can always be continued: from ``resume.pt``; from ``resume.prev.pt`` when the
        newest is unreadable; and, when the run stopped before its first resume checkpoint, from
        step 0 with its own config.json (its evaluations so far are set aside).
        """
        make_dir(self.run_dir, "--run-dir")
        config_path = self.run_dir / "config.json"
        previous_config = None
        if resume:
            if config_path.is_file():
                previous_config = json.loads(config_path.read_text())
            try:
                ck, source, problem = load_checkpoint_or_previous(resume_path)
            except FileNotFoundError:
                ck = None
            except ValueError as exc:
                raise ValueError(f"--resume: {exc}. Nothing to resume from: move {resume_path} away and "
                                 f"pass --resume again to start the run from step 0 with its config.json") from None
            if ck is None:
                self._restart_from_zero(eval_path)
            else:
                if problem:
                    logger.warning("%s; resuming from the previous resume checkpoint %s instead", problem, source)
                if self.cfg.total_steps < int(ck["step"]):
                    raise ValueError(f"--total-steps {self.cfg.total_steps} is below the {int(ck['step'])} steps "
                                     f"{self.run_dir} has already done; give at least that, or leave it out")
                self._restore(ck)
                self._saved_step = self.step
                self._eval_pending = bool(ck.get("eval_pending", False))
                # An evaluation interrupted at this step is redone whole; a line it may have written goes.
                _truncate_eval_history(eval_path, self.step - 1 if self._eval_pending else self.step)
                logger.info("resumed %s at step %d (%d transitions in the replay buffer)",
                            self.run_dir, self.step, len(self.buffer))
        else:
            held = [p for p in (resume_path, previous_path(resume_path), eval_path, config_path) if p.exists()]
            if held:
                how = ("pass --resume to continue it" if resume_path.exists() or previous_path(resume_path).exists()
                       else "it stopped before its first resume checkpoint: pass --resume to start it again "
                            "from step 0 with its own config.json")
                raise FileExistsError(f"--run-dir {self.run_dir} already holds a run ({held[0].name}); {how}, "
                                      f"or choose another --run-dir (e.g. {free_name(self.run_dir)})")
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        payload = self._config_payload()
        history = list((previous_config or {}).get("commands") or [])
        if previous_config is not None:
            payload["command"] = previous_config.get("command", payload["command"])
            if not history and previous_config.get("command"):
                history.append({"command": previous_config["command"], "resume": False, "from_step": 0})
        entry = {"command": shlex.join(sys.argv), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                 "resume": resume, "from_step": self.step}
        if previous_config is not None:
            old_train = previous_config.get("train", {})
            changed = {k: v for k, v in to_dict(self.cfg).items() if k in old_train and old_train[k] != v}
            if changed:
                entry["changed"] = changed
        history.append(entry)
        payload["commands"] = history
        tmp = config_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(payload, indent=2))
        os.replace(tmp, config_path)

    def _restart_from_zero(self, eval_path: Path) -> None:
        """--resume of a run that stopped before its first resume checkpoint: step 0, the same config."""
        due = min(self.cfg.checkpoint_freq, self.cfg.total_steps)
        stale = [p for p in (self.ckpt_dir / "best.pt", self.ckpt_dir / "final.pt") if p.exists()]
        stale += sorted(self.ckpt_dir.glob(f"{snapshot_name(0)[:5]}*.pt")) if self.ckpt_dir.is_dir() else []
        for path in stale:
            path.unlink()
        _truncate_eval_history(eval_path, -1)
        logger.warning("%s holds no resume checkpoint (the run stopped before its first one, due at step %d): "
                       "starting it again from step 0 with its config.json%s", self.run_dir, due,
                       f"; {len(stale)} checkpoint(s) of the earlier attempt removed" if stale else "")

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
        eval_path = self.run_dir / "eval.jsonl"
        resume_path = self.ckpt_dir / RESUME_FILE
        self._start(resume, eval_path, resume_path)
        resumed = self.step > 0  # a --resume of a run stopped before its first checkpoint starts afresh

        writer = SummaryWriter(str(self.run_dir), purge_step=self.step if resume else None)
        if not resumed:
            writer.add_text("hyperparameters", _markdown_table(self._config_payload()), 0)

        n_envs = cfg.n_envs
        # A resumed run restarts its episodes; the seed depends on the step so arenas differ from the start's.
        # Both stay below TRAIN_SEED_LIMIT, under the validation and test arenas' seeds.
        env_seed = (cfg.seed * 1000) % (TRAIN_SEED_LIMIT - n_envs) if not resumed else int(
            np.random.SeedSequence([cfg.seed, self.step]).generate_state(1)[0] % (TRAIN_SEED_LIMIT - n_envs))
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
        # SIGINT/SIGTERM: the current vector step finishes, then a resume checkpoint at that step
        # (see rl_sar.interrupts); an evaluation or the test set stops at once and is redone on resume.
        stop = self._stop = StopSignals(deferred=True).install()
        interrupted: dict[str, Any] | None = None
        train_wall_s, test_rows = 0.0, []
        try:
            if self._eval_pending:
                self._evaluate(writer, eval_path, exponential_epsilon(
                    self.step, dcfg.eps_start, dcfg.eps_min, dcfg.eps_decay), 0.0)
                self._eval_pending = False
            while self.step < cfg.total_steps and not stop.requested:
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
                    self._save_resume(resume_path)
            if stop.requested:
                clean = Interrupted(stop.signum)
                clean.between_steps = True
                raise clean
            save_atomic(self._checkpoint(with_buffer=False), self.ckpt_dir / "final.pt")
            train_wall_s = time.perf_counter() - t_start
            test_rows = self._test(writer)
        except Interrupted as exc:
            train_wall_s = train_wall_s or time.perf_counter() - t_start
            interrupted = self._interrupted(exc, resume_path)
        finally:
            stop.restore()
            self._stop = None
            bar.close()
            writer.close()
        return {"step": self.step, "best": self.best, "last_eval": self.last_eval, "test": test_rows,
                "wall_time_s": train_wall_s, "test_wall_s": time.perf_counter() - t_start - train_wall_s,
                "interrupted": interrupted}

    def _interrupted(self, exc: Interrupted, resume_path: Path) -> dict[str, Any]:
        """Keep what a stop by signal allows, and say what was kept."""
        phase = getattr(exc, "phase", None)
        status = {"signal": exc.args[0], "signum": exc.signum, "step": self.step}
        if phase == "_test":
            status["kept"] = ("training had finished (final.pt); the test-set evaluation stopped and runs "
                              "again on resume")
        elif phase == "_evaluate" or getattr(exc, "between_steps", False):
            # Between vector steps, or inside an evaluation (redone on resume): the state is consistent.
            self._eval_pending = phase == "_evaluate"
            if self._saved_step != self.step or self._eval_pending:
                with StopSignals(deferred=True):  # a further Ctrl-C must not cut this save short
                    self._save_resume(resume_path)
            status["kept"] = f"saved a resume checkpoint at step {self.step} ({resume_path})"
            if self._eval_pending:
                status["kept"] += f"; the evaluation at step {self.step} is redone on resume"
        elif self._saved_step is not None:
            status["kept"] = (f"stopped at once on a second signal; the resume checkpoint of step "
                              f"{self._saved_step} is kept ({resume_path})")
        else:
            status["kept"] = ("stopped at once on a second signal, before the first resume checkpoint; "
                              "--resume starts the run again from step 0")
        return status

    @_abortable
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

    @_abortable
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
