"""Evaluators: fly a batch of genomes and return one Result each, in order.
Plain data in and out (genomes, a threshold, Results) so that other
evaluators (Ray, a cluster) can stand in for the local thread pool."""

from __future__ import annotations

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
    from .episode import Result


class Evaluator(Protocol):
    """Anything that turns genomes into flight Results, in order, deterministically."""

    def evaluate(self, genomes: list[Genome], cull_threshold: float | None) -> list[Result]:
        """Results (`patagia.episode.Result`) of `genomes`; `cull_threshold`
        (or None) ends a flight at the cull step when its fitness is below it."""
        ...


class LocalEvaluator:
    """Develops each genome here and flies the batch on `workers` C++ threads;
    the results do not depend on `workers`."""

    def __init__(self, cfg: Config, workers: int = 1, steps: int | None = None,
                 record: bool = False) -> None:
        if workers < 1:
            raise ValueError(f"workers = {workers}: expected at least 1")
        self.cfg, self.workers, self.steps, self.record = cfg, workers, steps, record

    def evaluate(self, genomes: list[Genome], cull_threshold: float | None) -> list[Result]:
        return self._fly(self._develop(genomes), cull_threshold)

    def evaluate_parts(self, parts: list[list[Genome]],
                       cull_threshold: float | None) -> Iterator[list[Result]]:
        """`evaluate` of each part in turn, pipelined: while the C++ threads fly one
        part, this thread develops the next and the caller scores the one before
        (developing is Python, so it would otherwise leave the flight threads idle).
        Each part's results are those `evaluate` gives it."""
        with ThreadPoolExecutor(max_workers=1) as pool:
            flying = None
            for part in parts:
                developed = self._develop(part)
                done = flying.result() if flying is not None else None
                flying = pool.submit(self._fly, developed, cull_threshold)
                if done is not None:
                    yield done
            if flying is not None:
                yield flying.result()

    def _develop(self, genomes: list[Genome]) -> tuple[int, list, dict[int, str]]:
        from .develop import develop

        creatures, failed = [], {}
        for k, g in enumerate(genomes):
            try:
                creatures.append(develop(g, self.cfg))
            except Exception as e:  # noqa: BLE001 - a genome MuJoCo refuses is a blow-up, not a crash
                failed[k] = f"development failed: {type(e).__name__}: {e}"
        return len(genomes), creatures, failed

    def _fly(self, developed: tuple[int, list, dict[int, str]],
             cull_threshold: float | None) -> list[Result]:
        from .episode import Result, episode_settings, fly

        count, creatures, failed = developed
        settings = episode_settings(self.cfg, steps=self.steps, record=self.record,
                                    cull_threshold=cull_threshold)
        flown = iter(fly(creatures, settings, threads=self.workers) if creatures else [])
        out = []
        for k in range(count):
            if k in failed:
                z = self.cfg.sim.altitude
                out.append(Result(fitness=0.0, time_aloft=0.0, end_reason="blowup",
                                  distance_forward=0.0, mean_speed=0.0, mean_sink_rate=0.0,
                                  mean_power_per_kg=0.0, final_position=[0.0, 0.0, z],
                                  steps=0, error=failed[k]))
            else:
                out.append(next(flown))
        return out


@dataclass
class Evaluation:
    fitness: np.ndarray      # (P,) mean path fitness over the paths, lower is better
    groups: list[str]        # worst group over the paths
    completion: np.ndarray
    mean_distance: np.ndarray

    @staticmethod
    def mean(evaluations: list[Evaluation]) -> Evaluation:
        """The same candidates under several conditions: the mean of each figure
        and the worst group, as `PathEvaluator.evaluate` combines paths."""
        groups = [max(gs, key=_GROUP_RANK.__getitem__)
                  for gs in zip(*(e.groups for e in evaluations), strict=True)]
        return Evaluation(np.mean([e.fitness for e in evaluations], axis=0), groups,
                          np.mean([e.completion for e in evaluations], axis=0),
                          np.mean([e.mean_distance for e in evaluations], axis=0))


_GROUP_RANK = {"survivor": 0, "heading_failure": 1, "blowup": 2}


class PathEvaluator:
    """Flies weight vectors on paths with one developed creature."""

    def __init__(self, cfg: Config, genome: Genome, workers: int, evaluator=None) -> None:
        from .develop import develop

        self.cfg, self.genome, self.workers = cfg, genome, workers
        # optional stand-in for the local threads (ray_backend.RayPathEvaluator)
        self.evaluator = evaluator
        self.layout = Layout.for_genome(genome, cfg.stage2.hidden_ratio)
        self.creature = develop(genome, cfg)


    def evaluate(self, weights: list[np.ndarray], paths: list[FlightPath], check_time: float,
                 steps: int | None = None, record: bool = False) -> tuple[Evaluation, list]:
        from .episode import core_brain, core_path, episode_settings, fly

        if self.evaluator is not None and not record:
            return self.evaluator.evaluate(weights, paths, check_time, steps), []
        settings = episode_settings(self.cfg, steps=steps or self.cfg.stage2.steps,
                                    record=record)
        settings.check_time = check_time
        core_paths = [core_path(p, self.cfg) for p in paths]
        brains = [core_brain(self.layout, w) for w in weights]
        jobs_b, jobs_p = [], []
        for b in brains:
            for p in core_paths:
                jobs_b.append(b)
                jobs_p.append(p)
        results = fly([self.creature] * len(jobs_b), settings, self.workers, jobs_b, jobs_p)
        k = len(paths)
        fit, groups, comp, dist = [], [], [], []
        for i in range(len(weights)):
            rs = results[i * k:(i + 1) * k]
            fit.append(float(np.mean([r.path_fitness for r in rs])))
            groups.append(max((r.group for r in rs), key=_GROUP_RANK.__getitem__))
            comp.append(float(np.mean([r.completion for r in rs])))
            dist.append(float(np.mean([r.mean_path_distance for r in rs])))
        return Evaluation(np.array(fit), groups, np.array(comp), np.array(dist)), results

