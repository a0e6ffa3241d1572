"""``train.py``: the run directory's contract, resume after a kill, and bad input.

The smoke and resume runs are real subprocesses of the command line (a few
thousand transitions each); the error cases call ``main`` in-process, since
argparse and the run-directory checks fail before any env steps.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rl_sar.dqn.checkpoint import load_checkpoint, load_policy
from rl_sar.dqn.trainer import load_run_configs
from rl_sar.train_cli import main

ROOT = Path(__file__).resolve().parents[1]
TRAIN_PY = ROOT / "train.py"
EVAL_KEYS = ("step", "mean_reward", "mean_ep_length", "success_rate", "collision_rate")
TB_SCALARS = ("eval/mean_reward", "eval/mean_ep_length", "eval/success_rate", "eval/collision_rate",
              "rollout/ep_rew_mean", "rollout/ep_len_mean", "train/loss", "train/q_mean", "train/epsilon",
              "time/fps")


def _train(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TRAIN_PY), *args, "--progress-bar", "false"], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _eval_lines(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("smoke") / "run"
    proc = _train("--total-steps", "3000", "--eval-freq", "1500", "--eval-episodes", "4", "--eval-arenas", "1",
                  "--learning-starts", "500", "--test-episodes", "6", "--test-arenas", "3", "--run-dir", str(run_dir))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"run directory: {run_dir}" in proc.stdout
    return run_dir


def test_smoke_run_writes_config_evals_and_checkpoints(smoke_run):
    run_dir = smoke_run
    env_cfg, dqn_cfg, train_cfg = load_run_configs(run_dir)
    assert (train_cfg.total_steps, train_cfg.eval_freq, dqn_cfg.learning_starts) == (3000, 1500, 500)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["autoreset_mode"] == "SAME_STEP"

    evals = _eval_lines(run_dir)
    assert [e["step"] for e in evals] == [1500, 3000]
    for e in evals:
        assert all(k in e for k in EVAL_KEYS), e
        assert 0.0 <= e["success_rate"] <= 1.0 and 0.0 <= e["collision_rate"] <= 1.0
        assert 1 <= e["mean_ep_length"] <= 200

    final = load_checkpoint(run_dir / "checkpoints" / "final.pt")
    assert final["step"] == 3000
    best = load_checkpoint(run_dir / "checkpoints" / "best.pt")
    assert best["eval"]["step"] in (1500, 3000)
    assert best["eval"] in evals
    net = load_policy(run_dir / "checkpoints" / "best.pt", obs_dim=38, n_actions=7)
    assert net.obs_dim == 38 and net.n_actions == 7
    # a policy snapshot per validation, for the test-set learning curve
    snaps = sorted(p.name for p in (run_dir / "checkpoints").glob("step_*.pt"))
    assert snaps == ["step_00001500.pt", "step_00003000.pt"]


def test_smoke_run_ends_with_best_and_final_on_the_test_set(smoke_run):
    rows = [json.loads(line) for line in (smoke_run / "test.jsonl").read_text().splitlines()]
    assert sorted(r["checkpoint"] for r in rows) == ["best", "final"]
    for r in rows:
        assert (r["episodes"], r["arenas"]) == (6, 3)
        assert r["success_rate"] + r["collision_rate"] + r["timeout_rate"] + r["out_of_bounds_rate"] == pytest.approx(1)
        lo, hi = r["success_ci95"]
        assert 0.0 <= lo <= r["success_rate"] <= hi <= 1.0
    assert {r["checkpoint"]: r["step"] for r in rows}["final"] == 3000


def test_smoke_run_writes_tensorboard_scalars_and_hyperparameters(smoke_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = list(smoke_run.glob("events.out.tfevents.*"))
    assert events, list(smoke_run.iterdir())
    acc = EventAccumulator(str(smoke_run), size_guidance={"scalars": 0, "tensors": 0})
    acc.Reload()
    tags = acc.Tags()
    missing = [t for t in TB_SCALARS if t not in tags["scalars"]]
    assert not missing, (missing, tags["scalars"])
    assert [e.step for e in acc.Scalars("eval/success_rate")] == [1500, 3000]
    assert all(e.value > 0 for e in acc.Scalars("time/fps"))
    epsilons = [e.value for e in acc.Scalars("train/epsilon")]
    assert epsilons == sorted(epsilons, reverse=True) and 0 < epsilons[-1] < 1
    text_tags = [t for t in tags["tensors"] if t.startswith("hyperparameters")]
    assert text_tags, tags["tensors"]
    text = acc.Tensors(text_tags[0])[0].tensor_proto.string_val[0].decode()
    assert "dqn.learning_rate" in text and "train.total_steps | 3000" in text


def test_resume_after_a_kill_continues_from_the_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    total = 6000
    args = ["--total-steps", str(total), "--checkpoint-freq", "1000", "--eval-freq", "1000", "--eval-episodes", "2",
            "--eval-arenas", "1", "--learning-starts", "500", "--obstacle-density", "0", "--max-episode-steps",
            "60", "--test-episodes", "2", "--test-arenas", "1", "--run-dir", str(run_dir)]
    resume_ck = run_dir / "checkpoints" / "resume.pt"
    proc = subprocess.Popen([sys.executable, str(TRAIN_PY), *args, "--progress-bar", "false"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        while not resume_ck.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert resume_ck.exists(), "no periodic checkpoint appeared"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        stderr = proc.communicate(timeout=30)[1]
    assert proc.returncode == -signal.SIGKILL, stderr[-2000:]
    ck_step = load_checkpoint(resume_ck)["step"]
    assert 1000 <= ck_step < total and ck_step % 1000 == 0
    assert not (run_dir / "checkpoints" / "final.pt").exists()
    before = _eval_lines(run_dir)
    assert before and before[0]["step"] == 1000

    done = _train("--resume", "--run-dir", str(run_dir))
    assert done.returncode == 0, done.stderr[-3000:]
    restored = [int(m) for m in re.findall(r"resumed .* at step (\d+)", done.stderr)]
    assert restored == [ck_step], done.stderr[-2000:]

    after = _eval_lines(run_dir)
    steps = [e["step"] for e in after]
    assert steps == list(range(1000, total + 1, 1000))  # no gap, no duplicate evaluation
    kept = [e for e in before if e["step"] <= ck_step]
    assert after[:len(kept)] == kept  # the history up to the checkpoint is kept as it was
    assert load_checkpoint(run_dir / "checkpoints" / "final.pt")["step"] == total
    assert load_checkpoint(resume_ck)["step"] == total


def test_resume_without_a_run_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--resume"])
    assert exc.value.code == 2
    assert "--run-dir" in capsys.readouterr().err
    missing = tmp_path / "no_such_run"
    with pytest.raises(SystemExit) as exc:
        main(["--resume", "--run-dir", str(missing)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "no config.json" in err and str(missing) in err and "Traceback" not in err


def test_resume_of_a_run_without_a_checkpoint_is_a_clear_error(smoke_run, tmp_path, capsys):
    run_dir = tmp_path / "started"
    run_dir.mkdir()
    (run_dir / "config.json").write_text((smoke_run / "config.json").read_text())
    assert main(["--resume", "--run-dir", str(run_dir), "--progress-bar", "false"]) == 2
    err = capsys.readouterr().err
    assert "nothing to resume" in err and str(run_dir) in err


def test_a_new_run_in_an_existing_run_dir_is_refused(smoke_run, capsys):
    before = (smoke_run / "eval.jsonl").read_text()
    assert main(["--run-dir", str(smoke_run), "--total-steps", "100", "--progress-bar", "false"]) == 2
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--resume" in err
    assert (smoke_run / "eval.jsonl").read_text() == before  # nothing overwritten


@pytest.mark.parametrize("flag, value, field", [
    ("--total-steps", "0", "total_steps"),
    ("--learning-rate", "-1", "learning_rate"),
    ("--gamma", "2", "gamma"),
])
def test_bad_values_are_rejected_naming_the_value(flag, value, field, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main([flag, value, "--run-dir", str(tmp_path / "never")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error" in err and field in err
    assert re.search(rf"got {re.escape(value)}(\.0)?\b", err), err
    assert not (tmp_path / "never").exists()
