"""`tracksynth evaluate DIR`: DIR/tracks.csv against DIR's ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

EPILOG = """examples:
  tracksynth evaluate out/default                              # truth at the midpoint of the two exposures
  tracksynth evaluate out/default --truth camera1 --overwrite  # again, at camera 1's mid-exposure time
  tracksynth evaluate out/crf --reference crf64                # tip errors also in the reference tool's frame
  tracksynth evaluate my_copy --tools tools.toml               # no scenario.toml: truth from poses.csv
"""


def add_parser(subparsers):
    from .evaluate import TRUTHS

    p = subparsers.add_parser("evaluate", help="compare DIR/tracks.csv with the ground truth",
                              description=__doc__.split(":", 1)[1].strip(), epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir", metavar="DIR", help="a tracksynth image set with tracks.csv")
    p.add_argument("--truth", choices=TRUTHS, default="midpoint",
                   help="which instant is the truth (default: midpoint of the two cameras' mid-exposure times)")
    p.add_argument("--reference", metavar="TOOL", help="reference tool (CRF) for relative errors")
    p.add_argument("--tools", metavar="FILE.toml",
                   help="tool definitions (default: DIR/scenario.toml; with --tools, a set without its scenario "
                        "is evaluated against DIR/poses.csv)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing DIR/evaluation.csv and .json")
    p.set_defaults(func=evaluate_command)
    return p


def evaluate_command(args) -> str:
    from tracksynth.render.imageset import ImageSet

    from .evaluate import EvaluationError, evaluate, read_tracks, summary_text, write_evaluation

    d = Path(args.dir)
    for name in ("evaluation.csv", "evaluation.json"):
        if (d / name).exists() and not args.overwrite:
            raise EvaluationError(f"{d / name} exists; use --overwrite to replace it")
    s = ImageSet.open(d)
    if args.tools:
        from .track_cmd import load_tools

        tools = {t.name: t for t in load_tools(Path(args.tools))}
    elif s.scenario is not None:
        tools = {ti.tool.name: ti.tool for ti in s.scenario.tools}
    else:
        raise EvaluationError(f"{d}: no scenario.toml; give the tool definitions with --tools FILE.toml")
    ev = evaluate(s, read_tracks(d / "tracks.csv"), tools, args.truth, args.reference)
    csv_path, json_path = write_evaluation(ev, d)
    return f"{summary_text(ev)}\nwrote {csv_path} and {json_path}"
