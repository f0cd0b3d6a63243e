"""The gait space `patagia gait` searches (stages/gait.py, docs/model.md "Gait
search"): a body's wing gait as a vector in [-1, 1], the body kept.

Plain data: a genome's dict in, a genome's dict out; no physics.

- x[0]: the cycle, from genome.cycle's lower to its upper bound;
- per wing segment, of the first SEGMENTS (outer segments are held at their
  pose):
  - 4 control points: θ = θ̄ + m + a·sin + b·cos at the points, a stroke and
    a feather in quadrature (a sinusoid under `sim.controller = "fourier"`,
    where eq. 1 would stop the joint at each point); ψ held at ψ̄;
  - 2 control points: θ = θ̄ + m ± a and ψ = ψ̄ + m' ± a', in phase or
    antiphase;
- x[-1] of the gait: the tail bend, ±BEND rad;
- with `gait.shape` (a research option), after the gait, for every wing
  segment: its length and its neutral sweep ψ, each about the body's value by
  up to its whole range (`genome.segment_length`, `genome.psi`), clipped to it.

θ̄ and ψ̄ are the body's pose: each joint's cycle mean in the genome given
(`genome.controller_mean`, the pose `--lock-wings` holds), so the search
flies the wing's planform as bred and x = 0 is the body's own glide.
Values are controller outputs (−1..1: each joint's range), clipped there.

`cost` is what the search minimises for one flight's metrics (sim/metrics.py's
flight metrics with the servo power, how it ended):

    steady sink (m/s) + POWER_WEIGHT · (power − gait.power_budget)⁺
        + STROUHAL_WEIGHT · (gait.min_strouhal − St)⁺
        + STROKE_WEIGHT · (gait.min_stroke − stroke)⁺

and FAILED for a flight that does not last or that MuJoCo cannot fly."""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any

import numpy as np

from .genome import controller_mean

if TYPE_CHECKING:
    from .config import GaitConfig

SEGMENTS = 4  # the wing segments whose gait is searched, from the root
POINTS = (2, 4)  # the control points a gait can have
BEND = 0.5  # rad: the tail bend's search range, ±
SHAPE = 2   # values per wing segment with `gait.shape`: its length, its neutral ψ
# the 4-point stroke and feather shapes, at the control points
SIN = np.array([0.0, 1.0, 0.0, -1.0])
COS = np.array([1.0, 0.0, -1.0, 0.0])
FAILED = 100.0          # the cost of a flight that lands, blows up or cannot be flown
POWER_WEIGHT = 0.05     # m/s of sink per W/kg above the budget
STROUHAL_WEIGHT = 20.0  # m/s per unit of Strouhal number short of the minimum
STROKE_WEIGHT = 0.2     # m/s per degree of root stroke short of the minimum


def per_segment(points: int) -> int:
    """Gait values per searched segment."""
    return 3 if points == 4 else 4


def size(points: int, shaped: int = 0) -> int:
    """The length of a gait vector: the cycle, SEGMENTS segments, the tail bend,
    then SHAPE values for each of `shaped` wing segments (0: the gait alone)."""
    return 2 + per_segment(points) * SEGMENTS + SHAPE * shaped


def apply(body: dict[str, Any], x: np.ndarray, points: int,
          cycle: tuple[float, float],
          shape: dict[str, tuple[float, float]] | None = None) -> dict[str, Any]:
    """The genome dict `body` with the gait of `x` (`size(points)` values, clipped
    to [-1, 1]) about its pose on its first SEGMENTS wing segments; every other
    wing joint is held at its pose; `cycle`: genome.cycle's range. With `shape`
    (the ranges of "length" and "psi") x also holds each wing segment's
    SHAPE values, which move it about the body's."""
    if points not in POINTS:
        raise ValueError(f"a gait has {' or '.join(map(str, POINTS))} control points, "
                         f"not {points}")
    x = np.clip(np.asarray(x, dtype=np.float64), -1.0, 1.0)
    shaped = len(body["segments"]) if shape is not None else 0
    if x.shape != (size(points, shaped),):
        raise ValueError(f"a {points}-point gait{' with its shape' if shaped else ''} has "
                         f"{size(points, shaped)} values, not {x.size}")
    d = copy.deepcopy(body)
    if shape is not None:
        moves = x[size(points):].reshape(shaped, SHAPE)
        for s, move in zip(d["segments"], moves, strict=True):
            for key, v in zip(("length", "psi"), move, strict=True):
                lo, hi = shape[key]
                s[key] = float(np.clip(s[key] + v * (hi - lo), lo, hi))
        x = x[:size(points)]
    d["control_points"] = points
    d["cycle"] = cycle[0] + (x[0] + 1) / 2 * round(cycle[1] - cycle[0], 12)
    poses = [(controller_mean(s["theta_controller"]), controller_mean(s["psi_controller"]))
             for s in d["segments"]]
    for s, (theta, psi) in zip(d["segments"], poses, strict=True):
        s["theta_controller"], s["psi_controller"] = [theta] * points, [psi] * points
    k = 1
    for s, (theta, psi) in zip(d["segments"][:SEGMENTS], poses, strict=False):
        if points == 4:
            a, b, m = x[k:k + 3]
            s["theta_controller"] = np.clip(theta + m + a * SIN + b * COS, -1, 1).tolist()
        else:
            a, m, ap, mp = x[k:k + 4]
            s["theta_controller"] = np.clip([theta + m + a, theta + m - a], -1, 1).tolist()
            s["psi_controller"] = np.clip([psi + mp + ap, psi + mp - ap], -1, 1).tolist()
        k += per_segment(points)
    d["tail"]["bend"] = float(x[-1]) * BEND
    return d


def start(body: dict[str, Any], points: int, shaped: bool = False) -> np.ndarray:
    """Where a search starts: a 0.3 s cycle (of Table 1's 0.2-0.6 s) and a root
    stroke of half the θ range about the body's pose, the other segments held
    at theirs, the body's tail bend (and, `shaped`, the body's own shape)."""
    x0 = np.zeros(size(points, len(body["segments"]) if shaped else 0))
    x0[0], x0[1] = -0.5, 0.5
    x0[size(points) - 1] = np.clip(body["tail"]["bend"] / BEND, -1.0, 1.0)
    return x0


def cost(flight: dict[str, Any] | None, g: GaitConfig) -> float:
    """The search's cost of one flight (the module's formula): `flight` holds
    steady_sink_rate, strouhal, stroke_amplitude_deg, power_per_kg and end
    (None: MuJoCo could not fly it)."""
    if flight is None or flight["end"] != "timeout" or flight["steady_sink_rate"] is None:
        return FAILED
    return (flight["steady_sink_rate"]
            + POWER_WEIGHT * max(0.0, flight["power_per_kg"] - g.power_budget)
            + STROUHAL_WEIGHT * max(0.0, g.min_strouhal - (flight["strouhal"] or 0.0))
            + STROKE_WEIGHT * max(0.0, g.min_stroke - (flight["stroke_amplitude_deg"] or 0.0)))
