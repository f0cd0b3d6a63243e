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
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import Config
from .errors import InputError
from .genome import Genome

INSTALL_HINT = "the Ray evaluator needs Ray: pip install 'patagia[ray]'"
# a task whose worker dies is submitted again up to this many times
MAX_RETRIES = 4


class RayError(InputError):
    """Ray missing or its cluster unreachable (one clear line)."""


def _ray():
    try:
        import ray
    except ImportError:
        raise RayError(INSTALL_HINT) from None
    return ray


def connect(address: str):
    """The `ray` module, connected to the cluster at `address` ("auto": the one
    started on this machine with `ray start`, found through $RAY_TMPDIR)."""
    ray = _ray()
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
    weight vector, exactly as `stage2.Trainer.evaluate` gives them."""
    from .paths import Path as FlightPath
    from .stage2 import Trainer

    key = json.dumps([genome, config], sort_keys=True)
    trainer = _TRAINERS.get(key)
    if trainer is None:
        cfg = Config.from_dict(config)
        trainer = Trainer(cfg, Genome.from_dict(genome, cfg.genome), threads)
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
    """Stage-2 evaluator on a Ray cluster for `stage2.Trainer(evaluator=...)`:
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
        from .stage2 import Evaluation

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


# ------------------------------------------------ a throwaway local cluster
def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        kids.setdefault(ppid, []).append(int(d))
    return kids


def _proc_text(pid: int, what: str) -> str:
    try:
        with open(f"/proc/{pid}/{what}", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


@dataclass
class LocalCluster:
    """A Ray cluster of `nodes` nodes on this machine, for tests and benchmarks.

    Its sockets, logs and auth token live under `root` (keep it short: Unix
    socket paths are limited to 107 bytes). Every process it starts carries
    PATAGIA_RAY_CLUSTER=`root` in its environment, which is how `stop` finds
    exactly these processes (and their children) to end by pid: `ray stop`
    would end every Ray process on the machine, other people's too."""

    root: Path
    port: int
    env: dict[str, str]
    nodes: int = 0

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    @property
    def driver_env(self) -> dict[str, str]:
        """What a driver process needs to join (the token; no cluster marker)."""
        return {k: v for k, v in self.env.items() if k != "PATAGIA_RAY_CLUSTER"}

    @classmethod
    def start(cls, nodes: int = 2, cpus_per_node: int = 1,
              root: str | Path | None = None, timeout: float = 120.0) -> LocalCluster:
        import secrets
        import shutil
        import subprocess
        import sys
        import tempfile

        _ray()
        base = Path(root) if root else Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
        base.mkdir(parents=True, exist_ok=True)
        token = base / "token"
        token.write_text(secrets.token_hex(32) + "\n")
        token.chmod(0o600)
        env = {**os.environ, "RAY_TMPDIR": str(base), "RAY_AUTH_TOKEN_PATH": str(token),
               "PATAGIA_RAY_CLUSTER": str(base)}
        ray_cli = shutil.which("ray", path=os.path.dirname(sys.executable)) or "ray"
        cluster = cls(root=base, port=_free_port(), env=env)
        try:
            for k in range(nodes):
                # nodes on one machine need ports of their own
                common = [f"--num-cpus={cpus_per_node}", f"--temp-dir={base / 'ray'}",
                          "--disable-usage-stats", f"--dashboard-agent-listen-port={_free_port()}",
                          f"--metrics-export-port={_free_port()}"]
                if k == 0:
                    cmd = [ray_cli, "start", "--head", f"--port={cluster.port}",
                           "--node-ip-address=127.0.0.1", "--include-dashboard=false",
                           f"--dashboard-port={_free_port()}",
                           f"--ray-client-server-port={_free_port()}"]
                else:
                    cmd = [ray_cli, "start", f"--address={cluster.address}"]
                done = subprocess.run(cmd + common, env=env, capture_output=True, text=True,
                                      timeout=timeout)
                if done.returncode != 0:
                    tail = " ".join((done.stderr or done.stdout).split()[-30:])
                    raise RayError(f"ray start (node {k}) failed: {tail}")
                cluster.nodes += 1
        except BaseException:
            cluster.stop()
            raise
        return cluster

    def pids(self) -> list[int]:
        """This cluster's processes: those marked with its root, and their children."""
        mark = f"PATAGIA_RAY_CLUSTER={self.root}"
        me = os.getpid()
        roots = [int(d) for d in os.listdir("/proc") if d.isdigit() and int(d) != me
                 and mark in _proc_text(int(d), "environ").split(" ")]
        kids, out, todo = _children(), set(), list(roots)
        while todo:
            p = todo.pop()
            if p in out or p == me:
                continue
            out.add(p)
            todo += kids.get(p, [])
        return sorted(out)

    def worker_pids(self, task: str) -> list[int]:
        """Worker processes running the task function `task` right now (Ray titles
        them `ray::<task>`)."""
        return [p for p in self.pids() if _proc_text(p, "cmdline").startswith(f"ray::{task}")]

    def stop(self) -> None:
        """End every process of this cluster (by pid) and remove its folder."""
        import shutil
        import signal
        import time

        for sig in (signal.SIGTERM, signal.SIGKILL):
            pids = self.pids()
            for p in pids:
                try:
                    os.kill(p, sig)
                except (ProcessLookupError, PermissionError):
                    pass
            deadline = time.monotonic() + 2.0
            while pids and time.monotonic() < deadline:
                pids = [p for p in pids if _alive(p)]
                time.sleep(0.1)
            if not pids:
                break
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> LocalCluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
