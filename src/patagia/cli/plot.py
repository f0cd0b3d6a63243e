"""`patagia plot`: figures of a creature, a run, a brain on a path, or runs compared."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import UsageError
from ..viz.plots import compare_runs, write_figures
from .common import SECONDS, command_config, examples, flight_steps


def cmd_plot(args: argparse.Namespace) -> int:
    if len(args.genome) > 1:
        if not args.output:
            raise UsageError("several run folders: give -o DIR for the comparison figure")
        if args.brain or args.path or args.seconds is not None:
            raise UsageError("--brain, --path and --seconds fly one creature: not with "
                             "several run folders")
        if args.set:
            raise UsageError(f"--set {', '.join(args.set)}: comparing run folders flies "
                             "nothing and reads no config value (their histories are drawn "
                             "as recorded)")
        print(f"wrote {compare_runs(args.genome, Path(args.output), svg=args.svg)}")
        return 0
    args.genome = args.genome[0]
    src = Path(args.genome)
    if not src.exists():
        raise UsageError(f"no such genome file or run folder: {args.genome}")
    out = Path(args.output) if args.output else \
        (src / "plots" if src.is_dir() else src.with_name(src.stem + "-plots"))
    if out.exists() and not out.is_dir():
        raise UsageError(f"-o {out}: exists and is not a folder")
    cfg = command_config(args, args.genome)
    flight_steps(args.seconds, cfg, bool(args.brain))  # refuses a flight too long to fly
    for p in write_figures(args.genome, cfg, out, svg=args.svg, seconds=args.seconds,
                           brain=args.brain, path=args.path):
        print(f"wrote {p}")
    return 0


def register_cli(subparsers: Any, common: Any) -> None:
    p = subparsers.add_parser(
        "plot", help="figures: lift/drag coefficients, controller signals, flight, "
                     "fitness history; stage 2: network outputs, flight against the path",
        **examples("patagia plot runs/s1",
                   "patagia plot creature.json -o figures --set aero.alpha_stall=0.35",
                   "patagia plot runs/s2",
                   "patagia plot runs/s1 runs/s1e -o runs/cmp"))
    p.add_argument("genome", metavar="RUN_OR_GENOME", nargs="+",
                   help="genome JSON file or run folder (a stage-2 run folder: its brain "
                        "on its training path); several run folders of one stage: one "
                        "figure comparing their histories, compare.png in -o DIR")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="output folder (default: RUN/plots or GENOME-plots next to the genome)")
    p.add_argument("--svg", action="store_true", help="write SVG instead of PNG")
    p.add_argument("--seconds", type=SECONDS,
                   help="flight length (default: 500 steps = 25 s; with a brain the run's "
                        "stage2.steps, 1000 = 50 s)")
    p.add_argument("--brain", metavar="FILE_OR_RUN",
                   help="stage 2: fly this brain (brain JSON or stage-2 run folder) on --path")
    p.add_argument("--path", metavar="NAME_OR_FILE",
                   help="stage 2: the path to follow (default for a stage-2 run folder: "
                        "its training path)")
    common(p, "aero.alpha_stall=0.35")
    p.set_defaults(func=cmd_plot)

