"""CMA-ES (N. Hansen and A. Ostermeier, "Completely derandomized
self-adaptation in evolution strategies", Evolutionary Computation 9(2),
2001; N. Hansen, "The CMA Evolution Strategy: A Tutorial", arXiv:1604.00772)
through the `cma` package (pycma, a dependency of patagia), behind the
ask/tell interface of `search.optimizer`. Lower fitness is better, as in pycma.

Above DIAGONAL_ABOVE dimensions it adapts only a diagonal covariance
(separable CMA-ES: R. Ros and N. Hansen, "A simple modification in CMA-ES
achieving linear time and space complexity", PPSN X, 2008; pycma's
`CMA_diagonal`): a full one over thousands of weights costs GBs and seconds
per generation.

State without pickle: pycma's sampling is seeded, so `restore` rebuilds the
strategy and replays every told generation (`ask`, then `tell` of the logged
fitness), which repeats its samples exactly. pycma draws from numpy's global
random state (`numpy.random.seed` at construction): run one CMAES at a time
in a process, and draw nothing from `numpy.random`'s global functions between
its asks. Its linear algebra goes through the BLAS, so a run is reproducible
on one machine, not across CPU kinds (docs/model.md, Reproducibility)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from .optimizer import Optimizer

DIAGONAL_ABOVE = 500  # dimensions: above this only a diagonal covariance is adapted


class CMAES(Optimizer):
    """CMA-ES from mean `x0` with step size `sigma`, `population` samples per
    generation, sampling seeded by `seed` (any int ≥ 0)."""

    def __init__(self, x0: np.ndarray, sigma: float, population: int, seed: int) -> None:
        super().__init__(x0)
        try:
            import cma
        except ImportError:
            raise InputError("CMA-ES needs the cma package: pip install cma") \
                from None
        self._cma = cma
        self.x0 = np.array(x0, dtype=np.float64)
        self.sigma, self.size, self.seed = sigma, population, seed
        self.diagonal = self.x0.size > DIAGONAL_ABOVE
        self._es = self._new()
        self._log: list[list[float]] = []

    def _new(self):
        opts = {"popsize": self.size,
                # pycma reads seed 0 as "seed from the clock"
                "seed": self.seed + 1,
                "verbose": -9, "verb_log": 0, "verb_disp": 0,
                "CMA_diagonal": self.diagonal}
        return self._cma.CMAEvolutionStrategy(self.x0, self.sigma, opts)

    @property
    def mean(self) -> np.ndarray:
        """The distribution's current mean."""
        return np.array(self._es.mean, dtype=np.float64)

    def _ask(self) -> list[np.ndarray]:
        return [np.asarray(x, dtype=np.float64) for x in self._es.ask()]

    def _tell(self, candidates: list[np.ndarray], fitness: np.ndarray) -> None:
        if len(candidates) != self.size:
            raise ValueError(f"{len(candidates)} candidates told, population is {self.size}")
        self._es.tell(candidates, list(fitness))
        self._log.append([float(f) for f in fitness])

    def _state(self) -> dict[str, Any]:
        return {"fitness_log": [list(f) for f in self._log]}

    def _restore(self, state: dict[str, Any]) -> None:
        log = [[float(x) for x in f] for f in state["fitness_log"]]
        self._es = self._new()
        for f in log:  # replay: the seeded sampling repeats every ask
            self._es.tell(self._es.ask(), f)
        self._log = log
