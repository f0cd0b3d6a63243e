"""`patagia view`: one flight in the browser."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import UsageError
from ..runs import load_brain, load_creature_genome, run_stage, trained_path
from ..viz.viewer import run_choices, serve
from .common import SECONDS, command_config, examples, flight_steps, int_in


def cmd_view(args: argparse.Namespace) -> int:
    from ..model.paths import resolve
    from ..sim.flight import FlightError

    source = Path(args.source)
    stage = run_stage(source) if source.is_dir() else None
    cfg = command_config(args, str(source) if stage is not None else None)
    brain = path = choices = None
    # a stage-2 run folder: its brain flies its training path (unless --brain/--path)
    brain_source = args.brain or (str(source) if stage == "stage2" else None)
    if brain_source or args.path:
        if not (brain_source and (args.path or stage == "stage2")):
            raise UsageError("--brain and --path go together")
        path = resolve(args.path, cfg.stage2.path_glide_ratio) if args.path else \
            trained_path(source, cfg)
        brain = load_brain(brain_source, cfg)
        genome = brain.genome
        if stage != "stage2":
            mine = load_creature_genome(args.source, cfg)
            if mine.to_dict() != genome.to_dict():
                raise UsageError(f"brain {brain_source} was trained for another creature "
                                 f"than {args.source}")
    else:
        genome = load_creature_genome(args.source, cfg)
        if stage == "stage1":
            choices = run_choices(source, cfg)
            genome = choices.genome(choices.generation_labels()[0], "best", cfg)
    steps = flight_steps(args.seconds, cfg, brain is not None)
    try:
        serve(genome, cfg, steps, args.host, args.port, brain, path, choices,
              playing=not args.paused, announce=lambda line: print(line, flush=True))
    except FlightError as e:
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
    p.add_argument("--port", type=int_in(1, 65535), default=8080,
                   help="port to serve on (default 8080)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; 0.0.0.0 for every interface)")
    p.add_argument("--seconds", type=SECONDS,
                   help="flight length (default: the stage's episode, 25 s)")
    p.add_argument("--paused", action="store_true", help="start paused at t = 0")
    common(p, "sim.roll_rate=0.5")
    p.set_defaults(func=cmd_view)

