"""`patagia render`: a flight as a video, a strip or one frame."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..errors import UsageError
from ..viz.render import STRIP_EVERY, choose_gl_backend, render_still, render_video
from .common import (
    MAX_SECONDS,
    SECONDS,
    command_config,
    examples,
    flight_request,
    float_in,
    int_in,
)

VIDEO_SUFFIXES = (".mp4", ".gif")


def cmd_render(args: argparse.Namespace) -> int:
    out = Path(args.output)
    suffix = out.suffix.lower()
    if suffix not in VIDEO_SUFFIXES + (".png",):
        raise UsageError(f"-o {args.output}: expected a .mp4, .gif or .png file name")
    if args.strip and suffix != ".png":
        raise UsageError(f"--strip writes a picture: expected -o FILE.png, got {args.output}")
    if args.frame is not None and suffix != ".png":
        raise UsageError(f"--frame writes a picture: expected -o FILE.png, got {args.output}")
    if args.strip and args.frame is not None:
        raise UsageError("--strip and --frame: give one of them")
    still = suffix == ".png"
    strip = still and args.frame is None
    width = args.width or (1600 if strip else 640)
    height = args.height or (600 if strip else 480)
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise UsageError(f"--width {width} --height {height}: expected 16 to 8192 pixels")
    if suffix == ".mp4" and (width % 2 or height % 2):
        raise UsageError(f"--width {width} --height {height}: mp4 needs even sizes")
    if not out.parent.exists():
        raise UsageError(f"-o {args.output}: folder {out.parent} does not exist")

    choose_gl_backend()  # before MuJoCo's rendering is touched
    from ..sim.develop import develop
    from ..sim.flight import FlightError, fly_one

    cfg = command_config(args, args.genome)
    genome, brain, path, steps = flight_request(args, cfg)
    creature = develop(genome, cfg)
    try:
        flight = fly_one(creature, cfg, steps, brain=brain, path=path).sound()
    except FlightError as e:
        print(f"patagia: {e}", file=sys.stderr)
        return 1
    end = flight.result.end_reason
    films = not args.no_films
    if still:
        render_still(creature, cfg, flight, out, width, height,
                     at=None if strip else args.frame, every=args.every, films=films,
                     forces=args.forces)
        what = "strip" if strip else f"frame at {args.frame:g} s"
        print(f"wrote {out} ({what}, {width}x{height}, flight {flight.time[-1]:.2f} s, {end})")
    else:
        n = render_video(creature, cfg, flight, out, width, height, args.fps,
                         forces=args.forces, films=films)
        print(f"wrote {out} ({n} frames, {width}x{height} at {args.fps:g} fps, flight "
              f"{flight.time[-1]:.2f} s, {end})")
    return 0


def register_cli(subparsers: Any, common: Any) -> None:
    p = subparsers.add_parser(
        "render", help="render a flight as mp4/gif video or a png (strip or one frame)",
        **examples("patagia render runs/s1 -o flight.mp4",
                   "patagia render runs/s1 --strip -o strip.png --set sim.speed=30",
                   "patagia render runs/s1 --brain runs/s2 --path course -o path.mp4"))
    p.add_argument("genome", metavar="RUN_OR_GENOME", help="genome JSON file or run folder")
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="FILE.mp4 or FILE.gif (video), FILE.png (strip, or --frame)")
    p.add_argument("--seconds", type=SECONDS,
                   help="flight length (default: 500 steps = 25 s; with --brain 1000 steps)")
    p.add_argument("--width", type=int_in(16, 8192), help="pixels (default 640; strip 1600)")
    p.add_argument("--height", type=int_in(16, 8192), help="pixels (default 480; strip 600)")
    p.add_argument("--fps", type=float_in(0.0, 1000.0, above=True), default=30.0,
                   help="video frame rate (default 30)")
    p.add_argument("--forces", action="store_true", help="draw the aerodynamic force arrows")
    p.add_argument("--strip", action="store_true",
                   help="one picture of poses every --every steps (the paper's Fig. 18)")
    p.add_argument("--every", type=int_in(1, 10**6), default=STRIP_EVERY,
                   help=f"steps between strip poses (default {STRIP_EVERY})")
    p.add_argument("--frame", type=float_in(0.0, MAX_SECONDS), metavar="T",
                   help="with -o FILE.png: the chase-camera frame at T seconds")
    p.add_argument("--no-films", action="store_true", help="hide the films")
    p.add_argument("--brain", metavar="FILE_OR_RUN",
                   help="stage 2: fly with this brain (brain JSON or stage-2 run folder)")
    p.add_argument("--path", metavar="NAME_OR_FILE",
                   help="stage 2: the path to follow, drawn with the brain's target point")
    common(p, "sim.speed=30")
    p.set_defaults(func=cmd_render)

