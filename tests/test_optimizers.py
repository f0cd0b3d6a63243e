"""The optimisers behind one ask/tell interface (search/optimizer.py): the
shared bookkeeping of the best (lower is better), the paper's GA on vectors
(its operators, its generations as `ga.next_generation` breeds them, a
sphere) and CMA-ES (pycma's samples, a sphere, the diagonal variant), and for
both a state round trip: restored from `state()`, an optimiser asks what the
original would have asked."""

from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from patagia.search import ga
from patagia.search.cmaes import CMAES, DIAGONAL_ABOVE
from patagia.search.optimizer import Optimizer, best_index
from patagia.search.vector_ga import VectorGA, n_point_crossover, vector_variation


def sphere(xs: list[np.ndarray], centre: np.ndarray) -> list[float]:
    return [float(np.sum((x - centre) ** 2)) for x in xs]


def json_round_trip(state: dict) -> dict:
    return json.loads(json.dumps(state, allow_nan=False))


# ------------------------------------------------------------- the interface
class Scripted(Optimizer):
    """Asks the given generations in turn; records what it was told."""

    def __init__(self, x0, generations):
        super().__init__(x0)
        self.generations, self.told = [list(g) for g in generations], []

    def _ask(self):
        return self.generations[len(self.told)]

    def _tell(self, candidates, fitness):
        self.told.append((candidates, fitness))

    def _state(self):
        return {"told": len(self.told)}

    def _restore(self, state):
        self.told = [None] * state["told"]


def test_best_index_is_the_first_lowest_and_nan_is_worst():
    assert best_index([3.0, 1.0, 2.0, 1.0]) == 1
    assert best_index([float("nan"), 5.0, -1.0]) == 2
    assert best_index([float("nan"), 5.0]) == 1
    assert best_index([-math.inf, 0.0]) == 0


def test_best_is_the_lowest_told_ties_go_to_the_later_generation():
    a, b, c, d = (np.full(2, v) for v in (1.0, 2.0, 3.0, 4.0))
    opt = Scripted(np.zeros(2), [[a, b], [c, d], [a, b]])
    x, f = opt.best
    assert np.array_equal(x, np.zeros(2)) and f == math.inf  # the start stands until a tell
    opt.tell(opt.ask(), [5.0, 2.0])
    assert np.array_equal(opt.best[0], b) and opt.best[1] == 2.0
    opt.tell(opt.ask(), [2.0, 7.0])  # a tie: the later generation's candidate
    assert np.array_equal(opt.best[0], c) and opt.best[1] == 2.0
    opt.tell(opt.ask(), [float("nan"), 9.0])
    assert np.array_equal(opt.best[0], c) and opt.best[1] == 2.0


def test_objective_changed_lets_the_next_generations_best_replace_a_better_old_one():
    a, b, c = (np.full(3, v) for v in (1.0, 2.0, 3.0))
    opt = Scripted(np.zeros(3), [[a], [b], [c]])
    opt.tell(opt.ask(), [1.0])
    opt.objective_changed()
    opt.tell(opt.ask(), [50.0])  # worse, but scored under the new objective
    assert np.array_equal(opt.best[0], b) and opt.best[1] == 50.0
    opt.tell(opt.ask(), [60.0])  # and from then on, only better ones replace it
    assert np.array_equal(opt.best[0], b)


def test_ask_repeats_until_tell_and_hands_out_copies():
    a = np.array([1.0, 2.0])
    opt = Scripted(np.zeros(2), [[a], [a + 1]])
    first = opt.ask()
    first[0][0] = 99.0  # the caller's copy
    assert np.array_equal(opt.ask()[0], a)
    opt.tell(opt.ask(), [0.0])
    assert np.array_equal(opt.ask()[0], a + 1)


def test_tell_refuses_fitness_that_does_not_match_the_candidates():
    opt = Scripted(np.zeros(1), [[np.zeros(1), np.ones(1)]])
    with pytest.raises(ValueError, match="2 candidates"):
        opt.tell(opt.ask(), [1.0])
    with pytest.raises(ValueError, match="no candidates"):
        opt.tell([], [])


def test_state_carries_the_best_as_json():
    opt = Scripted(np.zeros(2), [[np.ones(2)], [np.ones(2)]])
    opt.tell(opt.ask(), [4.0])
    opt.objective_changed()
    back = Scripted(np.zeros(2), opt.generations).restore(json_round_trip(opt.state()))
    assert np.array_equal(back.best[0], np.ones(2)) and back.best[1] == 4.0
    back.tell(back.ask(), [8.0])  # the objective change travelled with the state
    assert back.best[1] == 8.0
    with pytest.raises(ValueError, match="not an optimiser state"):
        Scripted(np.zeros(2), []).restore({"told": 0})


# ----------------------------------------------------- the GA's operators
@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 60), k=st.integers(0, 80), seed=st.integers(0, 2**32 - 1))
def test_n_point_crossover_takes_genes_from_parents_at_k_cuts(n, k, seed):
    a, b = np.zeros(n), np.ones(n)
    child = n_point_crossover(a, b, np.random.default_rng(seed), k)
    assert child.shape == (n,)
    assert np.all((child == 0) | (child == 1))
    assert child[0] == 0.0  # starts with the first parent
    switches = int(np.count_nonzero(np.diff(child)))
    assert switches == (max(1, min(k, n - 1)) if n > 1 else 0)
    # same positions for any parent values
    rng_a, rng_b = np.random.default_rng(seed), np.random.default_rng(seed)
    x, y = np.arange(n) * 1.0, -np.arange(n) - 1.0
    c1 = n_point_crossover(x, y, rng_a, k)
    mask = n_point_crossover(a, b, rng_b, k).astype(bool)
    assert np.array_equal(c1, np.where(mask, y, x))


def test_vector_variation_keeps_length_and_is_seeded():
    n = 50
    v = vector_variation(n, init_scale=0.1, rate=0.2, scale=0.5, points=(1, 4))
    rng = np.random.default_rng(0)
    a, b = v.random(rng), v.random(rng)
    assert a.shape == b.shape == (n,) and 0.05 < a.std() < 0.2
    for op in (v.crossover, v.graft):
        for _ in range(20):
            c = op(a, b, rng)
            assert c.shape == (n,)
            assert np.all((c == a) | (c == b))
    # graft: one contiguous block of b
    for _ in range(20):
        idx = np.flatnonzero(v.graft(a, b, rng) != a)
        assert len(idx) == 0 or np.array_equal(idx, np.arange(idx[0], idx[-1] + 1))
    # crossover: 1-4 cut points
    for _ in range(50):
        switches = np.count_nonzero(np.diff(v.crossover(np.zeros(n), np.ones(n), rng)))
        assert 1 <= switches <= 4
    m = v.mutate(a, rng)
    assert m.shape == (n,) and 0 < np.count_nonzero(m != a) < n
    assert np.array_equal(vector_variation(n, 0.1, 0.0, 0.5, (1, 4)).mutate(a, rng), a)
    assert np.array_equal(v.random(np.random.default_rng(5)), v.random(np.random.default_rng(5)))
    cp = v.copy(a)
    cp[0] += 1
    assert cp[0] != a[0]


# ------------------------------------------------------------- the GA
GA_SETTINGS = dict(breeding=ga.Breeding(), init_scale=1.0, mutation_rate=0.5,
                   mutation_scale=0.1, crossover_points=(1, 2))


def _ga(x0, population=12, seed=3, **kw):
    return VectorGA(np.asarray(x0, dtype=np.float64), population, seed, **(GA_SETTINGS | kw))


def test_ga_starts_from_x0_and_random_vectors_around_it():
    x0 = np.array([1.0, -2.0, 0.5])
    pop = _ga(x0, population=5, seed=7).ask()
    rng = np.random.default_rng(7)
    want = [x0] + [x0 + rng.normal(0.0, 1.0, 3) for _ in range(4)]
    assert len(pop) == 5
    for got, w in zip(pop, want, strict=True):
        np.testing.assert_array_equal(got, w)


def test_ga_tell_breeds_the_next_generation_of_the_negated_fitness():
    """tell is ga.next_generation on -fitness with the optimiser's own rng: the
    paper's GA maximises, the interface minimises."""
    x0 = np.zeros(4)
    opt = _ga(x0, population=10, seed=11)
    xs = opt.ask()
    f = sphere(xs, np.ones(4))
    rng = np.random.default_rng(11)
    v = vector_variation(4, 1.0, 0.5, 0.1, (1, 2))
    [v.random(rng) for _ in range(9)]  # the start's draws
    want = ga.next_generation(xs, [-x for x in f], rng, v, ga.Breeding()).population
    opt.tell(xs, f)
    got = opt.ask()
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    # the two elites come first, best (lowest) first
    order = np.argsort(f)
    np.testing.assert_array_equal(got[0], xs[order[0]])
    np.testing.assert_array_equal(got[1], xs[order[1]])


def test_ga_minimises_a_sphere_and_never_loses_its_best():
    centre = np.array([1.5, -2.0, 0.5, 3.0])
    opt = _ga(np.zeros(4), population=40, seed=8)
    bests = []
    for _ in range(60):
        xs = opt.ask()
        opt.tell(xs, sphere(xs, centre))
        bests.append(opt.best[1])
    assert bests[0] > 1.0  # the start is far from the optimum ...
    assert all(b1 <= b0 for b0, b1 in zip(bests, bests[1:], strict=False))
    assert bests[-1] < 0.01  # ... and the GA gets within 0.1 of it
    assert sphere([opt.best[0]], centre)[0] == bests[-1]


def test_ga_state_round_trip_asks_what_the_original_asks():
    centre = np.array([0.3, -0.7, 1.1])
    a = _ga(np.zeros(3), population=8, seed=5)
    for _ in range(3):
        xs = a.ask()
        a.tell(xs, sphere(xs, centre))
    b = _ga(np.zeros(3), population=8, seed=99).restore(json_round_trip(a.state()))
    for _ in range(4):  # the same generations from here on, the same best
        xa, xb = a.ask(), b.ask()
        for p, q in zip(xa, xb, strict=True):
            np.testing.assert_array_equal(p, q)
        a.tell(xa, sphere(xa, centre))
        b.tell(xb, sphere(xb, centre))
        np.testing.assert_array_equal(a.best[0], b.best[0])
        assert a.best[1] == b.best[1]


def test_ga_refuses_a_state_or_a_tell_of_another_population_size():
    a = _ga(np.zeros(3), population=8)
    with pytest.raises(ValueError, match="expected 6"):
        _ga(np.zeros(3), population=6).restore(a.state())
    with pytest.raises(ValueError, match="population is 8"):
        a.tell(a.ask()[:7], [0.0] * 7)


# ---------------------------------------------------------------- CMA-ES
needs_cma = pytest.mark.skipif(importlib.util.find_spec("cma") is None,
                               reason="the cmaes extra is not installed")


def _reference_asks(x0, sigma, popsize, seed, fitness_of, generations, diagonal):
    """pycma driven directly, as the stage-2 driver did before the interface."""
    import cma

    es = cma.CMAEvolutionStrategy(x0, sigma, {"popsize": popsize, "seed": seed + 1,
                                              "verbose": -9, "verb_log": 0, "verb_disp": 0,
                                              "CMA_diagonal": diagonal})
    asks = []
    for _ in range(generations):
        xs = es.ask()
        asks.append(np.array(xs))
        es.tell(xs, fitness_of(xs))
    return asks


@needs_cma
@pytest.mark.parametrize("n", [6, DIAGONAL_ABOVE + 1])
def test_cmaes_asks_what_pycma_samples_full_and_diagonal(n):
    """Above DIAGONAL_ABOVE dimensions the covariance is diagonal: the samples
    are pycma's with CMA_diagonal on, generation after generation."""
    centre = np.linspace(-1.0, 1.0, n)
    x0 = np.zeros(n)

    def fitness_of(xs):
        return sphere(xs, centre)

    opt = CMAES(x0, 0.5, 8, seed=2)
    assert opt.diagonal == (n > DIAGONAL_ABOVE)
    ours = []
    for _ in range(6):  # past pycma's 4th iteration, where TPA's check draws too
        xs = opt.ask()
        ours.append(np.array(xs))
        opt.tell(xs, fitness_of(xs))
    ref = _reference_asks(x0, 0.5, 8, 2, fitness_of, 6, n > DIAGONAL_ABOVE)
    for a, b in zip(ours, ref, strict=True):
        np.testing.assert_array_equal(a, b)


@needs_cma
def test_cmaes_starts_at_x0_and_minimises_a_sphere():
    centre = np.array([2.0, -1.0, 0.5, 1.5, -0.5])
    x0 = np.full(5, 3.0)
    opt = CMAES(x0, 1.0, 10, seed=0)
    np.testing.assert_array_equal(opt.mean, x0)
    for _ in range(150):
        xs = opt.ask()
        opt.tell(xs, sphere(xs, centre))
    assert opt.best[1] < 1e-8
    np.testing.assert_allclose(opt.mean, centre, atol=1e-3)


@needs_cma
def test_cmaes_state_round_trip_asks_what_the_original_would_have_asked():
    """Restoring replays the told generations; pycma samples from numpy's
    global random state, so the original asks before the copy is built."""
    centre = np.array([0.5, -0.5, 1.0])
    a = CMAES(np.zeros(3), 0.3, 6, seed=4)
    for _ in range(5):
        xs = a.ask()
        a.tell(xs, sphere(xs, centre))
    want = a.ask()
    state = json_round_trip(a.state())
    b = CMAES(np.zeros(3), 0.3, 6, seed=4).restore(state)
    for p, q in zip(b.ask(), want, strict=True):
        np.testing.assert_array_equal(p, q)
    np.testing.assert_array_equal(b.best[0], a.best[0])
    assert b.best[1] == a.best[1]
    np.testing.assert_array_equal(b.mean, a.mean)


def test_minimize_keeps_the_best_seen_and_the_start_until_beaten():
    """search.optimizer.minimize (the experiments' CMA-ES loop): the best
    (candidate, cost) over every generation, the start point while nothing
    beats its cost, and `each` once a generation."""
    from patagia.search.cmaes import CMAES
    from patagia.search.optimizer import minimize

    def cost(x):
        return float(np.sum((x - 0.3) ** 2))

    x0 = np.zeros(3)
    seen = []
    best_x, best_f = minimize(CMAES(x0, 0.2, 8, 0), cost, 30, cost(x0),
                              lambda g, fs, bx, bf: seen.append((g, min(fs), bf)))
    assert [g for g, _, _ in seen] == list(range(30))
    assert best_f == min(min(f for _, f, _ in seen), cost(x0)) == cost(best_x) < 1e-3
    assert all(b1 >= b2 for (_, _, b1), (_, _, b2) in zip(seen, seen[1:], strict=False))
    x, f = minimize(CMAES(x0, 0.2, 8, 0), cost, 3, start=-1.0)  # nothing beats the start
    np.testing.assert_array_equal(x, x0)
    assert f == -1.0
