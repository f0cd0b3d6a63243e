"""Ray evaluators (optional extra `patagia[ray]`): the same flights as the local
thread pool, spread over a Ray cluster in chunks, with results equal to the
local ones and in the same order.

Only plain data travels: genome dicts (`Genome.to_dict()`), the config dict,
weight lists and path waypoint arrays go out; dicts of Result fields come
back. Each task rebuilds the config, develops each genome once on the worker
and flies its chunk there with `episode.fly` on `threads` C++ threads. Tasks
carry `max_retries`, so the chunk of a worker (or node) that dies is run
again elsewhere; flights are deterministic, so a retried chunk gives the same
numbers. Ray keeps its sockets and logs under $RAY_TMPDIR/ray (default
/tmp/ray, DESIGN.md §4 gotchas): give the same RAY_TMPDIR (or `ray start
--temp-dir`) to the cluster and to the driver so that `--ray auto` finds it."""

from __future__ import annotations

import json
import logging
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.config import Config
from ..model.genome import Genome

INSTALL_HINT = "the Ray evaluator needs Ray: pip install 'patagia[ray]'"
# a task whose worker dies is submitted again up to this many times
MAX_RETRIES = 4


class RayError(InputError):
    """Ray missing or its cluster unreachable (one clear line)."""


def require_ray():
    try:
        import ray
    except ImportError:
        raise RayError(INSTALL_HINT) from None
    return ray


def connect(address: str):
    """The `ray` module, connected to the cluster at `address` ("auto": the one
    started on this machine with `ray start`, found through $RAY_TMPDIR)."""
    ray = require_ray()
    if ray.is_initialized():
        return ray
    if not address:
        raise RayError("--ray: expected a cluster address (HOST:PORT) or 'auto'")
    if address != "auto":
        _probe(address)
    try:
        # every node runs the same editable install in the same venv: no runtime_env;
        # Ray itself looks for `auto`'s ray_current_cluster under $RAY_TMPDIR/ray
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    except (ConnectionError, ValueError, RuntimeError, OSError) as e:
        msg = " ".join(str(e).split())[:200]
        raise RayError(f"cannot connect to the Ray cluster at {address!r}: {msg} (start one "
                       "with `ray start --head`, see docs/cluster.md)") from None
    return ray


def _probe(address: str, timeout: float = 5.0) -> None:
    """Refuse an address nobody listens on: Ray itself would retry it for ever."""
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise RayError(f"--ray {address!r}: expected HOST:PORT (e.g. 10.0.0.5:6379) or 'auto'")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise RayError(f"cannot connect to the Ray cluster at {address!r}: "
                       f"{e.strerror or e} (is `ray start --head` running there? see "
                       "docs/cluster.md)") from None


def shutdown() -> None:
    """Disconnect this process from Ray (the cluster keeps running)."""
    try:
        import ray
    except ImportError:
        return
    if ray.is_initialized():
        ray.shutdown()


def _chunks(items: list, size: int) -> list[list]:
    return [items[k:k + size] for k in range(0, len(items), size)]


def _cluster_cpus(ray) -> tuple[int, int]:
    """(all CPUs, the largest node's CPUs) of the connected cluster."""
    per_node = [int(n.get("Resources", {}).get("CPU", 0)) for n in ray.nodes() if n.get("Alive")]
    total = max(1, int(ray.cluster_resources().get("CPU", 1)))
    return total, max([1, *per_node])


def _threads(ray, threads: int) -> tuple[int, int]:
    """Threads per task (no more than the largest node has: a task asking for
    more CPUs would never be scheduled) and tasks the cluster runs at once;
    results do not depend on either."""
    if threads < 1:
        raise RayError(f"threads = {threads}: expected at least 1")
    total, largest = _cluster_cpus(ray)
    threads = min(threads, largest)
    return threads, max(1, total // threads)


# ------------------------------------------------------------ worker side
# Module-level functions: Ray ships them by reference (module + name), so a task
# carries only its arguments, never a closure over driver objects.
def fly_genome_chunk(genomes: list[dict], config: dict, cull_threshold: float | None,
                     steps: int | None, record: bool, threads: int) -> list[dict]:
    """Stage 1 on a worker: develop each genome once and fly the chunk; the
    Result fields of each flight as a plain dict, in order."""
    from .evaluate import LocalEvaluator

    cfg = Config.from_dict(config)
    batch = [Genome.from_dict(g, cfg.genome) for g in genomes]
    results = LocalEvaluator(cfg, workers=threads, steps=steps, record=record).evaluate(
        batch, cull_threshold)
    return [r.to_dict() for r in results]


_TRAINERS: dict[str, Any] = {}  # per worker process: the last creature developed


def fly_weight_chunk(genome: dict, config: dict, weights: list[list[float]],
                     paths: list[tuple[str, np.ndarray]], check_time: float,
                     steps: int | None, threads: int) -> list[dict]:
    """Stage 2 on a worker: fly each weight vector on every path with the one
    creature of `genome`; path fitness, group, completion and mean distance per
    weight vector, exactly as `stage2.PathEvaluator.evaluate` gives them."""
    from ..model.paths import FlightPath
    from .evaluate import PathEvaluator

    key = json.dumps([genome, config], sort_keys=True)
    trainer = _TRAINERS.get(key)
    if trainer is None:
        cfg = Config.from_dict(config)
        trainer = PathEvaluator(cfg, Genome.from_dict(genome, cfg.genome), threads)
        _TRAINERS.clear()
        _TRAINERS[key] = trainer
    trainer.workers = threads
    ev, _ = trainer.evaluate([np.asarray(w, dtype=np.float64) for w in weights],
                             [FlightPath(name, np.asarray(w)) for name, w in paths], check_time,
                             steps=steps)
    return [{"fitness": float(ev.fitness[i]), "group": ev.groups[i],
             "completion": float(ev.completion[i]),
             "mean_distance": float(ev.mean_distance[i])} for i in range(len(weights))]


# ------------------------------------------------------------ driver side
class RayEvaluator:
    """Stage-1 Evaluator on a Ray cluster: `chunk` genomes per task, each task
    flying on `threads` threads of one worker (and asking Ray for that many CPUs).

    `threads` is capped at the largest node's CPUs. `batch` is how many genomes
    one `evaluate` call should get to keep the whole cluster busy, with a few
    tasks per slot so that short and long flights even out (the stage-1 driver
    hands it that many at a time)."""

    def __init__(self, cfg: Config, address: str, chunk: int = 4, threads: int = 1,
                 steps: int | None = None, record: bool = False) -> None:
        if chunk < 1:
            raise RayError(f"chunk = {chunk}: expected at least 1 genome per task")
        self.cfg, self.chunk = cfg, chunk
        self.steps, self.record = steps, record
        self.ray = connect(address)
        self.threads, slots = _threads(self.ray, threads)
        self._task = self.ray.remote(num_cpus=self.threads, max_retries=MAX_RETRIES,
                                     retry_exceptions=False)(fly_genome_chunk)
        self.batch = chunk * slots * 4

    def evaluate(self, genomes: list[Genome], cull_threshold: float | None) -> list:
        from .episode import Result

        if not genomes:
            return []
        config = self.ray.put(self.cfg.to_dict())
        refs = [self._task.remote([g.to_dict() for g in part], config, cull_threshold,
                                  self.steps, self.record, self.threads)
                for part in _chunks(genomes, self.chunk)]
        # ray.get keeps the submission order whatever order the chunks finish in
        return [Result.from_dict(d) for part in self.ray.get(refs) for d in part]


class RayPathEvaluator:
    """Stage-2 evaluator on a Ray cluster for `stage2.PathEvaluator(evaluator=...)`:
    `chunk` weight vectors per task, each flown on every path of the generation."""

    def __init__(self, cfg: Config, genome: Genome, address: str, chunk: int = 4,
                 threads: int = 1) -> None:
        if chunk < 1:
            raise RayError(f"chunk = {chunk}: expected at least 1 weight vector per task")
        self.cfg, self.genome, self.chunk = cfg, genome, chunk
        self.ray = connect(address)
        self.threads, _ = _threads(self.ray, threads)
        self._task = self.ray.remote(num_cpus=self.threads, max_retries=MAX_RETRIES,
                                     retry_exceptions=False)(fly_weight_chunk)

    def evaluate(self, weights: list[np.ndarray], paths: list, check_time: float,
                 steps: int | None = None):
        from .evaluate import Evaluation

        genome = self.ray.put(self.genome.to_dict())
        config = self.ray.put(self.cfg.to_dict())
        shipped = [(p.name, np.ascontiguousarray(p.waypoints)) for p in paths]
        refs = [self._task.remote(genome, config, [np.asarray(w, dtype=np.float64).tolist()
                                                   for w in part],
                                  shipped, float(check_time), steps, self.threads)
                for part in _chunks(list(weights), self.chunk)]
        rows = [d for part in self.ray.get(refs) for d in part]
        return Evaluation(fitness=np.array([r["fitness"] for r in rows], dtype=np.float64),
                          groups=[r["group"] for r in rows],
                          completion=np.array([r["completion"] for r in rows]),
                          mean_distance=np.array([r["mean_distance"] for r in rows]))
