"""Piecewise-linear 3D paths: file formats, the built-in library and a seeded
random-path generator.

Waypoints are metres relative to the creature's start (x forward, y left, z
up); the start is (0, 0, 0) and the first waypoint should be there too.
File formats:
- JSON: {"format": "patagia.path", "version": 1, "name": "...",
  "waypoints": [[x, y, z], ...]}
- CSV: a header line `x,y,z` then one waypoint per line.
Built-in paths are drawn in the horizontal plane and then tilted down by a
glide slope (`stage2.path_glide_ratio`, 0 for level paths): the creatures of
stage 1 glide, so a level path would ask for flight they cannot do.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..files import parse_json, read_text, write_atomic

if TYPE_CHECKING:
    from .config import Config

FORMAT = "patagia.path"
VERSION = 1
# How far a path may reach (docs/model.md, "Ranges of what is loaded"): every
# coordinate and every leg within MAX_EXTENT m, the whole path within
# MAX_LENGTH m. A flight covers a few km (2.5 km for the built-in paths); these
# bounds are far beyond any, and keep every distance the core computes finite.
MAX_EXTENT = 1e6
MAX_LENGTH = 1e7


class PathError(InputError):
    """A path file or name that is not acceptable (one clear line)."""


@dataclass
class FlightPath:
    name: str
    waypoints: np.ndarray  # (n, 3), relative to the start

    def __post_init__(self) -> None:
        self.waypoints = np.asarray(self.waypoints, dtype=np.float64)
        check_waypoints(self.waypoints, self.name)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1).sum())

    def world(self, altitude: float) -> np.ndarray:
        return self.waypoints + np.array([0.0, 0.0, altitude])

    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "name": self.name,
                "waypoints": self.waypoints.tolist()}

    def save(self, path: str | Path) -> None:
        """Write the path as CSV (by its suffix) or JSON, atomically (patagia.files)."""
        p = Path(path)
        if p.suffix.lower() == ".csv":
            text = io.StringIO()
            np.savetxt(text, self.waypoints, delimiter=",", header="x,y,z", comments="",
                       fmt="%.17g")
            write_atomic(p, text.getvalue())
        else:
            write_atomic(p, json.dumps(self.to_dict(), indent=1) + "\n")


def check_waypoints(w: np.ndarray, name: str) -> None:
    if w.ndim != 2 or w.shape[1] != 3:
        raise PathError(f"path {name}: waypoints must be a list of [x, y, z]")
    if len(w) < 2:
        raise PathError(f"path {name}: needs at least 2 waypoints, got {len(w)}")
    if not np.all(np.isfinite(w)):
        raise PathError(f"path {name}: every coordinate must be a finite number")
    far = np.flatnonzero(np.any(np.abs(w) > MAX_EXTENT, axis=1))
    if far.size:
        i = int(far[0])
        raise PathError(f"path {name}: waypoint {i} {w[i].tolist()} is beyond ±{MAX_EXTENT:g} m "
                        "(a path reaches at most 1,000 km from its start)")
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if np.any(seg < 1e-6):
        i = int(np.argmax(seg < 1e-6))
        raise PathError(f"path {name}: waypoints {i} and {i + 1} coincide")
    if np.any(seg > MAX_EXTENT):
        i = int(np.argmax(seg > MAX_EXTENT))
        raise PathError(f"path {name}: waypoints {i} and {i + 1} are {seg[i]:.4g} m apart, "
                        f"more than {MAX_EXTENT:g} m")
    if seg.sum() > MAX_LENGTH:
        raise PathError(f"path {name}: {seg.sum():.4g} m long, more than {MAX_LENGTH:g} m")


def load_path(path: str | Path) -> FlightPath:
    p = Path(path)
    text = read_text(p, "path", PathError)
    if p.suffix.lower() == ".csv":
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
        if not lines or [c.strip() for c in lines[0].split(",")] != ["x", "y", "z"]:
            raise PathError(f"path {p}: a CSV path starts with the header x,y,z")
        rows = []
        for k, ln in enumerate(lines[1:], start=2):
            cells = ln.split(",")
            try:
                if len(cells) != 3:
                    raise ValueError
                rows.append([float(c) for c in cells])
            except ValueError:
                raise PathError(f"path {p}: line {k} is not three numbers: {ln[:40]!r}") from None
        return FlightPath(p.stem, np.array(rows).reshape(-1, 3))
    data = parse_json(text, f"path {p}", PathError)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise PathError(f"path {p}: expected a JSON object with format {FORMAT!r}")
    if data.get("version") != VERSION:
        raise PathError(f"path {p}: version must be {VERSION}")
    pts = data.get("waypoints")
    if not isinstance(pts, list) or not all(
            isinstance(q, list) and len(q) == 3 and all(
                isinstance(c, int | float) and not isinstance(c, bool) for c in q) for q in pts):
        raise PathError(f"path {p}: waypoints must be a list of [x, y, z] numbers")
    name = data.get("name", p.stem)
    return FlightPath(str(name), np.array(pts, dtype=np.float64).reshape(-1, 3))


# ---------------------------------------------------------------- library
def _arc(start: np.ndarray, heading: float, radius: float, turn: float,
         pieces: int) -> tuple[list[np.ndarray], float]:
    """Points of a horizontal circular arc (turn > 0: left), and the new heading."""
    pts = []
    center = start + radius * np.array([-math.sin(heading), math.cos(heading), 0.0]) * \
        math.copysign(1.0, turn)
    a0 = heading - math.copysign(math.pi / 2, turn)
    for k in range(1, pieces + 1):
        a = a0 + turn * k / pieces
        pts.append(center + radius * np.array([math.cos(a), math.sin(a), 0.0]))
    return pts, heading + turn


class _Turtle:
    def __init__(self) -> None:
        self.pts = [np.zeros(3)]
        self.heading = 0.0

    def forward(self, dist: float, climb: float = 0.0) -> _Turtle:
        p = self.pts[-1] + np.array([dist * math.cos(self.heading),
                                     dist * math.sin(self.heading), climb])
        self.pts.append(p)
        return self

    def turn(self, angle_deg: float, radius: float, climb: float = 0.0) -> _Turtle:
        pieces = max(2, math.ceil(abs(angle_deg) / 15))
        pts, self.heading = _arc(self.pts[-1], self.heading, radius, math.radians(angle_deg),
                                 pieces)
        z0 = self.pts[-1][2]
        for k, p in enumerate(pts, start=1):
            p[2] = z0 + climb * k / pieces
        self.pts.extend(pts)
        return self

    def array(self) -> np.ndarray:
        return np.array(self.pts)


def _glide(w: np.ndarray, glide_ratio: float) -> np.ndarray:
    """Tilt a path down by one metre per `glide_ratio` metres flown horizontally."""
    if glide_ratio <= 0:
        return w
    horiz = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w[:, :2], axis=0),
                                                            axis=1))])
    out = w.copy()
    out[:, 2] -= horiz / glide_ratio
    return out


def _builtins() -> dict[str, np.ndarray]:
    t = _Turtle
    return {
        "straight": t().forward(2500).array(),
        "left": t().forward(600).turn(90, 300).forward(1200).array(),
        "right": t().forward(600).turn(-90, 300).forward(1200).array(),
        "zigzag": _zigzag(),
        "s-curve": t().forward(400).turn(90, 300).turn(-90, 300).forward(800).array(),
        "figure-eight": t().forward(200).turn(360, 250).turn(-360, 250).forward(200).array(),
        "helix": t().forward(300).turn(720, 300, climb=200).forward(300).array(),
        "course": t().forward(500).turn(60, 250, climb=-60).forward(300)
                     .turn(-90, 250).forward(300, climb=60).turn(-45, 250)
                     .forward(300).turn(90, 250, climb=-40).forward(400).array(),
    }


def _zigzag() -> np.ndarray:
    t = _Turtle().forward(300)
    t.turn(30, 200)
    for k in range(4):
        t.forward(300).turn(-60 if k % 2 == 0 else 60, 200)
    return t.forward(300).array()


BUILTIN_NAMES = ("straight", "left", "right", "zigzag", "s-curve", "figure-eight", "helix",
                 "course")


def builtin(name: str, glide_ratio: float = 6.0) -> FlightPath:
    table = _builtins()
    if name not in table:
        raise PathError(f"unknown path {name!r} (built-in: {', '.join(BUILTIN_NAMES)})")
    return FlightPath(name, _glide(table[name], glide_ratio))


def random_path(rng: np.random.Generator, difficulty: float = 0.5, length: float = 2500.0,
                glide_ratio: float = 6.0) -> FlightPath:
    """A seeded random path: straight legs joined by turns of up to 90°·difficulty
    and climbs of up to ±60 m·difficulty per leg, each turn and the leg after it
    climbing at one slope (at most 60·difficulty / 200 m, 8.5° at 0.5).

    Until 2026-12-18 the whole climb was made on the turn's arc, so a turn of a
    few degrees stepped the path up or down by up to 30 m in a few metres (73°
    climbs and 69° drops among the held-out paths of seeds [10000, i]), steps no
    glider follows; the draws are the same, so the paths turn as they did."""
    if not 0.0 <= difficulty <= 1.0:
        raise PathError(f"difficulty {difficulty}: expected a value in [0, 1]")
    t = _Turtle().forward(300)
    flown = 300.0
    while flown < length:
        angle = rng.uniform(-90.0, 90.0) * difficulty
        radius = rng.uniform(200.0, 400.0)
        climb = rng.uniform(-60.0, 60.0) * difficulty
        leg = rng.uniform(200.0, 500.0)
        angle = angle if abs(angle) > 1.0 else 1.0
        arc = radius * math.radians(abs(angle))
        t.turn(angle, radius, climb=climb * arc / (arc + leg))
        t.forward(leg, climb=climb * leg / (arc + leg))
        flown += arc + leg
    return FlightPath(f"random-d{difficulty:g}", _glide(t.array(), glide_ratio))


def held_out_path(i: int, difficulty: float = 0.5, glide_ratio: float = 6.0) -> FlightPath:
    """Held-out random path i: `random_path` from the seed [10000, i], which no
    training draws (`generation_paths` seeds [seed, generation, 2]). The
    generalisation figures of benchmarks/RESULTS.md fly i = 0..19 at 0.5."""
    return random_path(np.random.default_rng([10000, i]), difficulty, glide_ratio=glide_ratio)


def resolve(spec: str, glide_ratio: float = 6.0) -> FlightPath:
    """A built-in name or a path file."""
    if spec in BUILTIN_NAMES:
        return builtin(spec, glide_ratio)
    p = Path(spec)
    if p.exists():
        return load_path(p)
    raise PathError(f"unknown path {spec!r}: not a built-in ({', '.join(BUILTIN_NAMES)}) "
                    "and no such file")


def generation_paths(spec: str, cfg: Config, seed: int, generation: int) -> list[FlightPath]:
    """The training paths of one generation: a fixed path, or K fresh random ones."""
    st = cfg.stage2
    if spec.startswith("random:"):
        k = int(spec.split(":", 1)[1])
        rng = np.random.default_rng([seed, generation, 2])
        return [_stage2_random_path(cfg, rng) for _ in range(k)]
    return [resolve(spec, st.path_glide_ratio)]


def _stage2_random_path(cfg: Config, rng: np.random.Generator) -> FlightPath:
    """A random path as stage 2 draws them: the config's difficulty and slope."""
    return random_path(rng, cfg.stage2.random_difficulty,
                       glide_ratio=cfg.stage2.path_glide_ratio)


# the completion of a path at which it counts as followed (completed): the
# figures of benchmarks/RESULTS.md, the demo, a run's validation
FOLLOWED = 0.95


def validation_paths(cfg: Config, seed: int, n: int) -> list[FlightPath]:
    """The n random paths a run on random:K judges its kept brain on
    (stage2.validation_paths): seeds [seed, i, 3], which neither training
    (`generation_paths`, [seed, generation, 2]) nor the held-out paths
    (`held_out_path`, [10000, i]) draw."""
    return [_stage2_random_path(cfg, np.random.default_rng([seed, i, 3])) for i in range(n)]


def parse_paths_spec(spec: str) -> str:
    if spec.startswith("random:"):
        tail = spec.split(":", 1)[1]
        if not tail.isdigit() or int(tail) < 1:
            raise PathError(f"--paths {spec}: expected random:K with K a positive integer")
    return spec

