"""Genome operators: every result is a valid genome, structure is kept, and
each operator does what its docstring says (exact checks on hand-built cases)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from patagia.model import operators as op
from patagia.model.config import GenomeRanges
from patagia.model.genome import Genome, Tail, WingSegment, random_genome, validate

R = GenomeRanges()


def _floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def genomes(draw: st.DrawFn, r: GenomeRanges = R) -> Genome:
    """Any valid genome, bounds included (a hypothesis strategy)."""
    nc = draw(st.integers(*r.control_points))
    n = draw(st.integers(*r.segments))
    ctrl = st.lists(_floats(-1.0, 1.0), min_size=nc, max_size=nc)
    segs = [WingSegment(length=draw(_floats(*r.segment_length)),
                        lpercent=draw(st.integers(0, 1)), psi=draw(_floats(*r.psi)),
                        theta=draw(_floats(*r.theta)), psi_controller=draw(ctrl),
                        theta_controller=draw(ctrl)) for _ in range(n)]
    return Genome(body_radius=draw(_floats(*r.body_radius)),
                  body_length=draw(_floats(*r.body_length)), cycle=draw(_floats(*r.cycle)),
                  control_points=nc,
                  tail=Tail(radius=draw(_floats(*r.tail_radius)),
                            bend=draw(_floats(*r.tail_bend)),
                            spread=draw(_floats(*r.tail_spread))),
                  segments=segs)


seeds = st.integers(0, 2**32 - 1)
FAST = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(genomes(), seeds, _floats(0.0, 1.0), _floats(0.0, 3.0))
def test_mutate_always_yields_a_valid_genome_and_leaves_the_parent_alone(g, seed, rate, scale):
    before = g.to_dict()
    child = op.mutate(g, np.random.default_rng(seed), R, rate, scale)
    validate(child, R)
    assert g.to_dict() == before


@FAST
@given(genomes(), genomes(), seeds, st.integers(1, 4))
def test_crossover_always_yields_a_valid_genome(a, b, seed, n):
    da, db = a.to_dict(), b.to_dict()
    child = op.crossover(a, b, np.random.default_rng(seed), R, (1, n))
    validate(child, R)
    assert len(child.segments) in (len(a.segments), len(b.segments))
    assert (a.to_dict(), b.to_dict()) == (da, db)


@FAST
@given(genomes(), genomes(), seeds)
def test_graft_always_yields_a_valid_genome(a, b, seed):
    da, db = a.to_dict(), b.to_dict()
    child = op.graft(a, b, np.random.default_rng(seed), R)
    validate(child, R)
    assert (a.to_dict(), b.to_dict()) == (da, db)


@FAST
@given(seeds)
def test_random_individual_is_valid(seed):
    validate(op.random_individual(np.random.default_rng(seed), R), R)


def test_mutate_with_rate_zero_is_an_exact_copy():
    g = random_genome(np.random.default_rng(3), R)
    assert op.mutate(g, np.random.default_rng(0), R, 0.0, 0.5).to_dict() == g.to_dict()


def test_mutation_changes_every_kind_of_gene():
    r = GenomeRanges(theta=(-0.2, 0.2))  # the default θ range is a point; open it to see it move
    rng = np.random.default_rng(11)
    changed: set[str] = set()
    counts: set[int] = set()
    for _ in range(80):
        g = random_genome(rng, r, segments=6)
        c = op.mutate(g, rng, r, 0.5, 0.2)
        validate(c, r)
        counts.add(len(c.segments) - len(g.segments))
        for name in ("body_radius", "body_length", "cycle", "control_points"):
            if getattr(c, name) != getattr(g, name):
                changed.add(name)
        for name in ("radius", "bend", "spread"):
            if getattr(c.tail, name) != getattr(g.tail, name):
                changed.add(f"tail.{name}")
        if len(c.segments) == len(g.segments):
            for s, t in zip(c.segments, g.segments, strict=True):
                for name in ("length", "psi", "theta", "lpercent"):
                    if getattr(s, name) != getattr(t, name):
                        changed.add(name)
                if c.control_points == g.control_points and \
                        s.psi_controller != t.psi_controller:
                    changed.add("controller")
    assert changed == {"body_radius", "body_length", "cycle", "control_points", "tail.radius",
                       "tail.bend", "tail.spread", "length", "psi", "theta", "lpercent",
                       "controller"}
    assert counts == {-1, 0, 1}  # add, delete, both or neither


def test_mutation_adds_and_deletes_segments_only_within_range():
    rng = np.random.default_rng(5)
    lo, hi = R.segments
    for n in (lo, hi):
        for _ in range(40):
            c = op.mutate(random_genome(rng, R, segments=n), rng, R, 1.0, 0.1)
            assert lo <= len(c.segments) <= hi


def test_mutation_steps_are_clipped_to_the_range():
    g = random_genome(np.random.default_rng(1), R)
    g.body_radius = R.body_radius[1]
    rng = np.random.default_rng(2)
    radii = [op.mutate(g, rng, R, 1.0, 5.0).body_radius for _ in range(50)]
    assert max(radii) == R.body_radius[1] and min(radii) == R.body_radius[0]


def test_resample_controller_keeps_points_and_interpolates_periodically():
    assert op.resample_controller([0.5, -0.5], 2) == [0.5, -0.5]
    # 2 points at phases 0, 1/2 -> 4 points at 0, 1/4, 1/2, 3/4 (wrapping to p0)
    assert op.resample_controller([1.0, -1.0], 4) == [1.0, 0.0, -1.0, 0.0]
    assert op.resample_controller([1.0, 0.0, -1.0, 0.0], 2) == [1.0, -1.0]


def test_control_point_mutation_resamples_every_controller():
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(30):
        g = random_genome(rng, R)
        c = op.mutate(g, rng, R, 1.0, 0.0)  # scale 0: only the discrete genes move
        seen.add(c.control_points - g.control_points)
        for s in c.segments:
            assert len(s.psi_controller) == len(s.theta_controller) == c.control_points
    assert seen == {-1, 1}


def _segment(tag: float, nc: int = 2) -> WingSegment:
    """A segment recognisable by its length (0.2 + tag / 100)."""
    return WingSegment(length=0.2 + tag / 100, lpercent=1, psi=0.5, theta=0.0,
                       psi_controller=[0.0] * nc, theta_controller=[0.0] * nc)


def _tagged(tags: list[int], nc: int = 2, radius: float = 0.2) -> Genome:
    return Genome(body_radius=radius, body_length=1.0, cycle=0.3, control_points=nc,
                  tail=Tail(radius=0.5, bend=-0.1, spread=1.0),
                  segments=[_segment(t, nc) for t in tags])


def _tags(g: Genome) -> list[int]:
    return [round((s.length - 0.2) * 100) for s in g.segments]


def test_one_point_crossover_takes_a_prefix_of_a_and_the_rest_of_b():
    a, b = _tagged([1, 2, 3, 4, 5]), _tagged([11, 12, 13, 14, 15])
    rng = np.random.default_rng(0)
    cuts = set()
    for _ in range(100):
        t = _tags(op.crossover(a, b, rng, R, (1, 1)))
        k = next(i for i, x in enumerate(t) if x > 10)
        assert t == [1, 2, 3, 4, 5][:k] + [11, 12, 13, 14, 15][k:]
        cuts.add(k)
    assert cuts == {1, 2, 3, 4}


def test_crossover_of_unequal_parents_has_one_parents_length():
    a, b = _tagged([1, 2, 3, 4]), _tagged([11, 12, 13, 14, 15, 16, 17])
    rng = np.random.default_rng(1)
    for _ in range(100):
        t = _tags(op.crossover(a, b, rng, R, (1, 3)))
        assert len(t) in (4, 7)
        for k, x in enumerate(t):  # position kept: segment k comes from a's or b's slot k
            assert x in (k + 1, k + 11)


def test_crossover_scalars_come_from_either_parent_and_controllers_follow_nc():
    a, b = _tagged([1, 2, 3, 4], nc=2, radius=0.15), _tagged([5, 6, 7, 8], nc=5, radius=0.35)
    rng = np.random.default_rng(2)
    radii, ncs = set(), set()
    for _ in range(60):
        c = op.crossover(a, b, rng, R)
        radii.add(c.body_radius)
        ncs.add(c.control_points)
        validate(c, R)
    assert radii == {0.15, 0.35} and ncs == {2, 5}


def test_graft_splices_a_run_of_b_into_a():
    a, b = _tagged([1, 2, 3, 4, 5, 6]), _tagged([11, 12, 13, 14, 15, 16, 17, 18])
    rng = np.random.default_rng(3)
    for _ in range(200):
        c = op.graft(a, b, rng, R)
        t = _tags(c)
        assert c.body_radius == a.body_radius and c.control_points == a.control_points
        # t = a[:i] + b[j:j+m] + a[i+d:], with m >= 1
        i = next(k for k, x in enumerate(t) if x > 10)
        m = sum(1 for x in t if x > 10)
        piece = t[i:i + m]
        assert all(x > 10 for x in piece)
        assert piece == list(range(piece[0], piece[0] + m))  # contiguous in b
        assert t[:i] == [1, 2, 3, 4, 5, 6][:i]
        rest = t[i + m:]
        assert rest == [1, 2, 3, 4, 5, 6][6 - len(rest):] if rest else True
        assert R.segments[0] <= len(t) <= R.segments[1]


def test_graft_at_the_segment_limit_stays_in_range():
    lo, hi = R.segments
    rng = np.random.default_rng(4)
    for na, nb in ((hi, hi), (lo, lo), (lo, hi), (hi, lo)):
        a, b = _tagged(list(range(1, na + 1))), _tagged(list(range(11, 11 + nb)))
        for _ in range(50):
            assert lo <= len(op.graft(a, b, rng, R).segments) <= hi


def test_operators_are_deterministic_given_the_rng_state():
    a = random_genome(np.random.default_rng(7), R)
    b = random_genome(np.random.default_rng(8), R)
    for f in (lambda rng: op.mutate(a, rng, R, 0.3, 0.1), lambda rng: op.crossover(a, b, rng, R),
              lambda rng: op.graft(a, b, rng, R)):
        assert f(np.random.default_rng(9)).to_dict() == f(np.random.default_rng(9)).to_dict()


def test_clip_genome_repairs_out_of_range_values():
    g = random_genome(np.random.default_rng(0), R)
    bad = copy.deepcopy(g)
    bad.body_radius, bad.cycle, bad.tail.bend = 9.0, -1.0, math.pi
    bad.segments[0].psi_controller[0] = 3.0
    bad.segments[1].lpercent = 7
    fixed = op.clip_genome(bad, R)
    validate(fixed, R)
    assert fixed.body_radius == R.body_radius[1] and fixed.cycle == R.cycle[0]
    assert fixed.segments[0].psi_controller[0] == 1.0 and fixed.segments[1].lpercent == 1


@pytest.mark.parametrize("n", [1, 4, 12])
def test_clip_genome_fixes_the_segment_count(n):
    g = random_genome(np.random.default_rng(0), R, segments=4)
    g.segments = (g.segments * 3)[:n]
    validate(op.clip_genome(g, R), R)
