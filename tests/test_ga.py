"""The generic GA: selection rules with exact expectations on tiny arrays,
breeding proportions, elitism, checkpointable determinism, and convergence
on a toy objective with a known optimum."""

from __future__ import annotations

import json

import numpy as np
import pytest

from patagia.model.config import GAConfig
from patagia.search import ga


def test_roulette_probabilities_shift_by_the_minimum():
    np.testing.assert_allclose(ga.roulette_probabilities([1.0, 2.0, 4.0]), [0, 1 / 4, 3 / 4])
    np.testing.assert_allclose(ga.roulette_probabilities([-3.0, -1.0, 0.0]), [0, 2 / 5, 3 / 5])
    np.testing.assert_allclose(ga.roulette_probabilities([5.0, 5.0]), [0.5, 0.5])
    np.testing.assert_allclose(ga.roulette_probabilities([1.0, float("nan"), 3.0]), [0, 0, 1])


def test_roulette_draws_follow_the_probabilities():
    rng = np.random.default_rng(0)
    draws = ga.roulette([-2.0, 0.0, 2.0, 6.0], rng, 80_000)  # p = 0, 2/14, 4/14, 8/14
    freq = np.bincount(draws, minlength=4) / len(draws)
    np.testing.assert_allclose(freq, [0, 1 / 7, 2 / 7, 4 / 7], atol=0.006)


def test_tournament_copies_the_fitter_with_probability_p():
    rng = np.random.default_rng(1)
    f = [3.0, -1.0]
    picks = [ga.tournament(1, 0, f, rng, 0.9) for _ in range(40_000)]
    assert abs(picks.count(0) / len(picks) - 0.9) < 0.006
    assert ga.tournament(0, 1, f, np.random.default_rng(2), 1.0) == 0
    assert ga.tournament(1, 0, f, np.random.default_rng(2), 1.0) == 0


def test_elite_indices_are_the_fittest_best_first_with_ties_in_order():
    assert ga.elite_indices([0.5, 3.0, -1.0, 3.0, 2.0], 3) == [1, 3, 4]
    assert ga.elite_indices([1.0, float("nan"), 0.0], 2) == [0, 2]
    assert ga.n_elites(200, 0.2) == 40 and ga.n_elites(12, 0.2) == 2


# ----------------------------------------------------- a toy individual: floats
def _toy(dim: int = 4, lo: float = -5.0, hi: float = 5.0, sigma: float = 0.3) -> ga.Variation:
    def random(rng):
        return rng.uniform(lo, hi, dim)

    def mutate(x, rng):
        return np.clip(x + rng.normal(0, sigma, dim) * (rng.random(dim) < 0.5), lo, hi)

    def crossover(a, b, rng):
        k = int(rng.integers(1, dim))
        return np.concatenate([a[:k], b[k:]])

    def graft(a, b, rng):
        i, j = sorted(rng.choice(dim + 1, 2, replace=False))
        out = a.copy()
        out[i:j] = b[i:j]
        return out

    return ga.Variation(random=random, mutate=mutate, crossover=crossover, graft=graft,
                        copy=np.copy)


def _sphere(target: np.ndarray):
    def f(pop):
        return [-float(np.sum((x - target) ** 2)) for x in pop]
    return f


def test_breeding_kinds_follow_30_30_30_10():
    rng = np.random.default_rng(3)
    var = _toy()
    pop = [var.random(rng) for _ in range(100)]
    fit = _sphere(np.zeros(4))(pop)
    counts = dict.fromkeys(ga.KINDS, 0)
    for _ in range(50):
        off = ga.next_generation(pop, fit, rng, var, ga.Breeding())
        assert off.kinds[:20] == ["elite"] * 20
        for k in off.kinds[20:]:
            counts[k] += 1
    n = sum(counts.values())  # 4000 children; binomial sd of a 30% share is 0.7%
    assert n == 4000
    for kind, p in zip(ga.KINDS, (0.3, 0.3, 0.3, 0.1), strict=True):
        assert abs(counts[kind] / n - p) < 0.03, (kind, counts[kind] / n)


def test_breeding_proportions_come_from_config():
    b = ga.Breeding.from_config(GAConfig(copy=0.0, crossover=0.5, graft=0.0, random=0.5,
                                         elite=0.1))
    var = _toy()
    rng = np.random.default_rng(4)
    pop = [var.random(rng) for _ in range(50)]
    off = ga.next_generation(pop, _sphere(np.zeros(4))(pop), rng, var, b)
    assert off.kinds.count("elite") == 5
    assert set(off.kinds[5:]) <= {"crossover", "random"}
    assert {"crossover", "random"} <= set(off.kinds[5:])


def test_elites_survive_unchanged_and_best_first():
    rng = np.random.default_rng(5)
    var = _toy()
    pop = [var.random(rng) for _ in range(10)]
    fit = [float(k) for k in (3, 9, 1, 7, 5, 0, 8, 2, 6, 4)]
    off = ga.next_generation(pop, fit, rng, var, ga.Breeding())
    assert off.parents[:2] == [(1,), (6,)]
    np.testing.assert_array_equal(off.population[0], pop[1])
    np.testing.assert_array_equal(off.population[1], pop[6])
    assert off.population[0] is not pop[1]  # a copy: later changes cannot touch the parent


def test_children_are_mutated_and_copies_come_from_a_parent():
    rng = np.random.default_rng(6)
    var = _toy()
    pop = [var.random(rng) for _ in range(20)]
    fit = list(range(20))
    off = ga.next_generation(pop, fit, rng, var, ga.Breeding())
    for kind, parents in zip(off.kinds, off.parents, strict=True):
        if kind == "copy":
            assert len(parents) == 1
        elif kind in ("crossover", "graft"):
            assert len(parents) == 2 and 0 not in parents  # the worst has roulette weight 0


def test_a_generation_is_reproducible_from_the_json_rng_state():
    var = _toy()
    rng = np.random.default_rng(7)
    pop = [var.random(rng) for _ in range(30)]
    fit = _sphere(np.ones(4))(pop)
    saved = json.loads(json.dumps(rng.bit_generator.state))
    a = ga.next_generation(pop, fit, rng, var, ga.Breeding())
    rng2 = np.random.default_rng(123)
    rng2.bit_generator.state = saved
    b = ga.next_generation(pop, fit, rng2, var, ga.Breeding())
    assert a.kinds == b.kinds and a.parents == b.parents
    for x, y in zip(a.population, b.population, strict=True):
        np.testing.assert_array_equal(x, y)


def test_ga_converges_on_a_toy_objective_with_known_optimum():
    target = np.array([1.5, -2.0, 0.5, 3.0])
    _, fitness, best = ga.run(_toy(), _sphere(target), np.random.default_rng(8), size=60,
                              generations=60)
    assert all(b2 >= b1 for b1, b2 in zip(best, best[1:], strict=False))  # elitism
    assert best[0] < -1.0  # the random start is far from the optimum ...
    assert best[-1] > -0.01  # ... and the GA gets within 0.1 of it (optimum 0)


def test_ga_handles_all_negative_and_equal_fitness():
    var = _toy()
    rng = np.random.default_rng(9)
    pop = [var.random(rng) for _ in range(12)]
    for fit in ([-5.0] * 12, [-1e9 - k for k in range(12)]):
        off = ga.next_generation(pop, fit, rng, var, ga.Breeding())
        assert len(off.population) == 12


def test_mismatched_fitness_is_refused():
    with pytest.raises(ValueError, match="fitness"):
        ga.next_generation([np.zeros(2)], [1.0, 2.0], np.random.default_rng(0), _toy(2),
                           ga.Breeding())
