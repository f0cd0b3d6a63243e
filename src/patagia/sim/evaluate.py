"""Evaluators: fly a list of flights and return one Result each, in order.

One interface (`Evaluator`) for both stages. A `Flight` is a creature's
genome flown by its gait alone (stage 1) or, with a brain's weights, on a path
(stage 2); one call flies its flights under one config and one set of episode
settings (steps, stage 1's cull threshold, stage 2's check time, recording).
Plain data in and out, so that another evaluator (`ray_backend.RayEvaluator`,
a cluster) can stand in for the local thread pool (`LocalEvaluator`). What a
Result is worth is the stage's business: stage 1 scores each one
(`stages.stage1.score`); stage 2 asks through `PathEvaluator`, which takes
the mean over the paths and the worst group (`Evaluation`)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..model.brain import Layout
from ..model.config import Config
from ..model.genome import Genome
from ..model.paths import FlightPath

if TYPE_CHECKING:
    from .develop import Creature
    from .episode import Result


@dataclass(frozen=True, eq=False)
class Flight:
    """One flight: the creature of `genome`, with a stage-2 brain (`weights`, of
    the layout `Layout.for_genome(genome, cfg.stage2.hidden_ratio)`) that
    follows `path`, or without (both or neither)."""

    genome: Genome
    weights: np.ndarray | None = None
    path: FlightPath | None = None

    def __post_init__(self) -> None:
        if (self.weights is None) != (self.path is None):
            raise ValueError("a brain follows a path: give a flight both weights and a path, "
                             "or neither")


class Evaluator(Protocol):
    """Anything that flies Flights into Results, in order, deterministically."""

    def evaluate(self, cfg: Config, flights: list[Flight], *, steps: int | None = None,
                 cull_threshold: float | None = None, check_time: float = 0.0,
                 record: bool = False) -> list[Result]:
        """The Result (`patagia.sim.episode.Result`) of each flight under `cfg`:
        `steps` control steps (None: `fitness.steps`); `cull_threshold` (or
        None) ends a flight at the cull step when its fitness is below it; a
        brain's heading is checked while t <= `check_time` (eq. 14); `record`
        keeps each flight's recording. Flights with and without brains do not
        mix in one call."""
        ...


class LocalEvaluator:
    """Develops each creature here, once per call however many flights it has,
    and flies the batch on `workers` C++ threads; the results do not depend on
    `workers`. With `keep`, the creatures of the last call are kept for the
    next one (a Ray worker flying a stage-2 creature task after task)."""

    def __init__(self, workers: int = 1, keep: bool = False) -> None:
        if workers < 1:
            raise ValueError(f"workers = {workers}: expected at least 1")
        self.workers, self.keep = workers, keep
        self._developed: tuple[str, dict[str, Creature]] = ("", {})

    def evaluate(self, cfg: Config, flights: list[Flight], *, steps: int | None = None,
                 cull_threshold: float | None = None, check_time: float = 0.0,
                 record: bool = False) -> list[Result]:
        return self._fly(cfg, self._develop(cfg, flights), steps, cull_threshold, check_time,
                         record)

    def evaluate_parts(self, cfg: Config, parts: list[list[Flight]], *,
                       steps: int | None = None, cull_threshold: float | None = None,
                       check_time: float = 0.0, record: bool = False
                       ) -> Iterator[list[Result]]:
        """`evaluate` of each part in turn, pipelined: while the C++ threads fly one
        part, this thread develops the next and the caller scores the one before
        (developing is Python, so it would otherwise leave the flight threads idle).
        Each part's results are those `evaluate` gives it."""
        with ThreadPoolExecutor(max_workers=1) as pool:
            flying = None
            for part in parts:
                developed = self._develop(cfg, part)
                done = flying.result() if flying is not None else None
                flying = pool.submit(self._fly, cfg, developed, steps, cull_threshold,
                                     check_time, record)
                if done is not None:
                    yield done
            if flying is not None:
                yield flying.result()

    def _develop(self, cfg: Config, flights: list[Flight]
                 ) -> tuple[list[Flight], list, dict[int, str]]:
        """(flights, the creature of each flight that developed, {index: error} of
        those whose genome MuJoCo refused)."""
        if len({f.weights is None for f in flights}) > 1:
            raise ValueError("flights with and without brains in one call")
        config_key = json.dumps(cfg.to_dict(), sort_keys=True) if self.keep else ""
        known = self._developed[1] if self.keep and self._developed[0] == config_key else {}
        kept: dict[str, Creature | str] = {}  # genome JSON -> creature or error
        keys: dict[int, str] = {}             # id(genome) -> its JSON, within this call
        creatures, failed = [], {}
        for k, f in enumerate(flights):
            if id(f.genome) not in keys:
                keys[id(f.genome)] = f.genome.to_json()
            key = keys[id(f.genome)]
            if key not in kept:
                kept[key] = known[key] if key in known else _develop(f.genome, cfg)
            if isinstance(kept[key], str):
                failed[k] = kept[key]
            else:
                creatures.append(kept[key])
        if self.keep:
            self._developed = (config_key, {k: c for k, c in kept.items()
                                            if not isinstance(c, str)})
        return flights, creatures, failed

    def _fly(self, cfg: Config, developed: tuple[list[Flight], list, dict[int, str]],
             steps: int | None, cull_threshold: float | None, check_time: float,
             record: bool) -> list[Result]:
        from .episode import Result, core_brain, core_path, episode_settings, fly

        flights, creatures, failed = developed
        brained = bool(flights) and flights[0].weights is not None
        settings = episode_settings(cfg, steps=steps, record=record,
                                    cull_threshold=cull_threshold)
        settings.check_time = check_time
        brains, paths = [], []
        if brained:
            core_paths: dict[int, object] = {}  # one C++ path per FlightPath object
            for k, f in enumerate(flights):
                if k in failed:
                    continue
                layout = Layout.for_genome(f.genome, cfg.stage2.hidden_ratio)
                brains.append(core_brain(layout, f.weights))
                if id(f.path) not in core_paths:
                    core_paths[id(f.path)] = core_path(f.path, cfg)
                paths.append(core_paths[id(f.path)])
        # a creature MuJoCo refused is a blow-up, in stage 2 too (eq. 13)
        blowup = {"group": "blowup", "path_fitness": cfg.stage2.penalty_blowup} if brained \
            else {}
        flown = iter(fly(creatures, settings, self.workers, brains, paths) if creatures else [])
        out = []
        for k in range(len(flights)):
            if k in failed:
                out.append(Result(fitness=0.0, time_aloft=0.0, end_reason="blowup",
                                  distance_forward=0.0, mean_speed=0.0, mean_sink_rate=0.0,
                                  mean_power_per_kg=0.0,
                                  final_position=[0.0, 0.0, cfg.sim.altitude], steps=0,
                                  error=failed[k], **blowup))
            else:
                out.append(next(flown))
        return out


def _develop(genome: Genome, cfg: Config) -> Creature | str:
    """The creature of `genome`, or why MuJoCo refused it."""
    from .develop import develop

    try:
        return develop(genome, cfg)
    except Exception as e:  # noqa: BLE001 - a genome MuJoCo refuses is a blow-up, not a crash
        return f"development failed: {type(e).__name__}: {e}"


# ----------------------------------------------------------------- stage 2
@dataclass
class Evaluation:
    """Stage 2's figures of P candidates, each flown on the same paths."""

    fitness: np.ndarray      # (P,) mean path fitness over the paths, lower is better
    groups: list[str]        # worst group over the paths
    completion: np.ndarray
    mean_distance: np.ndarray

    @staticmethod
    def of_results(results: list[Result], n_paths: int) -> Evaluation:
        """The figures of candidates flown on `n_paths` paths each, the results of
        one candidate next to each other: the mean path fitness, completion and
        mean distance over its paths, and its worst group."""
        if n_paths < 1 or len(results) % n_paths:
            raise ValueError(f"{len(results)} results are not {n_paths} per candidate")
        fit, groups, comp, dist = [], [], [], []
        for i in range(len(results) // n_paths):
            rs = results[i * n_paths:(i + 1) * n_paths]
            fit.append(float(np.mean([r.path_fitness for r in rs])))
            groups.append(max((r.group for r in rs), key=_GROUP_RANK.__getitem__))
            comp.append(float(np.mean([r.completion for r in rs])))
            dist.append(float(np.mean([r.mean_path_distance for r in rs])))
        return Evaluation(np.array(fit), groups, np.array(comp), np.array(dist))

    @staticmethod
    def mean(evaluations: list[Evaluation]) -> Evaluation:
        """The same candidates under several conditions: the mean of each figure
        and the worst group, as `of_results` combines paths."""
        groups = [max(gs, key=_GROUP_RANK.__getitem__)
                  for gs in zip(*(e.groups for e in evaluations), strict=True)]
        return Evaluation(np.mean([e.fitness for e in evaluations], axis=0), groups,
                          np.mean([e.completion for e in evaluations], axis=0),
                          np.mean([e.mean_distance for e in evaluations], axis=0))


_GROUP_RANK = {"survivor": 0, "heading_failure": 1, "blowup": 2}


class PathEvaluator:
    """Stage 2's use of an evaluator: weight vectors of one creature, each flown
    on every path, scored as an `Evaluation`. `evaluator` (default: local
    threads, `workers` of them) is any `Evaluator`, e.g. a RayEvaluator."""

    def __init__(self, cfg: Config, genome: Genome, workers: int = 1,
                 evaluator: Evaluator | None = None) -> None:
        self.cfg, self.genome = cfg, genome
        self.evaluator = evaluator if evaluator is not None else LocalEvaluator(workers)
        self.layout = Layout.for_genome(genome, cfg.stage2.hidden_ratio)

    def evaluate(self, weights: list[np.ndarray], paths: list[FlightPath], check_time: float,
                 steps: int | None = None, record: bool = False
                 ) -> tuple[Evaluation, list[Result]]:
        """The Evaluation of `weights` on `paths` (`steps` control steps, default
        `stage2.steps`) and every flight's Result, those of one vector together."""
        flights = [Flight(self.genome, np.asarray(w, dtype=np.float64), p)
                   for w in weights for p in paths]
        results = self.evaluator.evaluate(self.cfg, flights,
                                          steps=steps or self.cfg.stage2.steps,
                                          check_time=check_time, record=record)
        return Evaluation.of_results(results, len(paths)), results
