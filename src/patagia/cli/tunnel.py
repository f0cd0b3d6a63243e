"""`patagia tunnel`: a creature's fuselage held in a wind tunnel at given
speeds and pitches while its gait runs (sim/tunnel.py); the cycle-mean lift,
thrust, pitching moment and servo power, and optionally the polar figure."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..errors import UsageError
from ..model.genome import locked_wings
from ..runs import load_creature_genome
from .common import check_output_file, command_config, examples, float_in

MAX_SPEED = 1000.0    # m/s
MAX_PITCH = 90.0      # deg, either way
MAX_TUNNEL_SECONDS = 600.0


def cmd_tunnel(args: argparse.Namespace) -> int:
    from ..sim.develop import develop
    from ..sim.flight import FlightError
    from ..sim.tunnel import run_tunnel

    cfg = command_config(args, args.genome)
    if args.plot is not None:
        if Path(args.plot).suffix.lower() not in (".png", ".svg"):
            raise UsageError(f"--plot {args.plot}: expected a .png or .svg file name")
        check_output_file("--plot", args.plot)
    genome = load_creature_genome(args.genome, cfg)
    creature = develop(locked_wings(genome) if args.lock_wings else genome, cfg)
    results = []
    for speed in args.speed:
        for pitch in args.pitch:
            try:
                results.append(run_tunnel(creature, cfg, speed, pitch, args.seconds).result)
            except FlightError as e:
                print(f"patagia: {e}", file=sys.stderr)
                return 1
    if args.json:
        data = [r.to_dict() for r in results]
        print(json.dumps(data[0] if len(data) == 1 else data, allow_nan=False))
    else:
        for r in results:
            print(f"{r.speed:g} m/s, pitch {r.pitch:g} deg ({r.cycles} cycles): "
                  f"lift {r.lift.mean:.4g} ± {r.lift.std:.3g} N (weight {r.weight:.4g} N), "
                  f"thrust {r.thrust.mean:.4g} ± {r.thrust.std:.3g} N, "
                  f"pitching moment {r.pitching_moment.mean:.4g} ± "
                  f"{r.pitching_moment.std:.3g} N m, servo power {r.power_per_kg.mean:.4g} W/kg")
    if args.plot is not None:
        from ..viz.plots import polar_figure, save_figure

        p = Path(args.plot)
        wrote = save_figure(polar_figure(results), p.parent, p.stem, p.suffix.lower() == ".svg")
        print(f"wrote {wrote}", file=sys.stderr if args.json else sys.stdout)
    return 0


def register_cli(subparsers: Any, common: Any) -> None:
    p = subparsers.add_parser(
        "tunnel", help="hold a creature in a wind tunnel: cycle-mean lift, thrust, pitching "
                       "moment and servo power at given speeds and pitches",
        **examples("patagia tunnel creature.json --speed 27 --pitch 5 --json",
                   "patagia tunnel runs/s1 --speed 20 30 40 --pitch -5 0 5 10 --plot polar.png",
                   "patagia tunnel creature.json --speed 27 --lock-wings --set servo.omega=320"))
    p.add_argument("genome", help="genome JSON file or run folder (its best)")
    p.add_argument("--speed", type=float_in(0.0, MAX_SPEED, above=True), nargs="+",
                   required=True, metavar="V", help="airspeed(s), m/s")
    p.add_argument("--pitch", type=float_in(-MAX_PITCH, MAX_PITCH), nargs="+", default=[0.0],
                   metavar="A", help="fuselage pitch(es) to the airflow, degrees, nose up "
                                     "positive (default 0)")
    p.add_argument("--seconds", type=float_in(0.0, MAX_TUNNEL_SECONDS, above=True),
                   default=6.0, help="length of each run (default 6; the last whole cycles "
                                     "after the first 2 s are measured)")
    p.add_argument("--lock-wings", action="store_true",
                   help="hold every wing joint at its gait's mean pose")
    p.add_argument("--json", action="store_true",
                   help="print JSON: one object, or a list for several speeds or pitches")
    p.add_argument("--plot", metavar="FILE", help="write the polar figure (.png or .svg)")
    common(p, "servo.omega=320")
    p.set_defaults(func=cmd_tunnel)
