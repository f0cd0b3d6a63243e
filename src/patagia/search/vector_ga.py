"""The paper's GA on real vectors (Shim & Kim, "Evolving Flying Creatures with
Path-following Behavior": stage 2 evolves the network's weights with the
stage-1 GA), behind the ask/tell interface of `search.optimizer`.

Each generation is `search.ga.next_generation` (elites kept, roulette-wheel
parents, tournament copy / crossover / graft / random child, then mutation)
with the vector operators below: 1-4 point crossover, a graft that splices one
contiguous block of the other parent, per-weight Gaussian mutation. Every
individual is asked every generation, elites included (stage 2's objective
changes between generations). Lower fitness is better: `search.ga`, which
maximises, is given the negated values. Every draw comes from one
`numpy.random.Generator` seeded by `seed`, so a run is reproducible from
`state()`."""

from __future__ import annotations

from typing import Any

import numpy as np

from . import ga
from .optimizer import Optimizer


# ------------------------------------------------------- vector operators
def vector_variation(n: int, init_scale: float, rate: float, scale: float,
                     points: tuple[int, int]) -> ga.Variation[np.ndarray]:
    """GA operators on flat vectors of length `n` (pure; every draw from the rng
    passed in): random ~ N(0, init_scale²) per entry; mutation adds
    N(0, scale²) to each entry with probability `rate`; crossover at a number
    of cut points drawn from `points` (lo, hi)."""

    def random(rng: np.random.Generator) -> np.ndarray:
        return rng.normal(0.0, init_scale, n)

    def mutate(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        mask = rng.random(n) < rate
        return w + mask * rng.normal(0.0, scale, n)

    def crossover(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return n_point_crossover(a, b, rng, int(rng.integers(points[0], points[1] + 1)))

    def graft(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        # splice one contiguous block of b into a at the same place
        i, j = sorted(int(x) for x in rng.integers(0, n + 1, 2))
        out = a.copy()
        out[i:j] = b[i:j]
        return out

    return ga.Variation(random=random, mutate=mutate, crossover=crossover, graft=graft,
                        copy=np.copy)


def n_point_crossover(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
                      k: int) -> np.ndarray:
    """Child alternating between a and b at k distinct cut points."""
    n = len(a)
    k = max(1, min(k, n - 1)) if n > 1 else 0
    cuts = np.sort(rng.choice(np.arange(1, n), size=k, replace=False)) if k else np.array([])
    take_b = np.zeros(n, dtype=bool)
    for c in cuts:
        take_b[int(c):] = ~take_b[int(c):]
    return np.where(take_b, b, a)


# -------------------------------------------------------------- optimiser
class VectorGA(Optimizer):
    """The GA over vectors of len(x0). The first generation is `x0` itself and
    `population - 1` random vectors around it (x0 + the random operator)."""

    def __init__(self, x0: np.ndarray, population: int, seed: int, breeding: ga.Breeding,
                 init_scale: float, mutation_rate: float, mutation_scale: float,
                 crossover_points: tuple[int, int]) -> None:
        super().__init__(x0)
        if population < 1:
            raise ValueError(f"population = {population}: expected at least 1")
        x0 = np.array(x0, dtype=np.float64)
        self.size, self.breeding = population, breeding
        self.variation = vector_variation(x0.size, init_scale, mutation_rate, mutation_scale,
                                          crossover_points)
        self.rng = np.random.default_rng(seed)
        self.population = [x0.copy()] + [x0 + self.variation.random(self.rng)
                                         for _ in range(population - 1)]

    def _ask(self) -> list[np.ndarray]:
        return self.population

    def _tell(self, candidates: list[np.ndarray], fitness: np.ndarray) -> None:
        if len(candidates) != self.size:
            raise ValueError(f"{len(candidates)} candidates told, population is {self.size}")
        off = ga.next_generation(candidates, list(-fitness), self.rng, self.variation,
                                 self.breeding)
        self.population = off.population

    def _state(self) -> dict[str, Any]:
        return {"population": [x.tolist() for x in self.population],
                "rng": self.rng.bit_generator.state}

    def _restore(self, state: dict[str, Any]) -> None:
        population = [np.array(x, dtype=np.float64) for x in state["population"]]
        if len(population) != self.size or any(x.shape != self.population[0].shape
                                               for x in population):
            raise ValueError(f"the state has {len(population)} vectors, expected {self.size} "
                             f"of length {self.population[0].size}")
        self.population = population
        self.rng.bit_generator.state = state["rng"]
