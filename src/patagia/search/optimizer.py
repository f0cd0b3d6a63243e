"""One ask/tell interface for the optimisers over real vectors, in the style of
pycma (N. Hansen, `cma`) and evosax (R. T. Lange, "evosax: JAX-based
evolution strategies", GECCO 2023): an optimiser owns its search state and
nothing else; the caller evaluates.

    opt = VectorGA(x0, population=200, seed=3, ...)   # or CMAES(...)
    while not done:
        xs = opt.ask()                   # a list of np.ndarray
        opt.tell(xs, cost(xs))           # LOWER IS BETTER
    x, f = opt.best                      # the best told so far

Fitness is a cost: lower is better (stage 2's eq. 12). `search.ga`, which
maximises, is told the negated values by `VectorGA`.

The public `ask`/`tell` (here) do the bookkeeping every optimiser shares — the
best so far, one generation asked at a time — and call the private
`_ask`/`_tell` of each optimiser (as evosax's strategies do).

`state()` is plain JSON data; `restore(state)` puts an optimiser built with
the same settings back where the one that wrote it was, so its next `ask()`
is the one the original would have made (a checkpoint). Knows no physics."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def best_index(fitness: Sequence[float] | np.ndarray) -> int:
    """Index of the lowest fitness, the first of equals; NaN counts as the worst."""
    f = np.asarray(fitness, dtype=np.float64)
    return int(np.argmin(np.where(np.isnan(f), np.inf, f)))


def minimize(opt: Optimizer, cost: Callable[[np.ndarray], float], generations: int,
             start: float = math.inf,
             each: Callable[[int, list[float], np.ndarray, float], None] | None = None
             ) -> tuple[np.ndarray, float]:
    """`generations` generations of `opt` on `cost` (lower is better): the best
    (candidate, cost) seen, the start point (cost `start`) until a candidate
    beats it. `each(generation, costs, best candidate, best cost)` after each."""
    best_x, best_f = opt.best[0], start
    for gen in range(generations):
        xs = opt.ask()
        fs = [cost(x) for x in xs]
        opt.tell(xs, fs)
        i = best_index(fs)
        if fs[i] < best_f:
            best_x, best_f = xs[i], fs[i]
        if each is not None:
            each(gen, fs, best_x, best_f)
    return best_x, best_f


class Optimizer(ABC):
    """Base of the ask/tell optimisers. `x0` is the start point, which stands as
    the best (at +inf) until a generation is told."""

    def __init__(self, x0: np.ndarray) -> None:
        self._best_x = np.array(x0, dtype=np.float64)
        self._best_f = math.inf
        self._stale = False
        self._asked: list[np.ndarray] | None = None

    # ---------------------------------------------------------- interface
    def ask(self) -> list[np.ndarray]:
        """The candidates of the current generation (fresh copies). Asking again
        before `tell` gives the same candidates."""
        if self._asked is None:
            self._asked = [np.array(x, dtype=np.float64) for x in self._ask()]
        return [x.copy() for x in self._asked]

    def tell(self, candidates: Sequence[np.ndarray], fitness: Sequence[float]) -> None:
        """Report the fitness (lower is better) of `candidates`, normally those of
        `ask()`, and move to the next generation."""
        xs = [np.array(x, dtype=np.float64) for x in candidates]
        f = np.asarray(fitness, dtype=np.float64)
        if f.shape != (len(xs),):
            raise ValueError(f"{len(xs)} candidates but fitness of shape {f.shape}")
        if not xs:
            raise ValueError("tell: no candidates")
        i = best_index(f)
        # ties go to the later generation
        if self._stale or f[i] <= self._best_f:
            self._best_x, self._best_f = xs[i].copy(), float(f[i])
        self._stale = False
        self._asked = None
        self._tell(xs, f)

    def objective_changed(self) -> None:
        """The objective has changed (stage 2: a stricter check time), so a best
        scored under the old one may no longer stand: the best of the next
        generation told replaces it, whatever their fitness."""
        self._stale = True

    @property
    def best(self) -> tuple[np.ndarray, float]:
        """(candidate, fitness) of the best told so far (since `objective_changed`)."""
        return self._best_x.copy(), self._best_f

    def state(self) -> dict[str, Any]:
        """Everything `restore` needs, as plain JSON data."""
        return {"best_x": self._best_x.tolist(), "best_f": self._best_f,
                "best_stale": self._stale, **self._state()}

    def restore(self, state: dict[str, Any]) -> Optimizer:
        """Continue from `state()` of an optimiser with the same settings; returns self."""
        try:
            self._best_x = np.array(state["best_x"], dtype=np.float64)
            self._best_f = float(state["best_f"])
            self._stale = bool(state.get("best_stale", False))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"not an optimiser state: {e}") from None
        self._asked = None
        self._restore(state)
        return self

    # ------------------------------------------------- for each optimiser
    @abstractmethod
    def _ask(self) -> list[np.ndarray]:
        """The current generation's candidates (called once per generation)."""

    @abstractmethod
    def _tell(self, candidates: list[np.ndarray], fitness: np.ndarray) -> None:
        """Update the search state from a told generation (float64, lower is better)."""

    @abstractmethod
    def _state(self) -> dict[str, Any]:
        """This optimiser's own state, as plain JSON data."""

    @abstractmethod
    def _restore(self, state: dict[str, Any]) -> None:
        """Set the state that `_state` wrote."""
