#!/usr/bin/env python
"""Export a run's checkpoint as the small policy file eval.py loads by default.

    python scripts/export_policy.py runs/<run>/checkpoints/best.pt [--out rl_sar/checkpoints/sar_dqn.pt]

Keeps only the Q-network, the configs, the step and the validation figures (~30 kB).
"""
import argparse
import sys
from pathlib import Path

from rl_sar.dqn.checkpoint import export_policy

DEFAULT_OUT = Path(__file__).resolve().parent.parent / "rl_sar" / "checkpoints" / "sar_dqn.pt"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", help="a checkpoint written by train.py (best.pt or final.pt)")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="where to write the policy file")
    args = parser.parse_args()
    small = export_policy(args.checkpoint, args.out)
    size = Path(args.out).stat().st_size
    ev = small.get("eval") or {}
    print(f"wrote {args.out} ({size / 1024:.1f} kB) from step {small['step']}: "
          f"validation success {ev.get('success_rate')}, collision {ev.get('collision_rate')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
