"""Genetic variation of creature genomes (paper: Evolution Process; Sims 1994):
mutation of every gene, n-point crossover on the segment list, grafting,
random genomes. Pure functions: the rng is passed in, parents are never
changed, and every result passes `genome.validate` (values are clipped to
their ranges). Both wings share one segment list, so mirror symmetry holds
by construction."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np

from .config import GenomeRanges
from .genome import Genome, Tail, WingSegment, random_genome, random_segment

__all__ = ["clip_genome", "crossover", "graft", "mutate", "random_individual",
           "resample_controller"]


# ---------------------------------------------------------------- helpers
def _clip(v: float, lo: float, hi: float) -> float:
    return float(min(max(v, lo), hi))


def _gauss(rng: np.random.Generator, v: float, bounds: tuple[float, float],
           scale: float) -> float:
    """v plus a normal step of `scale` times the range's width, clipped to the range."""
    lo, hi = bounds
    return _clip(v + float(rng.normal(0.0, scale * (hi - lo))), lo, hi)


def resample_controller(points: list[float], n: int) -> list[float]:
    """The periodic controller's `n`-point version: its control points sit at
    phases k/len and the new ones at k/n; linear periodic interpolation keeps
    every value in [-1, 1] and returns `points` unchanged when n == len."""
    m = len(points)
    if m == n:
        return [float(x) for x in points]
    if m == 0:
        return [0.0] * n
    xp = np.arange(m + 1) / m
    fp = np.append(np.asarray(points, dtype=float), points[0])
    return [float(_clip(x, -1.0, 1.0)) for x in np.interp(np.arange(n) / n, xp, fp)]


def _with_control_points(segments: list[WingSegment], n: int) -> list[WingSegment]:
    return [replace(s, psi_controller=resample_controller(s.psi_controller, n),
                    theta_controller=resample_controller(s.theta_controller, n))
            for s in segments]


def clip_genome(g: Genome, r: GenomeRanges) -> Genome:
    """A copy of `g` with every value inside its range and every controller
    holding `control_points` points (the segment count is clipped by dropping
    outer segments or appending copies of the last one)."""
    nc = int(_clip(int(g.control_points), *r.control_points))
    segs = [copy.deepcopy(s) for s in g.segments[: r.segments[1]]]
    while len(segs) < r.segments[0]:
        segs.append(copy.deepcopy(segs[-1]) if segs else
                    WingSegment(length=r.segment_length[0], lpercent=1, psi=r.psi[0],
                                theta=r.theta[0], psi_controller=[0.0] * nc,
                                theta_controller=[0.0] * nc))
    out = []
    for s in _with_control_points(segs, nc):
        out.append(WingSegment(
            length=_clip(s.length, *r.segment_length),
            lpercent=1 if s.lpercent else 0,
            psi=_clip(s.psi, *r.psi),
            theta=_clip(s.theta, *r.theta),
            psi_controller=[_clip(x, -1.0, 1.0) for x in s.psi_controller],
            theta_controller=[_clip(x, -1.0, 1.0) for x in s.theta_controller],
        ))
    return Genome(
        body_radius=_clip(g.body_radius, *r.body_radius),
        body_length=_clip(g.body_length, *r.body_length),
        cycle=_clip(g.cycle, *r.cycle),
        control_points=nc,
        tail=Tail(radius=_clip(g.tail.radius, *r.tail_radius),
                  bend=_clip(g.tail.bend, *r.tail_bend),
                  spread=_clip(g.tail.spread, *r.tail_spread)),
        segments=out,
    )


# --------------------------------------------------------------- operators
def random_individual(rng: np.random.Generator, r: GenomeRanges) -> Genome:
    """A fresh random genome (the GA's 10% random individuals)."""
    return random_genome(rng, r)


def mutate(g: Genome, rng: np.random.Generator, r: GenomeRanges, rate: float,
           scale: float) -> Genome:
    """Each gene changes with probability `rate`: continuous genes by a normal
    step of `scale` × their range (clipped), Lpercent flips, the control-point
    count moves by ±1 (every controller resampled), and a wing segment may be
    added (a random one at a random place) or deleted within the segment range."""
    def hit() -> bool:
        return bool(rng.random() < rate)

    out = copy.deepcopy(g)
    if hit():
        out.body_radius = _gauss(rng, out.body_radius, r.body_radius, scale)
    if hit():
        out.body_length = _gauss(rng, out.body_length, r.body_length, scale)
    if hit():
        out.cycle = _gauss(rng, out.cycle, r.cycle, scale)
    if hit():
        out.tail.radius = _gauss(rng, out.tail.radius, r.tail_radius, scale)
    if hit():
        out.tail.bend = _gauss(rng, out.tail.bend, r.tail_bend, scale)
    if hit():
        out.tail.spread = _gauss(rng, out.tail.spread, r.tail_spread, scale)
    if hit():
        lo, hi = r.control_points
        step = 1 if rng.random() < 0.5 else -1
        nc = int(_clip(out.control_points + step, lo, hi))
        if nc == out.control_points:  # at a bound: move the other way if there is room
            nc = int(_clip(out.control_points - step, lo, hi))
        out.control_points = nc
        out.segments = _with_control_points(out.segments, nc)
    for s in out.segments:
        if hit():
            s.length = _gauss(rng, s.length, r.segment_length, scale)
        if hit():
            s.psi = _gauss(rng, s.psi, r.psi, scale)
        if hit():
            s.theta = _gauss(rng, s.theta, r.theta, scale)
        if hit():
            s.lpercent = 1 - s.lpercent
        for pts in (s.psi_controller, s.theta_controller):
            for j in range(len(pts)):
                if hit():
                    pts[j] = _gauss(rng, pts[j], (-1.0, 1.0), scale)
    if hit() and len(out.segments) < r.segments[1]:
        at = int(rng.integers(0, len(out.segments) + 1))
        out.segments.insert(at, random_segment(rng, r, out.control_points))
    if hit() and len(out.segments) > r.segments[0]:
        del out.segments[int(rng.integers(0, len(out.segments)))]
    return clip_genome(out, r)


def _scalars_from(a: Genome, b: Genome, rng: np.random.Generator) -> Genome:
    """A genome (no segments yet) whose every scalar gene comes from a or b at random."""
    def pick(x: float, y: float) -> float:
        return x if rng.random() < 0.5 else y

    return Genome(
        body_radius=pick(a.body_radius, b.body_radius),
        body_length=pick(a.body_length, b.body_length),
        cycle=pick(a.cycle, b.cycle),
        control_points=int(pick(a.control_points, b.control_points)),
        tail=Tail(radius=pick(a.tail.radius, b.tail.radius),
                  bend=pick(a.tail.bend, b.tail.bend),
                  spread=pick(a.tail.spread, b.tail.spread)),
        segments=[],
    )


def crossover(a: Genome, b: Genome, rng: np.random.Generator, r: GenomeRanges,
              points: tuple[int, int] = (1, 1)) -> Genome:
    """n-point crossover on the segment lists, aligned by index (Sims 1994):
    n cut points (n drawn from `points`) split the index range and the child
    takes the pieces from a and b in turn, starting with a; past the shorter
    parent's end the segments come from whichever parent has them, so the
    child has as many segments as one of its parents. Scalar genes come from
    either parent; controllers are resampled to the chosen control-point count."""
    child = _scalars_from(a, b, rng)
    parents = (a.segments, b.segments)
    n_min = min(len(a.segments), len(b.segments))
    n_max = max(len(a.segments), len(b.segments))
    n_cuts = int(rng.integers(points[0], points[1] + 1))
    candidates = np.arange(1, n_max)  # cut k: between segment k-1 and segment k
    n_cuts = min(n_cuts, len(candidates))
    cuts = np.sort(rng.choice(candidates, size=n_cuts, replace=False)) if n_cuts else \
        np.zeros(0, dtype=int)

    def source(k: int) -> int:
        return int(np.searchsorted(cuts, k, side="right")) % 2

    # the parent whose piece reaches past the shorter parent's end decides the length
    length = len(parents[source(n_min)]) if n_min < n_max else n_max
    segs = []
    for k in range(length):
        s = source(k)
        if k >= len(parents[s]):
            s = 1 - s
        segs.append(copy.deepcopy(parents[s][k]))
    child.segments = _with_control_points(segs, child.control_points)
    return clip_genome(child, r)


def graft(a: Genome, b: Genome, rng: np.random.Generator, r: GenomeRanges) -> Genome:
    """Grafting (Sims 1994): a copy of `a` in which a run of segments starting
    at a random place is replaced by a contiguous run of `b`'s segments (the
    new branch point points at b's nodes); lengths are drawn so the child's
    segment count stays within range. Scalar genes and the control-point
    count come from `a`; b's controllers are resampled to it."""
    lo, hi = r.segments
    na, nb = len(a.segments), len(b.segments)
    # graft length m from b (starting at j) replaces d segments of a from index i
    m, j, i, d = 1, int(rng.integers(0, nb)) if nb else 0, 0, min(1, na)  # always feasible
    for _ in range(16):
        m_try = int(rng.integers(1, min(nb, hi) + 1))
        i_try = int(rng.integers(0, na + 1))
        d_lo, d_hi = max(0, na + m_try - hi), min(na - i_try, na + m_try - lo)
        if d_lo <= d_hi:
            m, i = m_try, i_try
            d = int(rng.integers(d_lo, d_hi + 1))
            j = int(rng.integers(0, nb - m + 1))
            break
    piece = _with_control_points([copy.deepcopy(s) for s in b.segments[j:j + m]],
                                 a.control_points)
    child = copy.deepcopy(a)
    child.segments = child.segments[:i] + piece + child.segments[i + d:]
    return clip_genome(child, r)
