"""Stage 2's curriculum (config `stage2.curriculum`): a run trains first on a
single turn, then on two built-in paths that turn both ways, then on the paths
it was given, each phase starting from the last one's best (docs/model.md,
"Stage 2: the curriculum"). From the zero or structured start a search on the
course or on random paths is flat: almost every early controller falls off the
path at the first turn and scores alike; a single turn is learnt in a few
generations and is what the later phases build on. Plain data."""

from __future__ import annotations

from dataclasses import dataclass

# paths a search learns from the start: no curriculum before them
EASY = ("straight", "left", "right")
FIRST = ("left",)
SECOND = ("s-curve", "zigzag")
# each phase's share of the generations and its step size (x stage2.cmaes_sigma)
SHARES = (0.2, 0.2, 0.6)
SIGMAS = (1.0, 0.3, 0.2)
MIN_GENERATIONS = 10  # fewer: one phase, the given paths alone


@dataclass(frozen=True)
class Phase:
    """Generations from `start` on fly `paths` (built-in names, path files or
    one random:K spec); the search restarts there with step size `sigma` times
    stage2.cmaes_sigma from the previous phase's best."""

    paths: tuple[str, ...]
    start: int
    sigma: float

    def to_dict(self) -> dict:
        return {"paths": list(self.paths), "start": self.start, "sigma": self.sigma}

    @classmethod
    def from_dict(cls, data: dict) -> Phase:
        return cls(tuple(str(p) for p in data["paths"]), int(data["start"]),
                   float(data["sigma"]))


def phases(spec: str, generations: int, curriculum: bool) -> list[Phase]:
    """The phases of a run on `spec` (a path or random:K) for `generations`."""
    if not curriculum or spec in EASY or generations < MIN_GENERATIONS:
        return [Phase((spec,), 0, 1.0)]
    first = round(SHARES[0] * generations)
    second = first + round(SHARES[1] * generations)
    return [Phase(FIRST, 0, SIGMAS[0]), Phase(SECOND, first, SIGMAS[1]),
            Phase((spec,), second, SIGMAS[2])]


def phase_at(plan: list[Phase], generation: int) -> int:
    """The index of the phase `generation` belongs to."""
    return max(i for i, p in enumerate(plan) if p.start <= generation)
