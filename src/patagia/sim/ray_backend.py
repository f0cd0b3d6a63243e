"""The Ray evaluator (optional extra `patagia[ray]`): the same flights as the
local thread pool, for either stage, spread over a Ray cluster in chunks,
with results equal to the local ones and in the same order.

Only plain data travels: the config dict, genome dicts (`Genome.to_dict()`),
weight and path waypoint arrays go out; dicts of Result fields
(`Result.to_dict()`) come back. Each task rebuilds the config and flies its
chunk with a `LocalEvaluator` on `threads` C++ threads, which develops each
creature once (and keeps the last ones, so a stage-2 creature is developed
once per worker, not once per task). Tasks carry `max_retries`, so the chunk
of a worker (or node) that dies is run again elsewhere; flights are
deterministic, so a retried chunk gives the same numbers. Ray keeps its
sockets and logs under $RAY_TMPDIR/ray (default /tmp/ray, DESIGN.md §4
gotchas): give the same RAY_TMPDIR (or `ray start --temp-dir`) to the cluster
and to the driver so that `--ray auto` finds it."""

from __future__ import annotations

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
# A module-level function: Ray ships it by reference (module + name), so a task
# carries only its arguments, never a closure over driver objects.
_LOCAL: dict[str, Any] = {}  # per worker process: its LocalEvaluator (keeps the last creatures)


def fly_chunk(config: dict, genomes: list[dict], paths: list[tuple[str, np.ndarray]],
              flights: list[tuple[int, np.ndarray | None, int | None]], settings: dict,
              threads: int) -> list[dict]:
    """One chunk of flights on a worker, on `threads` C++ threads: each flight is
    (index into `genomes`, brain weights or None, index into `paths` or None);
    `settings` are `Evaluator.evaluate`'s keywords. The Result of each flight as a
    plain dict (`Result.to_dict`), in order."""
    from ..model.paths import FlightPath
    from .evaluate import Flight, LocalEvaluator

    cfg = Config.from_dict(config)
    local = _LOCAL.get("evaluator")
    if local is None:
        local = _LOCAL["evaluator"] = LocalEvaluator(threads, keep=True)
    local.workers = threads
    creatures = [Genome.from_dict(g, cfg.genome) for g in genomes]
    tracks = [FlightPath(name, w) for name, w in paths]
    batch = [Flight(creatures[g], None if w is None else np.asarray(w, dtype=np.float64),
                    None if p is None else tracks[p]) for g, w, p in flights]
    return [r.to_dict() for r in local.evaluate(cfg, batch, **settings)]


# ------------------------------------------------------------ driver side
class RayEvaluator:
    """The Evaluator (`sim.evaluate`) on a Ray cluster, for both stages: `chunk`
    flights per task, each task flying on `threads` threads of one worker (and
    asking Ray for that many CPUs).

    `threads` is capped at the largest node's CPUs. `batch` is how many flights
    one `evaluate` call should get to keep the whole cluster busy, with a few
    tasks per slot so that short and long flights even out (the stage-1 driver
    hands it that many at a time)."""

    def __init__(self, address: str, chunk: int = 4, threads: int = 1) -> None:
        if chunk < 1:
            raise RayError(f"chunk = {chunk}: expected at least 1 flight per task")
        self.chunk = chunk
        self.ray = connect(address)
        self.threads, slots = _threads(self.ray, threads)
        self._task = self.ray.remote(num_cpus=self.threads, max_retries=MAX_RETRIES,
                                     retry_exceptions=False)(fly_chunk)
        self.batch = chunk * slots * 4

    def evaluate(self, cfg: Config, flights: list, *, steps: int | None = None,
                 cull_threshold: float | None = None, check_time: float = 0.0,
                 record: bool = False) -> list:
        from .episode import Result

        if not flights:
            return []
        config = self.ray.put(cfg.to_dict())
        settings = {"steps": steps, "cull_threshold": cull_threshold,
                    "check_time": float(check_time), "record": record}
        refs = [self._task.remote(config, *_plain(part), settings, self.threads)
                for part in _chunks(flights, self.chunk)]
        # ray.get keeps the submission order whatever order the chunks finish in
        return [Result.from_dict(d) for part in self.ray.get(refs) for d in part]


def _plain(flights: list) -> tuple[list[dict], list[tuple[str, np.ndarray]], list[tuple]]:
    """A chunk of flights as plain data: its distinct genomes (dicts), its
    distinct paths (name, waypoints) and each flight as (genome index, weights
    or None, path index or None)."""
    genomes: dict[int, int] = {}
    paths: dict[int, int] = {}
    genome_dicts, path_data, out = [], [], []
    for f in flights:
        if id(f.genome) not in genomes:
            genomes[id(f.genome)] = len(genome_dicts)
            genome_dicts.append(f.genome.to_dict())
        p = None
        if f.path is not None:
            if id(f.path) not in paths:
                paths[id(f.path)] = len(path_data)
                path_data.append((f.path.name, np.ascontiguousarray(f.path.waypoints)))
            p = paths[id(f.path)]
        w = None if f.weights is None else np.ascontiguousarray(f.weights, dtype=np.float64)
        out.append((genomes[id(f.genome)], w, p))
    return genome_dicts, path_data, out
