"""``python train.py``: train the DQN (paper section 6.2's configuration by default).

Every field of EnvConfig, DQNConfig and TrainConfig is an option (see ``--help``).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import time
from pathlib import Path

from rl_sar.cli_args import add_dataclass_args, dataclass_from_args
from rl_sar.config import DQNConfig, EnvConfig, TrainConfig


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="train.py", description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --run-dir from its last periodic checkpoint "
                             "(its config.json is used; --total-steps may extend it)")
    parser.add_argument("--log-level", default="INFO", help="logging level")
    add_dataclass_args(parser, TrainConfig)
    add_dataclass_args(parser, DQNConfig)
    add_dataclass_args(parser, EnvConfig)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from rl_sar.dqn.trainer import Trainer, load_run_configs

    try:
        if args.resume:
            run_dir = getattr(args, "TrainConfig.run_dir", "")
            if not run_dir:
                parser.error("--resume needs --run-dir DIR of the run to continue")
            env_cfg, dqn_cfg, train_cfg = load_run_configs(run_dir)
            overrides = {k.split(".", 1)[1]: v for k, v in vars(args).items() if k.startswith("TrainConfig.")}
            allowed = {"total_steps", "run_dir", "progress_bar", "device"}
            ignored = sorted(set(overrides) - allowed)
            if ignored:
                logging.warning("--resume uses the run's own config; ignoring %s", ", ".join(ignored))
            train_cfg = dataclasses.replace(train_cfg, **{k: v for k, v in overrides.items() if k in allowed})
        else:
            train_cfg = dataclass_from_args(TrainConfig, args)
            dqn_cfg = dataclass_from_args(DQNConfig, args)
            env_cfg = dataclass_from_args(EnvConfig, args)
            if not train_cfg.run_dir:
                stamp = time.strftime("%Y%m%d-%H%M%S")
                train_cfg = dataclasses.replace(train_cfg, run_dir=str(Path("runs") / f"{stamp}_seed{train_cfg.seed}"))
    except (ValueError, FileNotFoundError) as exc:  # a bad value or no run to resume: say which, as argparse does
        parser.error(str(exc))

    trainer = Trainer(env_cfg, dqn_cfg, train_cfg, train_cfg.run_dir)
    try:
        result = trainer.run(resume=args.resume)
    except (FileExistsError, FileNotFoundError, ValueError) as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    finally:
        trainer.close()
    best = result["best"] or {}
    print(f"run directory: {train_cfg.run_dir}")
    print(f"steps: {result['step']}  wall time: {result['wall_time_s']:.0f} s")
    if best:
        print(f"best validation (step {best['step']}): success {best['success_rate']:.2f}, "
              f"collision {best['collision_rate']:.2f}, timeout {best['timeout_rate']:.2f}, "
              f"mean reward {best['mean_reward']:.2f}  -> {Path(train_cfg.run_dir) / 'checkpoints' / 'best.pt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
