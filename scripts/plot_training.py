#!/usr/bin/env python
"""Training curve of a run from its eval.jsonl: validation success / collision / timeout rate and mean reward.

    python scripts/plot_training.py runs/<run> [--out docs/training_curve.png]
"""
import argparse
import json
import sys
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--out", default=None, help="PNG path (default: RUN_DIR/training_curve.png)")
    args = parser.parse_args()
    rows = [json.loads(line) for line in (Path(args.run_dir) / "eval.jsonl").read_text().splitlines() if line.strip()]
    if not rows:
        raise SystemExit(f"no evaluations in {args.run_dir}/eval.jsonl")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] / 1000 for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, colour in (("success_rate", "tab:green"), ("collision_rate", "tab:red"), ("timeout_rate", "tab:orange")):
        ax1.plot(steps, [r[key] for r in rows], "o-", ms=3, color=colour, label=key.replace("_", " "))
    ax1.set_ylim(0, 1)
    ax1.set_xlabel("training steps (thousands)")
    ax1.set_title("greedy policy on the fixed validation episodes (unseen arenas)", fontsize=9)
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(steps, [r["mean_reward"] for r in rows], "o-", ms=3, color="tab:blue", label="mean reward")
    ax2b = ax2.twinx()
    ax2b.plot(steps, [r["mean_ep_length"] for r in rows], "s--", ms=3, color="tab:gray", label="mean episode length")
    ax2.set_xlabel("training steps (thousands)")
    ax2.set_ylabel("eval/mean_reward")
    ax2b.set_ylabel("eval/mean_ep_length")
    ax2.grid(alpha=0.3)
    handles = ax2.get_legend_handles_labels()[0] + ax2b.get_legend_handles_labels()[0]
    ax2.legend(handles=handles, loc="upper center", fontsize=8)
    fig.tight_layout()
    out = Path(args.out) if args.out else Path(args.run_dir) / "training_curve.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
