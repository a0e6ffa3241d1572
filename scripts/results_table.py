#!/usr/bin/env python
"""The README's results table: planners side by side on the same episodes.

    python scripts/results_table.py --episodes 20 --out eval_out/results

Runs each planner over the 8 compass directions x --episodes (same seed, so every planner meets the
same arenas, starts and victims), writes one eval directory per planner under --out, and prints a
Markdown table (also saved as results.md). ``--planners`` picks them (default: offline none); add
``local`` (the [local-llm] extra's llama.cpp server, free-form replies) and ``local-schema`` (the same
with JSON-schema constrained decoding, sent in llama.cpp's ``json_object`` form, which
``LocalLLMServer.llm_config`` selects). ``--directions`` restricts the compass directions, for a smoke
run, e.g. ``--episodes 1 --directions north,east --planners local,local-schema``.

The local planners cap each reply at ``--local-max-tokens`` (a correct 4-waypoint reply is about 100
tokens; a small model that rambles would otherwise generate for a minute per call on a CPU) and wait up
to ``--local-read-timeout-s`` for it: the server answers only when the whole reply is generated.
"""
import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from rl_sar.evaluation import RESULT_ROWS as ROWS, EvalConfig, all_direction_stories, run_evaluation
from rl_sar.llm.config import LLMConfig
from rl_sar.llm.directions import DIRECTIONS, parse_direction
from rl_sar.mission import MissionConfig

def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=20, help="episodes per direction")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--planners", default="offline,none",
                        help="comma list of offline, none, local, local-schema, llm, llm-schema")
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--local-model", default=None)
    parser.add_argument("--directions", default=",".join(DIRECTIONS),
                        help="comma list of compass directions to run (default: all 8), e.g. north,east")
    parser.add_argument("--max-steps", type=int, default=MissionConfig().max_steps,
                        help="step budget of each mission (0.1 s each), steps")
    parser.add_argument("--local-max-tokens", type=int, default=160,
                        help="reply cap of the local planners, tokens")
    parser.add_argument("--local-read-timeout-s", type=float, default=120.0,
                        help="how long the local planners wait for a reply, s")
    parser.add_argument("--out", default="eval_out/results")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the evaluations already under --out (refused otherwise)")
    args = parser.parse_args()
    out = Path(args.out)
    wanted = [d.strip().lower() for d in args.directions.split(",") if d.strip()]
    unknown = [d for d in wanted if d not in DIRECTIONS]
    if unknown or not wanted:
        parser.error(f"--directions must name some of {', '.join(DIRECTIONS)}, got {args.directions!r}")
    stories = [s for s in all_direction_stories() if parse_direction(s).direction in wanted]
    cfg = EvalConfig(episodes=args.episodes, seed=args.seed)
    mission = MissionConfig(max_steps=args.max_steps)
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    known = ("offline", "none", "llm", "llm-schema", "local", "local-schema")
    if not planners or any(p not in known for p in planners):
        parser.error(f"--planners must name some of {', '.join(known)}, got {args.planners!r}")
    columns = {}
    for name in planners:
        kind = "local" if name.startswith("local") else name.removesuffix("-schema")
        llm = LLMConfig(json_schema=name.endswith("-schema"))
        if kind == "local":
            llm = dataclasses.replace(llm, max_tokens=args.local_max_tokens,
                                      read_timeout_s=args.local_read_timeout_s)
        t0 = time.perf_counter()
        metrics = run_evaluation(stories, kind, out / name, checkpoint=args.checkpoint, eval_config=cfg,
                                 mission_config=mission, llm_config=llm, local_model=args.local_model,
                                 overwrite=args.overwrite)
        columns[name] = metrics
        print(f"{name}: success {metrics['success_rate']:.2f} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        by_rule = {k: v for k, v in metrics["hallucinations_by_rule"].items() if v}
        columns[name]["_by_rule"] = ", ".join(f"{k} {v}" for k, v in by_rule.items()) or "-"
    names = list(columns)
    lines = [f"| metric ({len(stories)} directions x {args.episodes} episodes, seed {args.seed}, "
             f"{args.max_steps} steps) | "
             + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key, label, fmt in ROWS:
        cells = ["-" if columns[n].get(key) is None else fmt.format(columns[n][key]) for n in names]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append("| hallucinations by rule | " + " | ".join(columns[n]["_by_rule"] for n in names) + " |")
    table = "\n".join(lines)
    print(table)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.md").write_text(table + "\n")
    (out / "results.json").write_text(json.dumps({n: {k: v for k, v in m.items() if k != "per_direction"}
                                                  for n, m in columns.items()}, indent=2, default=str))
    return 0

if __name__ == "__main__":
    sys.exit(main())
