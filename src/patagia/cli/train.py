"""`patagia train`: stage 2 into a run folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import UsageError
from ..model.config import Config
from ..model.paths import PathError, parse_paths_spec
from ..runs import load_brain, load_creature_genome
from ..stages.stage2 import creature_trim, train, trim_settings
from .common import (
    SEED,
    WORKERS,
    add_preset,
    check_run_folder,
    command_config,
    examples,
    given_keys,
    paths_spec,
)

STARTS = ("zero", "structured")  # --init's named starts (else a brain file or run folder)


def cmd_train(args: argparse.Namespace) -> int:
    cfg = command_config(args)
    given = given_keys(args)
    if args.optimizer:
        cfg.set("stage2.optimizer", args.optimizer)
        given.add("stage2.optimizer")
    if args.init in STARTS:
        cfg.set("stage2.init", args.init)
        if args.init == "zero" and "stage2.optimizer" not in given:
            cfg.set("stage2.optimizer", "ga")  # the paper's start is the paper's search
    if (args.optimizer == "ga" or args.init == "zero") and "stage2.search" not in given:
        cfg.set("stage2.search", "full")  # the paper's GA evolves every weight
    if args.init in STARTS:
        cfg.validate()
    check_run_folder("--out", args.out)
    if args.resume and (args.config or args.init):
        raise UsageError("--resume continues with the run's saved config.toml: drop "
                          "--config/--init")
    saved = Path(args.out) / "config.toml"
    if args.resume and args.preset:
        raise UsageError("--resume continues with the run's saved config.toml: drop --preset")
    if args.resume and saved.is_file():  # repeating the run's own settings is fine
        items = {item: f"--set {item!r}" for item in args.set or []}
        if args.optimizer:
            items[f"stage2.optimizer={args.optimizer}"] = f"--optimizer {args.optimizer}"
        changed = Config.load(saved).changes(list(items))
        if changed:
            item, key, value = changed[0]
            raise UsageError(f"{items[item]}: the run has {key} = {value!r}; --resume "
                              "continues with the run's saved config.toml (drop it, or "
                              "start a new run)")
    if args.resume:
        genome, spec = None, ""
    else:
        if not args.creature:
            raise UsageError("--creature is required (a genome file or a stage-1 run folder)")
        if bool(args.path) == bool(args.paths):
            raise PathError("give exactly one of --path NAME_OR_FILE or --paths random:K")
        genome = load_creature_genome(args.creature, cfg)
        spec = parse_paths_spec(args.paths) if args.paths else args.path
    init = load_brain(args.init, cfg) if args.init and args.init not in STARTS else None
    notes = {}
    if cfg.stage2.from_trim and not args.resume:
        trim, where = creature_trim(args.creature, genome, cfg)
        derived = trim_settings(cfg, trim, spec, given)
        for key, value in derived.items():
            cfg.set(key, value)
        cfg.validate()
        if not args.quiet:
            print(f"patagia: {where}: {trim.summary()}\npatagia: from the trim: "
                  + ", ".join(f"{k}={v}" for k, v in derived.items()))
        notes = {"trim": trim.to_dict(), "trim_from": where, "from_trim": derived}
    evaluator = None
    if args.ray:  # fly on the cluster, --workers threads per task
        from ..sim.ray_backend import RayEvaluator

        evaluator = RayEvaluator(args.ray, threads=args.workers)
    summary = train(cfg, genome, spec, args.out, seed=args.seed, workers=args.workers,
                    resume=args.resume, overwrite=args.overwrite, progress=not args.quiet,
                    evaluator=evaluator, init=init, notes=notes)
    print(f"best path fitness {summary['best_fitness']:.6g} after {summary['generations']} "
          f"generations -> {args.out}/best.json")
    if summary.get("validation"):
        v = summary["validation"]
        print(f"kept {v['kept']['candidate']}'s brain: {v['kept']['completed']} of {v['paths']} "
              f"validation paths completed, mean distance {v['kept']['mean_distance']:.1f} m "
              f"({args.out}/validation.json)")
    return 0


def register_cli(sub, common) -> None:
    tr = sub.add_parser("train", help="stage 2: evolve a network that makes a creature "
                                      "follow a path", **examples(
        "patagia train --creature runs/s1 --path course --out runs/s2",
        "patagia train --creature runs/s1 --path left --out runs/small "
        "--set stage2.population=60 --set stage2.generations=50",
        "patagia train --creature runs/s1 --paths random:2 --init runs/s2 --out runs/s3"))
    tr.add_argument("--creature", help="genome JSON file or stage-1 run folder")
    tr.add_argument("--path", help="built-in path name or a path file (JSON/CSV)")
    tr.add_argument("--paths", type=paths_spec,
                    help="random:K — K fresh random paths per generation")
    tr.add_argument("--optimizer", choices=["ga", "cmaes"])
    tr.add_argument("--init", metavar="START", help="where the search starts: 'structured' "
                    "(the default: roll, pitch and yaw units), 'zero' (the paper's zero "
                    "network, searched whole by the paper's GA), or a brain file or stage-2 "
                    "run folder of the same creature and layout")
    tr.add_argument("--seed", type=SEED, default=0)
    tr.add_argument("--workers", type=WORKERS, default=2)
    tr.add_argument("--ray", metavar="ADDRESS", help="fly on the Ray cluster at HOST:PORT "
                    "('auto': the one started here; --workers threads per task)")
    tr.add_argument("--out", required=True, help="run folder")
    g = tr.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true")
    g.add_argument("--overwrite", action="store_true")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    add_preset(tr, "the structured start, a curriculum, the distance objective and "
               "settings from the creature's trim")
    common(tr, "stage2.population=60")
    tr.set_defaults(func=cmd_train)

