#!/usr/bin/env python
"""The README's mission table: one column per direction and "all", from eval.py output directories.

    python scripts/mission_table.py eval_out/offline_8x20              # an --all-directions run
    python scripts/mission_table.py eval_out/offline_*                 # or one eval.py --story run per direction

Reads each directory's ``episodes.jsonl`` (one object per mission) and pools them by the
direction read from the story; "all" pools every episode. Rates are over episodes; the time to
rescue is the median over the missions that found the victim; SPL as in ``rl_sar.metrics``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rl_sar.llm.directions import DIRECTIONS  # noqa: E402
from rl_sar.metrics import spl  # noqa: E402

SHORT = {"north": "N", "northeast": "NE", "east": "E", "southeast": "SE", "south": "S", "southwest": "SW",
         "west": "W", "northwest": "NW"}


def load(dirs: list[str]) -> dict[str, list[dict]]:
    by_direction: dict[str, list[dict]] = {}
    for d in dirs:
        path = Path(d) / "episodes.jsonl"
        if not path.is_file():
            raise SystemExit(f"{d}: no episodes.jsonl (is it an eval.py --out directory?)")
        for line in path.read_text().splitlines():
            if line.strip():
                ep = json.loads(line)
                by_direction.setdefault(ep["direction"], []).append(ep)
    return by_direction


def column(eps: list[dict]) -> dict[str, float]:
    outcome = [e["outcome"] for e in eps]
    found = [e["time_to_rescue_s"] for e in eps if e["outcome"] == "success"]
    ok = [e for e in eps if e.get("shortest_path_m") is not None]
    return {
        "episodes": len(eps),
        "success rate": outcome.count("success") / len(eps),
        "collision rate": outcome.count("collision") / len(eps),
        "timeout rate": outcome.count("timeout") / len(eps),
        "median time to rescue (s)": float(np.median(found)) if found else float("nan"),
        "SPL": spl([e["outcome"] == "success" for e in ok], [e["shortest_path_m"] for e in ok],
                   [e["path_length_m"] for e in ok]) if ok else float("nan"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dirs", nargs="+", help="eval.py --out directories")
    args = parser.parse_args(argv)
    by_direction = load(args.dirs)
    names = [d for d in DIRECTIONS if d in by_direction]
    cols = {SHORT.get(d, d): column(by_direction[d]) for d in names}
    cols["all"] = column([e for d in names for e in by_direction[d]])
    rows = list(next(iter(cols.values())))
    print("| | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for row in rows:
        fmt = "{:d}" if row == "episodes" else "{:.1f}" if "(s)" in row else "{:.2f}"
        print(f"| {row} | " + " | ".join(fmt.format(c[row]) for c in cols.values()) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
