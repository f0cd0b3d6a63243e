"""The `patagia` command. Bad input: one line on stderr, exit 2; internal
failure: exit 1."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import InputError, UsageError
from ..model.genome import random_genome
from ..runs import load_creature_genome
from .common import command_config, flight_request


# ------------------------------------------------------------------ commands
def cmd_genome_random(args: argparse.Namespace) -> int:
    cfg = command_config(args)
    lo, hi = cfg.genome.segments
    if args.segments is not None and not lo <= args.segments <= hi:
        raise UsageError(f"--segments {args.segments}: expected {lo} to {hi}")
    g = random_genome(np.random.default_rng(args.seed), cfg.genome, segments=args.segments)
    print(g.to_json())
    return 0


def cmd_export_mjcf(args: argparse.Namespace) -> int:
    from ..sim.develop import export_mjcf

    cfg = command_config(args, args.genome)
    xml = export_mjcf(load_creature_genome(args.genome, cfg), cfg)
    if args.output:
        Path(args.output).write_text(xml)
    else:
        sys.stdout.write(xml)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..sim.develop import develop
    from ..sim.episode import fly_one

    cfg = command_config(args, args.genome)
    if args.seconds is not None and not args.seconds > 0:
        raise UsageError(f"--seconds {args.seconds}: expected a positive number")
    genome, brain, path, steps = flight_request(args, cfg)
    record = args.record is not None
    if record and Path(args.record).suffix.lower() not in (".csv", ".npz"):
        raise UsageError(f"--record {args.record}: expected a .csv or .npz file name")
    creature = develop(genome, cfg)
    result = fly_one(creature, cfg, steps, record=record, aero=False if args.no_aero else None,
                     brain=brain, path=path)
    if result.error:
        print(f"patagia: simulation failed: {result.error}", file=sys.stderr)
        return 1
    if record:
        from ..sim.recording import save_recording

        save_recording(args.record, creature, result.recording)
    metrics = result.metrics()
    if brain is not None:
        metrics.update(result.path_metrics())
    if args.json:  # the metrics are finite or None: valid JSON, never NaN
        print(json.dumps(metrics, allow_nan=False))
    else:
        for k, v in metrics.items():
            if isinstance(v, float):
                v = f"{v:.4g}"
            elif isinstance(v, list):
                v = "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
            print(f"{k:>18}: {v}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from ..bench import run_bench

    report = run_bench(quick=args.quick)
    if args.json:
        print(json.dumps(report))
    else:
        for k, v in report.items():
            print(f"{k:>24}: {v:.4g}" if isinstance(v, float) else f"{k:>24}: {v}")
    return 0


# ------------------------------------------------------------------- parser
def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="TOML config file (defaults: the paper's Table 1)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config value, e.g. --set ga.population=60")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="patagia", description="Evolve flying creatures and their path-following brains.")
    sub = parser.add_subparsers(dest="command", required=True)

    g = sub.add_parser("genome", help="genome tools")
    gsub = g.add_subparsers(dest="genome_command", required=True)
    gr = gsub.add_parser("random", help="print a random genome as JSON")
    gr.add_argument("--seed", type=int, default=0)
    gr.add_argument("--segments", type=int, help="wing segments per wing (4-10)")
    _common(gr)
    gr.set_defaults(func=cmd_genome_random)

    ex = sub.add_parser("export-mjcf", help="write a creature as standalone MJCF")
    ex.add_argument("genome", help="genome JSON file or run folder")
    ex.add_argument("-o", "--output", help="output file (default: stdout)")
    _common(ex)
    ex.set_defaults(func=cmd_export_mjcf)

    si = sub.add_parser("simulate", help="fly one creature and print its flight metrics")
    si.add_argument("genome", help="genome JSON file or run folder (flies its best)")
    si.add_argument("--seconds", type=float, help="flight length (default: 500 steps = 25 s)")
    si.add_argument("--no-aero", action="store_true", help="switch aerodynamics off")
    si.add_argument("--record", metavar="FILE", help="write the per-step trajectory (.csv/.npz)")
    si.add_argument("--json", action="store_true", help="print one JSON object")
    si.add_argument("--brain", help="stage-2 brain file or run folder")
    si.add_argument("--path", help="path to follow with --brain: built-in name or file")
    _common(si)
    si.set_defaults(func=cmd_simulate)

    be = sub.add_parser("bench", help="measure the episode loop's speed")
    be.add_argument("--json", action="store_true")
    be.add_argument("--quick", action="store_true", help="smaller measurements")
    be.set_defaults(func=cmd_bench)

    _register_extensions(sub)
    return parser


def _register_extensions(sub) -> None:
    """The stage, view and demo subcommands, each in its own module of this package."""
    from . import demo, evolve, plot, render, train, view

    for mod in (evolve, train, render, plot, view, demo):
        mod.register_cli(sub, _common)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: usage errors exit 2 with one message
        return int(e.code or 0)
    try:
        return int(args.func(args) or 0)
    except InputError as e:
        print(f"patagia: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("patagia: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
