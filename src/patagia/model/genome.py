"""The creature genotype (paper: Genotype Representation; DESIGN.md §2.1):
random genomes within Table 1's ranges, exact JSON round trip, validation
that names the offending field. Knows nothing of MuJoCo."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..files import parse_json, read_json, write_atomic
from .config import GenomeRanges

FORMAT = "patagia.genome"
VERSION = 1


class GenomeError(InputError):
    """A genome that breaks the schema or a range (one clear line)."""


@dataclass
class WingSegment:
    """One wing cylinder and the 2-DOF joint to its parent (the previous node)."""

    length: float                # m
    lpercent: int                # 0: child starts at the parent's start, 1: at its end
    psi: float                   # neutral angle between parent and child axes, rad
    theta: float                 # neutral rotation about the parent's axis, rad
    psi_controller: list[float]  # control points in [-1, 1] for the ψ (sweep) joint
    theta_controller: list[float]  # control points for the θ (dihedral/flap) joint


@dataclass
class Tail:
    """Fan tail at the rear of the fuselage; its neutral pose."""

    radius: float  # m
    bend: float    # incidence, rad (negative: trailing edge up)
    spread: float  # fan angle, rad


@dataclass
class Genome:
    """Root (fuselage) + wing-root (two mirror connections) + wing segments."""

    body_radius: float
    body_length: float
    cycle: float          # controller cycle duration D, s
    control_points: int   # Nc, shared by every controller
    tail: Tail
    segments: list[WingSegment] = field(default_factory=list)

    # -------------------------------------------------------------- JSON
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "body": {"radius": self.body_radius, "length": self.body_length},
            "wing_root": {"connections": "mirror"},
            "cycle": self.cycle,
            "control_points": self.control_points,
            "tail": {"radius": self.tail.radius, "bend": self.tail.bend,
                     "spread": self.tail.spread},
            "segments": [
                {"length": s.length, "lpercent": s.lpercent, "psi": s.psi, "theta": s.theta,
                 "psi_controller": list(s.psi_controller),
                 "theta_controller": list(s.theta_controller)}
                for s in self.segments
            ],
        }

    def to_json(self) -> str:
        # repr-exact floats: json.dumps writes the shortest round-tripping form
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_dict(cls, data: Any, ranges: GenomeRanges | None = None) -> Genome:
        genome = _parse(data)
        validate(genome, ranges or GenomeRanges())
        return genome

    @classmethod
    def from_json(cls, text: str, ranges: GenomeRanges | None = None) -> Genome:
        return cls.from_dict(parse_json(text, "genome", GenomeError), ranges)

    @classmethod
    def load(cls, path: str | Path, ranges: GenomeRanges | None = None) -> Genome:
        p = Path(path)
        data = read_json(p, "genome", GenomeError)
        try:
            return cls.from_dict(data, ranges)
        except GenomeError as e:
            raise GenomeError(f"{p}: {e}") from None

    def save(self, path: str | Path) -> None:
        """Write the genome as JSON, atomically (patagia.files)."""
        write_atomic(path, self.to_json() + "\n")

    @property
    def n_dofs(self) -> int:
        """Wing joint DOFs of both wings (the paper's N)."""
        return 4 * len(self.segments)

    @property
    def joint_names(self) -> list[str]:
        """The wing joints in actuator order (develop's, and the network's
        outputs'): the left wing's segments root first, θ then ψ each, then the
        right wing's."""
        return [f"{side}{i}_{dof}" for side in "LR" for i in range(len(self.segments))
                for dof in ("theta", "psi")]


# ------------------------------------------------------------------ random
def random_genome(rng: np.random.Generator, ranges: GenomeRanges | None = None,
                  segments: int | None = None) -> Genome:
    r = ranges or GenomeRanges()
    nc = int(rng.integers(r.control_points[0], r.control_points[1] + 1))
    k = segments if segments is not None else int(rng.integers(r.segments[0], r.segments[1] + 1))
    return Genome(
        body_radius=float(rng.uniform(*r.body_radius)),
        body_length=float(rng.uniform(*r.body_length)),
        cycle=float(rng.uniform(*r.cycle)),
        control_points=nc,
        tail=Tail(radius=float(rng.uniform(*r.tail_radius)),
                  bend=float(rng.uniform(*r.tail_bend)),
                  spread=float(rng.uniform(*r.tail_spread))),
        segments=[random_segment(rng, r, nc) for _ in range(k)],
    )


def random_segment(rng: np.random.Generator, r: GenomeRanges, nc: int) -> WingSegment:
    return WingSegment(
        length=float(rng.uniform(*r.segment_length)),
        lpercent=int(rng.integers(0, 2)),
        psi=float(rng.uniform(*r.psi)),
        theta=float(rng.uniform(*r.theta)),
        psi_controller=[float(x) for x in rng.uniform(-1, 1, nc)],
        theta_controller=[float(x) for x in rng.uniform(-1, 1, nc)],
    )


# -------------------------------------------------------------- validation
def _num(where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise GenomeError(f"{where}: expected a number, got {json.dumps(v)[:40]}")
    if not math.isfinite(v):
        raise GenomeError(f"{where}: expected a finite number, got {v}")
    return float(v)


def _int(where: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise GenomeError(f"{where}: expected an integer, got {json.dumps(v)[:40]}")
    return v


def _table(where: str, v: Any, keys: set[str]) -> dict:
    if not isinstance(v, dict):
        raise GenomeError(f"{where}: expected an object, got {type(v).__name__}")
    missing = keys - v.keys()
    if missing:
        raise GenomeError(f"{where}: missing field {sorted(missing)[0]!r}")
    extra = v.keys() - keys
    if extra:
        raise GenomeError(f"{where}: unknown field {sorted(extra)[0]!r}")
    return v


def _parse(data: Any) -> Genome:
    top = _table("genome", data, {"format", "version", "body", "wing_root", "cycle",
                                  "control_points", "tail", "segments"})
    if top["format"] != FORMAT:
        raise GenomeError(f"format: expected {FORMAT!r}, got {json.dumps(top['format'])[:40]}")
    if top["version"] != VERSION:
        raise GenomeError(f"version: expected {VERSION}, got {json.dumps(top['version'])[:40]}")
    body = _table("body", top["body"], {"radius", "length"})
    wr = _table("wing_root", top["wing_root"], {"connections"})
    if wr["connections"] != "mirror":
        raise GenomeError("wing_root.connections: expected 'mirror'")
    tail = _table("tail", top["tail"], {"radius", "bend", "spread"})
    segs = top["segments"]
    if not isinstance(segs, list):
        raise GenomeError("segments: expected a list")
    segments = []
    for i, s in enumerate(segs):
        w = f"segments[{i}]"
        s = _table(w, s, {"length", "lpercent", "psi", "theta", "psi_controller",
                          "theta_controller"})
        ctrl = {}
        for name in ("psi_controller", "theta_controller"):
            pts = s[name]
            if not isinstance(pts, list):
                raise GenomeError(f"{w}.{name}: expected a list of numbers")
            ctrl[name] = [_num(f"{w}.{name}[{j}]", x) for j, x in enumerate(pts)]
        segments.append(WingSegment(
            length=_num(f"{w}.length", s["length"]),
            lpercent=_int(f"{w}.lpercent", s["lpercent"]),
            psi=_num(f"{w}.psi", s["psi"]),
            theta=_num(f"{w}.theta", s["theta"]),
            **ctrl,
        ))
    return Genome(
        body_radius=_num("body.radius", body["radius"]),
        body_length=_num("body.length", body["length"]),
        cycle=_num("cycle", top["cycle"]),
        control_points=_int("control_points", top["control_points"]),
        tail=Tail(radius=_num("tail.radius", tail["radius"]),
                  bend=_num("tail.bend", tail["bend"]),
                  spread=_num("tail.spread", tail["spread"])),
        segments=segments,
    )


def _check(where: str, v: float, lo: float, hi: float, tol: float = 1e-12) -> None:
    if not (lo - tol <= v <= hi + tol):
        raise GenomeError(f"{where} = {v:.6g} is outside [{lo:.6g}, {hi:.6g}]")


def validate(g: Genome, r: GenomeRanges) -> None:
    """Raise GenomeError naming the first field that breaks a range or the schema."""
    _check("body.radius", g.body_radius, *r.body_radius)
    _check("body.length", g.body_length, *r.body_length)
    _check("cycle", g.cycle, *r.cycle)
    _check("control_points", g.control_points, *r.control_points)
    _check("tail.radius", g.tail.radius, *r.tail_radius)
    _check("tail.bend", g.tail.bend, *r.tail_bend)
    _check("tail.spread", g.tail.spread, *r.tail_spread)
    n = len(g.segments)
    if not r.segments[0] <= n <= r.segments[1]:
        raise GenomeError(f"segments: {n} wing segments, expected {r.segments[0]} to "
                          f"{r.segments[1]}")
    for i, s in enumerate(g.segments):
        w = f"segments[{i}]"
        _check(f"{w}.length", s.length, *r.segment_length)
        if s.lpercent not in (0, 1):
            raise GenomeError(f"{w}.lpercent = {s.lpercent}: expected 0 or 1")
        _check(f"{w}.psi", s.psi, *r.psi)
        _check(f"{w}.theta", s.theta, *r.theta)
        for name in ("psi_controller", "theta_controller"):
            pts = getattr(s, name)
            if len(pts) != g.control_points:
                raise GenomeError(f"{w}.{name}: {len(pts)} control points, expected "
                                  f"control_points = {g.control_points}")
            for j, x in enumerate(pts):
                _check(f"{w}.{name}[{j}]", x, -1.0, 1.0)


# ------------------------------------------------------------- transforms
def controller_mean(points: list[float]) -> float:
    """The cycle mean of eq. 1's U(t) for control points `points`: each
    segment's piecewise cosine 0.5(a+b) + 0.5(a-b)cos(phi), phi from 0 to pi,
    averages (a+b)/2, so over the cycle the mean is that of the points."""
    return math.fsum(points) / len(points) if points else 0.0


def locked_wings(genome: Genome) -> Genome:
    """`genome` with every wing joint held at its gait's mean pose: each
    controller's control points replaced by their cycle mean (`controller_mean`),
    so the creature glides with its gait's average shape (`simulate
    --lock-wings`, `patagia tunnel`). Body, wings, tail and cycle unchanged."""
    def held(points: list[float]) -> list[float]:
        return [controller_mean(points)] * len(points)

    return Genome(
        body_radius=genome.body_radius, body_length=genome.body_length, cycle=genome.cycle,
        control_points=genome.control_points,
        tail=Tail(radius=genome.tail.radius, bend=genome.tail.bend, spread=genome.tail.spread),
        segments=[WingSegment(length=s.length, lpercent=s.lpercent, psi=s.psi, theta=s.theta,
                              psi_controller=held(s.psi_controller),
                              theta_controller=held(s.theta_controller))
                  for s in genome.segments])
