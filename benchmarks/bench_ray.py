"""Ray's overhead per stage-1 generation: the same population flown by the
local evaluator (C++ threads) and by the Ray evaluator on a 2-node Ray
cluster started on this machine with one CPU per node, side by side in one run.

    .venv/bin/python benchmarks/bench_ray.py [--population 64] [--steps 500] [--json]

Local uses 2 threads, the cluster's 2 CPUs, so the ratio is Ray's cost for the
same work on the same cores (start-up excluded; the first, cold call is shown
apart). Results are checked equal. `--address` uses a running cluster instead."""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from support.raycluster import LocalCluster  # noqa: E402  (test support, not shipped)

from patagia.bench import cpu_model
from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.sim import ray_backend
from patagia.sim.evaluate import Flight, LocalEvaluator


def _generation(evaluator, cfg: Config, genomes, batch: int) -> tuple[float, list]:
    """One generation as the stage-1 driver flies it: `batch` genomes per call."""
    t = time.perf_counter()
    out = []
    flights = [Flight(g) for g in genomes]
    for k in range(0, len(flights), batch):
        out += evaluator.evaluate(cfg, flights[k:k + batch])
    return time.perf_counter() - t, out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--population", type=int, default=64)
    p.add_argument("--steps", type=int, default=500, help="control steps per flight")
    p.add_argument("--chunk", type=int, default=4, help="genomes per Ray task")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--address", help="use this running cluster (default: start 2 nodes here)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    args = p.parse_args()

    import mujoco
    import ray

    cfg = Config()
    cfg.set("fitness.steps", args.steps)
    rng = np.random.default_rng(0)
    genomes = [random_genome(rng, cfg.genome) for _ in range(args.population)]
    local = LocalEvaluator(workers=2)
    local1 = LocalEvaluator(workers=1)

    cluster = None
    t = time.perf_counter()
    if args.address is None:
        cluster = LocalCluster.start(nodes=2, cpus_per_node=1)
        os.environ.update(cluster.driver_env)
    address = args.address or cluster.address
    try:
        cluster_start = time.perf_counter() - t
        t = time.perf_counter()
        remote = ray_backend.RayEvaluator(address, chunk=args.chunk)
        connect = time.perf_counter() - t
        cold, first = _generation(remote, cfg, genomes, remote.batch)
        times: dict[str, list[float]] = {"local_1_thread": [], "local_2_threads": [],
                                         "ray_2_nodes": []}
        want = None
        for _ in range(args.repeats):  # interleaved, so load changes hit all alike
            dt, want = _generation(local, cfg, genomes, max(8, 8 * 2))
            times["local_2_threads"].append(dt)
            dt, _ = _generation(local1, cfg, genomes, 8)
            times["local_1_thread"].append(dt)
            dt, got = _generation(remote, cfg, genomes, remote.batch)
            times["ray_2_nodes"].append(dt)
            assert [r.metrics() for r in got] == [r.metrics() for r in want], \
                "Ray results differ from local ones"
        assert [r.metrics() for r in first] == [r.metrics() for r in want]
    finally:
        ray_backend.shutdown()
        if cluster is not None:
            cluster.stop()

    med = {k: statistics.median(v) for k, v in times.items()}
    report = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        "cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
        "ray": ray.__version__, "mujoco": mujoco.__version__,
        "population": args.population, "steps": args.steps, "chunk": args.chunk,
        "batch": remote.batch, "repeats": args.repeats,
        "cluster_start_s": round(cluster_start, 2), "ray_connect_s": round(connect, 2),
        "ray_first_generation_s": round(cold, 3),
        **{f"{k}_s": round(v, 3) for k, v in med.items()},
        "ray_over_local_2_threads": round(med["ray_2_nodes"] / med["local_2_threads"], 3),
        "ray_overhead_per_generation_s": round(med["ray_2_nodes"] - med["local_2_threads"], 3),
        "ray_speedup_over_1_thread": round(med["local_1_thread"] / med["ray_2_nodes"], 3),
        "results_equal": True,
    }
    if args.json:
        print(json.dumps(report, indent=1))
        return
    for k, v in report.items():
        print(f"{k:>32}: {v}")


if __name__ == "__main__":
    main()
