"""The `patagia` command. Bad input or an output that cannot be written: one
line on stderr, exit 2; a broken pipe: quiet, exit 141; internal failure: one
line, exit 1 (`main`)."""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
from pathlib import Path

import numpy as np

from ..errors import InputError, UsageError
from ..model.genome import locked_wings, random_genome
from ..runs import load_creature_genome
from .common import (
    SECONDS,
    SEED,
    Parser,
    check_output_file,
    command_config,
    examples,
    flight_request,
    int_in,
    output_error,
)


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
    if args.output:
        check_output_file("-o", args.output)
    xml = export_mjcf(load_creature_genome(args.genome, cfg), cfg)
    if args.output:
        try:  # a plain write: -o may be a device or a pipe (/dev/stdout)
            Path(args.output).write_text(xml)
        except OSError as e:
            raise output_error("-o", args.output, e) from None
    else:
        sys.stdout.write(xml)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..sim.develop import develop
    from ..sim.flight import FlightError, fly_one
    from ..sim.metrics import flight_metrics

    cfg = command_config(args, args.genome)
    genome, brain, path, steps = flight_request(args, cfg)
    if args.lock_wings:
        if brain is not None:
            raise UsageError("--lock-wings holds the creature's own gait: not with --brain")
        genome = locked_wings(genome)
    if args.record is not None and Path(args.record).suffix.lower() not in (".csv", ".npz"):
        raise UsageError(f"--record {args.record}: expected a .csv or .npz file name")
    if args.record is not None:
        check_output_file("--record", args.record)
    creature = develop(genome, cfg)
    try:
        flight = fly_one(creature, cfg, steps, brain=brain, path=path,
                         aero=False if args.no_aero else None)
    except FlightError as e:
        print(f"patagia: {e}", file=sys.stderr)
        return 1
    if args.record is not None:
        from ..sim.recording import save_recording

        try:
            save_recording(args.record, creature, flight)
        except OSError as e:
            raise output_error("--record", args.record, e) from None
    result = flight.result
    metrics = result.metrics()
    if brain is not None:
        metrics.update(result.path_metrics())
    metrics.update(flight_metrics(creature, flight))
    if args.json:  # the metrics are finite or None: valid JSON, never NaN
        print(json.dumps(metrics, allow_nan=False))
    else:
        width = max(18, *map(len, metrics))
        for k, v in metrics.items():
            if isinstance(v, float):
                v = f"{v:.4g}"
            elif v is None:
                v = "-"
            elif isinstance(v, list):
                v = "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
            print(f"{k:>{width}}: {v}")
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
def _common(p: argparse.ArgumentParser, example: str) -> None:
    """--config and --set; `example` is a KEY=VALUE this command reads."""
    p.add_argument("--config", help="TOML config file (defaults: the paper's Table 1); it may "
                   "hold sections this command does not read")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"override one config value this command reads, e.g. --set {example} "
                        "(a key it does not read is refused, naming those it reads)")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="patagia", description="Evolve flying creatures and their path-following brains.")
    sub = parser.add_subparsers(dest="command", required=True)

    g = sub.add_parser("genome", help="genome tools")
    gsub = g.add_subparsers(dest="genome_command", required=True)
    gr = gsub.add_parser("random", help="print a random genome as JSON", **examples(
        "patagia genome random --seed 1 > creature.json",
        "patagia genome random --seed 2 --set 'genome.segments=[6, 8]' > wide.json"))
    gr.add_argument("--seed", type=SEED, default=0)
    gr.add_argument("--segments", type=int_in(1, 10), help="wing segments per wing (4-10)")
    _common(gr, "'genome.segments=[6, 8]'")
    gr.set_defaults(func=cmd_genome_random)

    ex = sub.add_parser("export-mjcf", help="write a creature as standalone MJCF", **examples(
        "patagia export-mjcf creature.json -o creature.xml",
        "patagia export-mjcf runs/s1 -o stiff.xml --set servo.omega=320"))
    ex.add_argument("genome", help="genome JSON file or run folder")
    ex.add_argument("-o", "--output", help="output file (default: stdout)")
    _common(ex, "servo.omega=320")
    ex.set_defaults(func=cmd_export_mjcf)

    si = sub.add_parser("simulate", help="fly one creature and print its flight metrics",
                        **examples(
                            "patagia simulate creature.json --json",
                            "patagia simulate runs/s1 --seconds 100 --set sim.speed=30 --json",
                            "patagia simulate creature.json --seconds 100 --lock-wings",
                            "patagia simulate runs/s1 --brain runs/s2 --path course --json"))
    si.add_argument("genome", help="genome JSON file or run folder (flies its best)")
    si.add_argument("--seconds", type=SECONDS, help="flight length (default: 500 steps = 25 s)")
    si.add_argument("--no-aero", action="store_true", help="switch aerodynamics off")
    si.add_argument("--lock-wings", action="store_true",
                    help="hold every wing joint at its gait's mean pose (a glide with the "
                         "gait's average shape)")
    si.add_argument("--record", metavar="FILE", help="write the flight, step by step (.csv/.npz)")
    si.add_argument("--json", action="store_true", help="print one JSON object")
    si.add_argument("--brain", help="stage-2 brain file or run folder")
    si.add_argument("--path", help="path to follow with --brain: built-in name or file")
    _common(si, "sim.speed=30")
    si.set_defaults(func=cmd_simulate)

    be = sub.add_parser("bench", help="measure the episode loop's speed")
    be.add_argument("--json", action="store_true")
    be.add_argument("--quick", action="store_true", help="smaller measurements")
    be.set_defaults(func=cmd_bench)

    _register_extensions(sub)
    return parser


def _register_extensions(sub) -> None:
    """The stage, view, demo, tunnel and gait subcommands, each in its own module of
    this package."""
    from . import demo, evolve, gait, plot, render, train, tunnel, view

    for mod in (evolve, train, gait, render, plot, view, demo, tunnel):
        mod.register_cli(sub, _common)


def main(argv: list[str] | None = None) -> int:
    """Run one command. The one boundary of errors: bad input (InputError) is one
    line on stderr and exit 2, as is an output that cannot be written (a missing
    folder, a full disk, no permission: OSError); a broken pipe on stdout (a
    reader such as `head` that stopped reading) is quiet, exit 141 (128 +
    SIGPIPE, as a shell reports a tool that SIGPIPE ended); Ctrl-C is exit 130;
    anything else is a bug: "patagia: internal error: ..." and exit 1, with the
    traceback only when PATAGIA_DEBUG=1 is set."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: usage errors exit 2 with one message
        return int(e.code or 0)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a full disk or a closed pipe shows here, not at exit
        return code
    except InputError as e:
        return _one_line(str(e), 2)
    except BrokenPipeError:
        _drop_stdout()
        return 141
    except OSError as e:
        if e.filename is not None:
            return _one_line(f"{e.filename}: {e.strerror or e}", 2)
        if e.errno in _FULL:  # a write to stdout: files name themselves
            _drop_stdout()
            return _one_line(f"cannot write to standard output: {e.strerror or e}", 2)
        return _one_line(str(e.strerror or e), 2)  # a socket, a device
    except KeyboardInterrupt:
        print("patagia: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 (the last boundary: a bug, said in one line)
        if os.environ.get("PATAGIA_DEBUG") == "1":
            raise
        return _one_line(f"internal error: {type(e).__name__}: {e} (PATAGIA_DEBUG=1 shows "
                         "the traceback)", 1)


# the errors of a write that found no room: on stdout, a full disk or device
_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO)


def _one_line(message: str, code: int) -> int:
    text = " ".join(message.split("\n")).strip()
    print(f"patagia: {text}", file=sys.stderr)
    return code


def _drop_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush of what
    could not be written does not fail again at exit."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError):  # stdout is no file (a test's capture)
        pass


if __name__ == "__main__":
    sys.exit(main())
