"""`patagia view`: one flight in the browser."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import UsageError
from ..runs import load_brain, load_creature_genome, run_stage
from ..viz.viewer import ViewerError, run_choices, serve
from .common import command_config, examples


def _trained_path(folder: Path) -> str:
    """The path a stage-2 run was trained on, when it was one path."""
    try:
        spec = str(json.loads((folder / "train.json").read_text())["paths"])
    except (OSError, ValueError, KeyError, TypeError):
        spec = ""
    if not spec or spec.startswith("random:"):
        raise UsageError(f"run folder {folder} was not trained on one path: pass --path")
    return spec


def cmd_view(args: argparse.Namespace) -> int:
    if args.seconds is not None and not args.seconds > 0:
        raise UsageError(f"--seconds {args.seconds}: expected a positive number")
    if not 1 <= args.port <= 65535:
        raise UsageError(f"--port {args.port}: expected 1 to 65535")
    source = Path(args.source)
    stage = run_stage(source) if source.is_dir() else None
    cfg = command_config(args, str(source) if stage is not None else None)
    brain = path = choices = None
    brain_source, path_spec = args.brain, args.path
    if stage == "stage2":  # a stage-2 run folder: its brain flies its creature
        brain_source = brain_source or str(source)
        path_spec = path_spec or _trained_path(source)
    if brain_source or path_spec:
        from ..model.paths import resolve

        if not (brain_source and path_spec):
            raise UsageError("--brain and --path go together")
        brain = load_brain(brain_source, cfg)
        path = resolve(path_spec, cfg.stage2.path_glide_ratio)
        genome = brain.genome
        if stage != "stage2":
            mine = load_creature_genome(args.source, cfg)
            if mine.to_dict() != genome.to_dict():
                raise UsageError(f"brain {brain_source} was trained for another creature "
                                 f"than {args.source}")
    else:
        genome = load_creature_genome(args.source, cfg)
        if stage == "stage1":
            try:
                choices = run_choices(source, cfg)
            except ViewerError as e:
                raise UsageError(str(e)) from None
            genome = choices.genome(choices.generation_labels()[0], "best", cfg)
    default_steps = cfg.stage2.steps if brain else cfg.fitness.steps
    steps = default_steps if args.seconds is None else \
        max(1, round(args.seconds / cfg.sim.control_dt))
    try:
        serve(genome, cfg, steps, args.host, args.port, brain, path, choices,
              playing=not args.paused, announce=lambda line: print(line, flush=True))
    except ViewerError as e:
        print(f"patagia: {e}", file=sys.stderr)
        return 1
    return 0


def register_cli(subparsers, common) -> None:
    p = subparsers.add_parser(
        "view", help="watch a flight in the browser (viser): creature, films, tail, trail",
        **examples("patagia view runs/s1",
                   "patagia view creature.json --set sim.roll_rate=0.5",
                   "patagia view runs/s1 --brain runs/s2 --path zigzag"))
    p.add_argument("source", metavar="RUN_OR_GENOME",
                   help="genome JSON file, or a run folder (stage 1: choose generation and "
                   "individual; stage 2: its brain flies its training path or --path)")
    p.add_argument("--brain", help="stage-2 brain file or run folder (needs --path)")
    p.add_argument("--path", help="path for --brain: built-in name or file")
    p.add_argument("--port", type=int, default=8080, help="port to serve on (default 8080)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; 0.0.0.0 for every interface)")
    p.add_argument("--seconds", type=float,
                   help="flight length (default: the stage's episode, 25 s)")
    p.add_argument("--paused", action="store_true", help="start paused at t = 0")
    common(p, "sim.roll_rate=0.5")
    p.set_defaults(func=cmd_view)

