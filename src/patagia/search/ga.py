"""The paper's generational GA (Shim & Kim, Results section), generic over the
individual: the top `elite` fraction is kept unchanged; every other child
comes from a parent pair drawn by roulette wheel and is a tournament copy of
one parent, a crossover, a graft or a random individual, then mutated.
Higher fitness is better (`vector_ga.VectorGA`, which minimises, passes the
negated values). Knows nothing of physics; every draw comes from the one
`numpy.random.Generator` passed in, so a generation is reproducible from
`rng.bit_generator.state`."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from ..model.config import GAConfig, Stage2Config

T = TypeVar("T")

KINDS = ("copy", "crossover", "graft", "random")


@dataclass(frozen=True)
class Variation(Generic[T]):
    """The operators the GA applies to individuals of type T (pure; rng passed in)."""

    random: Callable[[np.random.Generator], T]
    mutate: Callable[[T, np.random.Generator], T]
    crossover: Callable[[T, T, np.random.Generator], T]
    graft: Callable[[T, T, np.random.Generator], T]
    copy: Callable[[T], T] = copy.deepcopy


@dataclass(frozen=True)
class Breeding:
    """Proportions of one generation (DESIGN.md §2.5)."""

    elite: float = 0.2       # fraction kept unchanged
    copy: float = 0.3        # children that copy one parent (tournament) ...
    crossover: float = 0.3
    graft: float = 0.3
    random: float = 0.1
    tournament: float = 0.9  # probability that the fitter parent is copied

    @classmethod
    def from_config(cls, section: GAConfig | Stage2Config) -> Breeding:
        """The proportions of config section `ga` (stage 1) or `stage2`."""
        return cls(elite=section.elite, copy=section.copy, crossover=section.crossover,
                   graft=section.graft, random=section.random, tournament=section.tournament)

    def kind_probabilities(self) -> np.ndarray:
        p = np.array([self.copy, self.crossover, self.graft, self.random], dtype=float)
        return p / p.sum()


@dataclass
class Offspring(Generic[T]):
    """A new generation: individuals, how each was made, and its parents' indices."""

    population: list[T]
    kinds: list[str]                    # 'elite' or one of KINDS
    parents: list[tuple[int, ...]]      # indices into the previous population


# ------------------------------------------------------------- selection
def _clean(fitness: Sequence[float]) -> np.ndarray:
    """Fitness as floats; NaN counts as the worst value (−inf)."""
    f = np.asarray(fitness, dtype=float)
    return np.where(np.isnan(f), -np.inf, f)


def roulette_probabilities(fitness: Sequence[float]) -> np.ndarray:
    """Roulette-wheel probabilities, shifted by the minimum so negative fitness
    works: p_i = (f_i − min f) / Σ (f_j − min f); uniform when all are equal.
    Non-finite fitness (−inf, NaN) gets probability 0 unless all are non-finite."""
    f = _clean(fitness)
    finite = np.isfinite(f)
    if not finite.any():
        return np.full(len(f), 1.0 / len(f))
    w = np.where(finite, f - f[finite].min(), 0.0)
    total = w.sum()
    if not total > 0 or not math.isfinite(total):
        return finite / finite.sum()
    return w / total


def roulette(fitness: Sequence[float], rng: np.random.Generator, n: int) -> np.ndarray:
    """`n` indices drawn with replacement by roulette wheel."""
    p = roulette_probabilities(fitness)
    return rng.choice(len(p), size=n, p=p)


def tournament(i: int, j: int, fitness: Sequence[float], rng: np.random.Generator,
               p_fitter: float) -> int:
    """The fitter of i and j with probability `p_fitter`, else the other (ties: i)."""
    f = _clean(fitness)
    fitter, other = (i, j) if f[i] >= f[j] else (j, i)
    return fitter if rng.random() < p_fitter else other


def elite_indices(fitness: Sequence[float], n: int) -> list[int]:
    """Indices of the `n` fittest, best first; ties keep population order."""
    f = _clean(fitness)
    order = np.lexsort((np.arange(len(f)), -f))
    return [int(k) for k in order[:n]]


def n_elites(population: int, elite: float) -> int:
    return min(population, int(round(elite * population)))


# ------------------------------------------------------------- generation
def next_generation(population: Sequence[T], fitness: Sequence[float],
                    rng: np.random.Generator, variation: Variation[T],
                    breeding: Breeding, size: int | None = None) -> Offspring[T]:
    """Breed the next generation (elites first, best first, then the children)."""
    size = len(population) if size is None else size
    if len(population) != len(fitness):
        raise ValueError(f"{len(population)} individuals but {len(fitness)} fitness values")
    if not population:
        raise ValueError("empty population")
    elites = elite_indices(fitness, n_elites(size, breeding.elite))
    pop: list[T] = [variation.copy(population[k]) for k in elites]
    kinds = ["elite"] * len(elites)
    parents: list[tuple[int, ...]] = [(k,) for k in elites]
    kind_p = breeding.kind_probabilities()
    for _ in range(size - len(elites)):
        i, j = (int(x) for x in roulette(fitness, rng, 2))
        kind = KINDS[int(rng.choice(len(KINDS), p=kind_p))]
        if kind == "copy":
            k = tournament(i, j, fitness, rng, breeding.tournament)
            child, used = variation.copy(population[k]), (k,)
        elif kind == "crossover":
            child, used = variation.crossover(population[i], population[j], rng), (i, j)
        elif kind == "graft":
            child, used = variation.graft(population[i], population[j], rng), (i, j)
        else:
            child, used = variation.random(rng), ()
        pop.append(variation.mutate(child, rng))
        kinds.append(kind)
        parents.append(used)
    return Offspring(population=pop, kinds=kinds, parents=parents)


def run(variation: Variation[T], objective: Callable[[list[T]], Sequence[float]],
        rng: np.random.Generator, size: int, generations: int,
        breeding: Breeding | None = None) -> tuple[list[T], list[float], list[float]]:
    """A whole run on a plain objective (toy problems, examples): returns the
    final population, its fitness and the best fitness of every generation.
    Elites keep their fitness instead of being evaluated again."""
    breeding = breeding or Breeding()
    population = [variation.random(rng) for _ in range(size)]
    fitness = [float(x) for x in objective(population)]
    best = [max(fitness)]
    for _ in range(generations - 1):
        off = next_generation(population, fitness, rng, variation, breeding)
        n = off.kinds.count("elite")
        new = [float(x) for x in objective(off.population[n:])]
        fitness = [fitness[p[0]] for p in off.parents[:n]] + new
        population = off.population
        best.append(max(fitness))
    return population, fitness, best
