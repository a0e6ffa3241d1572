"""``python eval.py``: run search-and-rescue missions with the frozen DQN and a planner (paper 6.4).

Works offline by default: the offline planner and the checkpoint shipped in the package.
``--planner llm`` talks to any OpenAI-compatible endpoint (``--base-url``, ``--model``,
``--api-key-env``); ``--planner local`` starts a llama.cpp server on 127.0.0.1 (the
``[local-llm]`` extra); ``--planner replay --cassette FILE`` answers from a recorded
``llm_calls.jsonl``; ``--planner none`` is the pure-RL baseline.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import time
from pathlib import Path

from rl_sar.cli_args import add_dataclass_args, dataclass_from_args

DEFAULT_STORY = "search north-east for a missing hiker"
LOCAL_MAX_TOKENS = 160
LOCAL_READ_TIMEOUT_S = 120.0


def build_parser() -> argparse.ArgumentParser:
    from rl_sar.evaluation import PLANNERS, EvalConfig
    from rl_sar.llm.config import LLMConfig, PlannerConfig
    from rl_sar.mission import MissionConfig

    parser = argparse.ArgumentParser(prog="eval.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--story", default=None,
                        help=f"mission text; its direction is read from it (default: {DEFAULT_STORY!r})")
    parser.add_argument("--all-directions", action="store_true",
                        help="run the 8 compass directions x --episodes, one table (paper Fig. 11)")
    parser.add_argument("--story-template", default="search {direction} for a missing hiker",
                        help="story of each direction for --all-directions")
    parser.add_argument("--planner", default="offline", help=f"one of {', '.join(PLANNERS)} (default: offline)")
    parser.add_argument("--checkpoint", default=None, help="DQN checkpoint (default: the one shipped in the package)")
    parser.add_argument("--cassette", default=None, help="llm_calls.jsonl to replay with --planner replay")
    parser.add_argument("--local-model", default=None,
                        help="model for --planner local: a name (see rl_sar.llm.local_models) or a .gguf path")
    parser.add_argument("--out", default=None, help="output directory (default: eval_out/<time>_<planner>)")
    parser.add_argument("--gui", action="store_true", help="open the PyBullet window to watch the missions")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--log-level", default="WARNING", help="logging level (INFO shows every LLM call)")
    add_dataclass_args(parser, EvalConfig)
    add_dataclass_args(parser, MissionConfig)
    add_dataclass_args(parser, LLMConfig)
    add_dataclass_args(parser, PlannerConfig)
    return parser


def main(argv: list[str] | None = None) -> int:
    from rl_sar.evaluation import PLANNERS, EvalConfig, all_direction_stories, format_table, run_evaluation
    from rl_sar.llm.config import LLMConfig, PlannerConfig
    from rl_sar.mission import MissionConfig

    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    if args.planner not in PLANNERS:
        parser.error(f"unknown planner {args.planner!r}; choose one of {', '.join(PLANNERS)}")
    if args.all_directions and args.story is not None:
        parser.error("give either --story or --all-directions, not both")
    story = DEFAULT_STORY if args.story is None else args.story
    if not args.all_directions and not story.strip():
        parser.error(f"--story must not be empty, got {story!r}")
    if args.planner == "replay" and not args.cassette:
        parser.error("--planner replay needs --cassette FILE")
    try:
        eval_cfg = dataclass_from_args(EvalConfig, args)
        mission_cfg = dataclass_from_args(MissionConfig, args)
        llm_cfg = dataclass_from_args(LLMConfig, args)
        if args.planner == "local":
            # A 135M model on one CPU core writes ~10 tokens/s: keep replies short and wait longer for them,
            # unless the command line says otherwise.
            given = vars(args)
            llm_cfg = dataclasses.replace(
                llm_cfg,
                max_tokens=given.get("LLMConfig.max_tokens", LOCAL_MAX_TOKENS),
                read_timeout_s=given.get("LLMConfig.read_timeout_s", LOCAL_READ_TIMEOUT_S))
        planner_cfg = dataclass_from_args(PlannerConfig, args)
        stories = all_direction_stories(args.story_template) if args.all_directions else [story]
    except (ValueError, KeyError) as exc:
        parser.error(str(exc))
    out = Path(args.out) if args.out else Path("eval_out") / f"{time.strftime('%Y%m%d-%H%M%S')}_{args.planner}"
    if args.planner == "llm":
        print(f"planner: LLM {llm_cfg.model} at {llm_cfg.base_url} (key from ${llm_cfg.api_key_env or '-'}); "
              f"an unreachable server falls back to the offline plan, and says so in the log", file=sys.stderr)
    try:
        metrics = run_evaluation(stories, args.planner, out, checkpoint=args.checkpoint, eval_config=eval_cfg,
                                 mission_config=mission_cfg, llm_config=llm_cfg, planner_config=planner_cfg,
                                 cassette=args.cassette, local_model=args.local_model, gui=args.gui,
                                 progress=not args.no_progress, figures=not args.no_figures)
    except (FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"eval.py: error: {exc}", file=sys.stderr)
        return 2
    columns = {args.planner: metrics}
    if "per_direction" in metrics:
        columns = {d: m for d, m in metrics["per_direction"].items()}
        columns["all"] = metrics
    print()
    print(f"story: {metrics['story'] if isinstance(metrics['story'], str) else args.story_template}")
    print(f"planner: {args.planner}   episodes: {metrics['episodes']}   checkpoint: {metrics['checkpoint']}")
    print(format_table(columns))
    if metrics.get("fallbacks"):
        print(f"note: {metrics['fallbacks']} LLM answers were replaced by the offline plan (see llm_calls.jsonl)")
    print(f"outputs: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
