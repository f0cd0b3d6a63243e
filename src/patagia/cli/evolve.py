"""`patagia evolve`: stage 1 into a run folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import UsageError
from ..runs import RunDir, RunDirError
from ..stages.stage1 import RESUMABLE_KEYS, STAGE, evolve, seed_population
from .common import (
    add_preset,
    add_run_arguments,
    check_run_folder,
    command_config,
    examples,
    resumed_config,
)


def cmd_evolve(args: argparse.Namespace) -> int:
    out = Path(args.out)
    check_run_folder("--out", out)
    try:
        if args.resume:
            if args.config:
                raise UsageError("--config cannot be used with --resume: the run folder's "
                                 "config.toml is used")
            if args.init:
                raise UsageError("--init cannot be used with --resume: the run already "
                                 "has its generations")
            if args.preset:
                raise UsageError("--preset cannot be used with --resume: the run folder's "
                                 "config.toml is used")
            run = RunDir.open(out, STAGE)
            meta = run.meta()
            seed = meta.get("seed", 0)
            if not isinstance(seed, int) or isinstance(seed, bool):
                raise UsageError(f"{out / 'meta.json'}: seed {seed!r}, expected an integer")
            cfg = resumed_config(args, out, seed, RESUMABLE_KEYS)
        else:
            cfg = command_config(args)
            seed = 0 if args.seed is None else args.seed
        evaluator = None
        if args.ray:
            from ..sim.ray_backend import RayEvaluator

            evaluator = RayEvaluator(args.ray, threads=args.workers)
        init = seed_population(args.init, cfg) if args.init else None
        result = evolve(cfg, out, seed=seed, workers=args.workers, resume=args.resume,
                        overwrite=args.overwrite, evaluator=evaluator, progress=not args.quiet,
                        init=init)
    except RunDirError as e:
        raise UsageError(str(e)) from None
    rec = result.best_record
    print(f"best fitness {rec['fitness']:.4g} (time aloft {rec['time_aloft']:.4g} s, "
          f"{rec['end_reason']}) after {len(result.history)} generations; "
          f"{result.evaluations} evaluations; best genome in {out / 'best.json'}")
    return 0


def register_cli(subparsers, common) -> None:
    p = subparsers.add_parser(
        "evolve", help="stage 1: evolve body and gait (the paper's GA) into a run folder",
        **examples("patagia evolve --out runs/s1 --seed 1 --workers 2",
                   "patagia evolve --out runs/small --set ga.population=60 "
                   "--set ga.generations=20",
                   "patagia evolve --out runs/small --resume --set ga.generations=40"))
    add_run_arguments(p, "run")
    p.add_argument("--init", metavar="RUN_OR_GENOME", help="start generation 0 from this "
                   "stage-1 run's last population (fittest first) or this genome file, "
                   "then random genomes, all flown under this run's config")
    p.add_argument("--ray", metavar="ADDRESS", help="fly on the Ray cluster at HOST:PORT "
                   "('auto': the one started here; --workers threads per task)")
    add_preset(p, "eq. 11 with the energy-holding term, 30 s flights started with a roll, "
               "100 x 70")
    common(p, "ga.population=60")
    p.set_defaults(func=cmd_evolve)

