"""`patagia gait`: a kept body's flapping gait searched in free flight, into a
run folder (stages/gait.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import UsageError
from ..runs import RunDir, RunDirError, load_creature_genome
from ..stages.gait import RESUMABLE_KEYS, STAGE, search
from .common import (
    add_preset,
    add_run_arguments,
    check_run_folder,
    command_config,
    examples,
    resumed_config,
)


def cmd_gait(args: argparse.Namespace) -> int:
    out = Path(args.out)
    check_run_folder("--out", out)
    try:
        if args.resume:
            for flag in ("config", "preset", "body"):
                if getattr(args, flag):
                    what = "BODY" if flag == "body" else f"--{flag}"
                    raise UsageError(f"{what} cannot be used with --resume: the run folder's "
                                     "own is used")
            seed = RunDir.open(out, STAGE).meta()["seed"]
            cfg = resumed_config(args, out, seed, RESUMABLE_KEYS)
            body = None
        else:
            if not args.body:
                raise UsageError("BODY is needed (a genome file or stage-1 run folder) unless "
                                 "--resume")
            cfg = command_config(args)
            body = load_creature_genome(args.body, cfg)
            seed = 0 if args.seed is None else args.seed
        report = search(cfg, body, out, seed=seed, workers=args.workers, resume=args.resume,
                        overwrite=args.overwrite, progress=not args.quiet)
    except RunDirError as e:
        raise UsageError(str(e)) from None
    gait, locked = report["gait"], report["locked"]
    line = f"best cost {report['cost']:.4g} after {report['generations']} generations"
    if gait is not None and gait["end"] == "timeout":
        line += (f": stroke {gait['stroke_amplitude_deg']:.0f}° at "
                 f"{gait['wingbeat_hz'] or 0:.2f} Hz, St {gait['strouhal'] or 0:.2f}, "
                 f"{gait['power_per_kg']:.0f} W/kg, sink {gait['steady_sink_rate']:.2f} m/s")
        if report["sink_ratio"] is not None:
            line += (f" against {locked['steady_sink_rate']:.2f} locked "
                     f"({report['sink_ratio']:.2f}x)")
    print(f"{line}; best genome in {out / 'best.json'}, report in {out / 'report.json'}")
    return 0


def register_cli(subparsers, common) -> None:
    p = subparsers.add_parser(
        "gait", help="search a body's flapping gait in free flight (CMA-ES) into a run folder",
        **examples("patagia gait examples/glider.json --out runs/flapper --workers 2",
                   "patagia gait runs/s1 --out runs/s1_gait --set gait.generations=40",
                   "patagia gait --out runs/flapper --resume --set gait.generations=200"))
    p.add_argument("body", nargs="?", help="genome file or stage-1 run folder whose body is "
                   "kept (not with --resume)")
    add_run_arguments(p, "search")
    add_preset(p, "elastic wings, the Fourier controller, servos 5x as strong, hollow spars, "
               "a level start at 22 m/s; 160 x 16 flights of 60 s")
    common(p, "gait.generations=40")
    p.set_defaults(func=cmd_gait)
