"""`patagia gait`: a kept body's flapping gait searched in free flight, into a
run folder (stages/gait.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import UsageError
from ..model.config import Config
from ..runs import RunDir, RunDirError, load_creature_genome
from ..stages.gait import RESUMABLE_KEYS, STAGE, search
from .common import SEED, WORKERS, add_preset, check_run_folder, command_config, examples
from .keys import refuse_unused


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
            meta = RunDir.open(out, STAGE).meta()
            if args.seed is not None and args.seed != meta["seed"]:
                raise UsageError(f"--seed {args.seed}: the run in {out} uses seed "
                                 f"{meta['seed']}")
            refuse_unused(args)
            cfg = Config.load(out / "config.toml")
            for item, key, saved in cfg.changes(args.set or []):
                if key not in RESUMABLE_KEYS:
                    raise UsageError(f"--set {item!r}: the run has {key} = {saved!r}, and only "
                                     f"{', '.join(RESUMABLE_KEYS)} can change on --resume")
            cfg.apply_overrides(args.set or [])
            body, seed = None, meta["seed"]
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
    p.add_argument("--seed", type=SEED, default=None, help="random seed (default 0)")
    p.add_argument("--workers", type=WORKERS, default=1, help="flight threads (results do not "
                   "depend on it)")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true",
                      help="continue the search in DIR from its last finished generation")
    mode.add_argument("--overwrite", action="store_true",
                      help="replace the run in DIR (removes only run files)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    add_preset(p, "elastic wings, the Fourier controller, servos 5x as strong, hollow spars, "
               "a level start at 22 m/s; 160 x 16 flights of 60 s")
    common(p, "gait.generations=40")
    p.set_defaults(func=cmd_gait)
