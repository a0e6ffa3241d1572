"""The run directory's files: config.json and its command history, the resume-or-restart decision's checks.

A run directory holds ``config.json`` (the configs, versions, the first
command and a ``commands`` history of every start and resume), ``eval.jsonl``
(one validation per line), ``test.jsonl`` (test-set rows), TensorBoard events
and ``checkpoints/`` (``best.pt``, ``final.pt``, ``resume.pt`` with the replay
buffer, ``resume.prev.pt`` kept until the next one is whole, and one policy
snapshot ``step_XXXXXXXX.pt`` per validation).
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Optional

from rl_sar.config import DQNConfig, EnvConfig, TrainConfig, from_dict, to_dict
from rl_sar.dqn.checkpoint import checkpoint_dqn_config, checkpoint_env_config, previous_path
from rl_sar.out_dirs import free_name

RESUME_FILE = "resume.pt"
# TrainConfig fields a resumed run may change: how long, on what hardware, how often it reports.
# Everything else decides what is learned or how it is measured, and stays as the run began.
RESUME_CHANGEABLE = ("total_steps", "run_dir", "device", "torch_threads", "progress_bar", "log_freq",
                     "eval_freq", "checkpoint_freq", "test_episodes", "test_arenas", "vector_mode")


def config_payload(env_config: EnvConfig, dqn_config: DQNConfig, train_config: TrainConfig) -> dict:
    import torch

    from rl_sar import __version__
    return {
        "env": to_dict(env_config),
        "dqn": to_dict(dqn_config),
        "train": to_dict(train_config),
        "rl_sar_version": __version__,
        "torch_version": torch.__version__,
        "python": platform.python_version(),
        "command": shlex.join(sys.argv),
        "step_unit": "transition (as SB3's total_timesteps); target_update_interval counts transitions",
        "autoreset_mode": "SAME_STEP",
    }


def read_config(run_dir: Path) -> Optional[dict]:
    path = Path(run_dir) / "config.json"
    return json.loads(path.read_text()) if path.is_file() else None


def write_config(run_dir: Path, payload: dict, previous: Optional[dict], resume: bool, from_step: int) -> None:
    """config.json with this command appended to the run's history; the first command stays ``command``."""
    history = list((previous or {}).get("commands") or [])
    if previous is not None:
        payload["command"] = previous.get("command", payload["command"])
        if not history and previous.get("command"):
            history.append({"command": previous["command"], "resume": False, "from_step": 0})
    entry = {"command": shlex.join(sys.argv), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
             "resume": resume, "from_step": from_step}
    if previous is not None:
        old_train = previous.get("train", {})
        changed = {k: v for k, v in payload["train"].items() if k in old_train and old_train[k] != v}
        if changed:
            entry["changed"] = changed
    history.append(entry)
    payload["commands"] = history
    path = Path(run_dir) / "config.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2))
    os.replace(tmp, path)


def refuse_reuse(run_dir: Path, resume_path: Path, eval_path: Path) -> None:
    """A fresh start into a directory that holds a run: say how to continue it instead."""
    held = [p for p in (resume_path, previous_path(resume_path), eval_path, Path(run_dir) / "config.json")
            if p.exists()]
    if not held:
        return
    how = ("pass --resume to continue it" if resume_path.exists() or previous_path(resume_path).exists()
           else "it stopped before its first resume checkpoint: pass --resume to start it again "
                "from step 0 with its own config.json")
    raise FileExistsError(f"--run-dir {run_dir} already holds a run ({held[0].name}); {how}, "
                          f"or choose another --run-dir (e.g. {free_name(Path(run_dir))})")


def clear_attempt(ckpt_dir: Path, eval_path: Path) -> list[Path]:
    """Remove what a run that never wrote a resume checkpoint left (it starts again from step 0)."""
    stale = [p for p in (ckpt_dir / "best.pt", ckpt_dir / "final.pt") if p.exists()]
    stale += sorted(ckpt_dir.glob("step_*.pt")) if ckpt_dir.is_dir() else []
    for path in stale:
        path.unlink()
    truncate_eval_history(eval_path, -1)
    return stale


def truncate_eval_history(path: Path, step: int) -> None:
    """Keep the evaluations up to the resume point; later ones are redone from the restored state."""
    if not path.exists():
        return
    kept = [line for line in path.read_text().splitlines() if line.strip() and json.loads(line)["step"] <= step]
    tmp = path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(line + "\n" for line in kept))
    os.replace(tmp, path)


def markdown_table(payload: dict) -> str:
    rows = ["| parameter | value |", "|---|---|"]
    for section in ("env", "dqn", "train"):
        for k, v in payload[section].items():
            rows.append(f"| {section}.{k} | {v} |")
    return "\n".join(rows)


def load_run_configs(run_dir: str | os.PathLike) -> tuple[EnvConfig, DQNConfig, TrainConfig]:
    """The configs a run was started with, from its config.json."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"no config.json in {run_dir}: is it a run directory?")
    data = json.loads(path.read_text())
    # run directories from before an option existed keep the observation and the schedule they had
    return (checkpoint_env_config(data["env"]), checkpoint_dqn_config(data["dqn"]),
            from_dict(TrainConfig, data["train"]))
