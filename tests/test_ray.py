"""The Ray evaluator on a real two-node Ray cluster started on this machine:
the same results as local threads for either stage's flights, the same run in
stage 1 and stage 2, and a worker killed (SIGKILL) in the middle of a
generation changes nothing but the time taken."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray", reason="the Ray extra is not installed (pip install 'patagia[ray]')")

from support import raycluster  # noqa: E402
from support.raycluster import LocalCluster  # noqa: E402

from patagia.model.config import Config  # noqa: E402
from patagia.model.genome import random_genome  # noqa: E402
from patagia.model.paths import builtin, random_path  # noqa: E402
from patagia.sim import ray_backend  # noqa: E402
from patagia.sim.evaluate import Flight, LocalEvaluator, PathEvaluator  # noqa: E402
from patagia.sim.ray_backend import RayEvaluator  # noqa: E402
from patagia.stages.stage1 import evolve  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    """Head + one more node, one CPU each, under a short /tmp/rayXXXX folder.
    Torn down by pid whatever happens (not `ray stop --force`: that would end
    every Ray process on the machine, other people's included)."""
    c = LocalCluster.start(nodes=2, cpus_per_node=1)
    saved = {k: os.environ.get(k) for k in c.driver_env if os.environ.get(k) != c.driver_env[k]}
    try:
        os.environ.update({k: c.driver_env[k] for k in saved})  # this process is a driver too
        yield c
    finally:
        ray_backend.shutdown()
        c.stop()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    assert not c.pids(), "cluster processes outlived the test"


def _cfg(population: int, generations: int, steps: int) -> Config:
    cfg = Config()
    cfg.set("ga.population", population)
    cfg.set("ga.generations", generations)
    cfg.set("fitness.steps", steps)
    return cfg


def _history(out: Path) -> list[dict[str, str]]:
    with open(out / "history.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


def test_cluster_has_two_nodes_of_one_cpu(cluster: LocalCluster) -> None:
    ray = ray_backend.connect(cluster.address)
    nodes = [n for n in ray.nodes() if n["Alive"]]
    assert len(nodes) == 2 and all(n["Resources"]["CPU"] == 1 for n in nodes)


def test_evolve_on_ray_gives_the_history_of_local_threads(cluster: LocalCluster,
                                                        tmp_path: Path) -> None:
    cfg = _cfg(population=10, generations=3, steps=80)
    local = evolve(cfg, tmp_path / "local", seed=5, workers=2)
    ev = RayEvaluator(cluster.address, chunk=2)
    assert ev.batch == 2 * 2 * 4
    on_ray = evolve(cfg, tmp_path / "ray", seed=5, evaluator=ev)
    strip = [{k: v for k, v in h.items() if k != "seconds"} for h in local.history]
    assert [{k: v for k, v in h.items() if k != "seconds"} for h in on_ray.history] == strip
    assert _history(tmp_path / "ray") == _history(tmp_path / "local")
    assert (tmp_path / "ray" / "best.json").read_text() == \
        (tmp_path / "local" / "best.json").read_text()
    assert on_ray.best_record == local.best_record


def test_ray_evaluator_returns_local_results_in_order_with_cull_and_recording(
        cluster: LocalCluster) -> None:
    cfg = _cfg(population=2, generations=1, steps=60)
    rng = np.random.default_rng(8)
    flights = [Flight(random_genome(rng, cfg.genome)) for _ in range(5)]
    for threshold in (None, 250.0):
        want = LocalEvaluator(workers=1).evaluate(cfg, flights, cull_threshold=threshold,
                                                  record=True)
        got = RayEvaluator(cluster.address, chunk=2).evaluate(cfg, flights,
                                                              cull_threshold=threshold,
                                                              record=True)
        assert [r.metrics() for r in got] == [r.metrics() for r in want]
        for a, b in zip(got, want, strict=True):
            assert a.recording.keys() == b.recording.keys()
            for k in a.recording:
                np.testing.assert_array_equal(a.recording[k], b.recording[k])
    assert {r.end_reason for r in got} >= {"culled"}, "the threshold culled nobody"


def test_stage2_flights_on_ray_equal_local_threads(cluster: LocalCluster) -> None:
    """Brains on paths through the one RayEvaluator: every Result field equal to
    the local threads' (recordings included), so PathEvaluator's Evaluation too."""
    cfg = Config()
    genome = random_genome(np.random.default_rng(2), cfg.genome)
    trainer = PathEvaluator(cfg, genome, workers=2)
    rng = np.random.default_rng(3)
    weights = [np.zeros(trainer.layout.n_weights)] + \
        [rng.normal(0.0, 0.3, trainer.layout.n_weights) for _ in range(4)]
    paths = [builtin("left"), random_path(np.random.default_rng(4), 0.7)]
    want, want_results = trainer.evaluate(weights, paths, check_time=1.0, steps=80,
                                          record=True)
    on_ray = PathEvaluator(cfg, genome, evaluator=RayEvaluator(cluster.address, chunk=3,
                                                               threads=4))
    got, got_results = on_ray.evaluate(weights, paths, check_time=1.0, steps=80, record=True)
    np.testing.assert_array_equal(got.fitness, want.fitness)
    np.testing.assert_array_equal(got.completion, want.completion)
    np.testing.assert_array_equal(got.mean_distance, want.mean_distance)
    assert got.groups == want.groups
    assert len(got_results) == len(weights) * len(paths)
    for a, b in zip(got_results, want_results, strict=True):
        da, db = a.to_dict(), b.to_dict()
        ra, rb = da.pop("recording"), db.pop("recording")
        assert da == db
        assert ra.keys() == rb.keys()
        for k in ra:
            np.testing.assert_array_equal(ra[k], rb[k])
    assert len({r.path_fitness for r in want_results}) > 1  # the brains and paths matter


def test_evolve_cli_on_ray_finishes_the_same_after_a_worker_is_killed(
        cluster: LocalCluster, tmp_path: Path) -> None:
    flags = ["--seed", "4", "--set", "ga.population=12", "--set", "ga.generations=3",
             "--set", "fitness.steps=300", "--quiet"]
    local = subprocess.run([sys.executable, "-m", "patagia.cli", "evolve", "--out",
                            str(tmp_path / "local"), "--workers", "2", *flags],
                           capture_output=True, text=True, timeout=300)
    assert local.returncode == 0, local.stderr
    env = {**os.environ, **cluster.driver_env}
    p = subprocess.Popen([sys.executable, "-m", "patagia.cli", "evolve", "--out",
                          str(tmp_path / "ray"), "--ray", cluster.address, *flags],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    deadline = time.monotonic() + 120
    try:
        while killed is None and p.poll() is None and time.monotonic() < deadline:
            busy = cluster.worker_pids("fly_chunk")
            if busy and (tmp_path / "ray" / "history.csv").exists():  # gen 1 or 2 running
                os.kill(busy[0], signal.SIGKILL)
                killed = busy[0]
            time.sleep(0.01)
        out, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
    assert killed is not None, "no worker was caught flying a chunk"
    assert p.returncode == 0, err
    assert killed not in cluster.pids()
    # Ray's driver prints the raylet's notice (on stdout) when it resubmits a task
    assert "will be retried" in out + err, "Ray did not retry the killed worker's task"
    assert _history(tmp_path / "ray") == _history(tmp_path / "local")
    assert (tmp_path / "ray" / "best.json").read_text() == \
        (tmp_path / "local" / "best.json").read_text()


def test_unreachable_cluster_is_one_line_and_exit_2(tmp_path: Path) -> None:
    nobody = f"127.0.0.1:{raycluster._free_port()}"
    for address in (nobody, "no-port"):
        done = subprocess.run([sys.executable, "-m", "patagia.cli", "evolve", "--out",
                               str(tmp_path / "run"), "--ray", address, "--quiet"],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and address in lines[0], done.stderr
        assert not (tmp_path / "run").exists()


def test_train_on_ray_gives_the_history_of_local_threads(cluster: LocalCluster,
                                                       tmp_path: Path) -> None:
    from patagia.stages.stage2 import train

    def cfg() -> Config:
        c = Config()
        for k, v in (("stage2.population", 6), ("stage2.generations", 2),
                     ("stage2.steps", 60)):
            c.set(k, v)
        return c

    genome = random_genome(np.random.default_rng(6), Config().genome)
    local = train(cfg(), genome, "random:2", str(tmp_path / "local"), seed=2, workers=2,
                  progress=False)
    on_ray = train(cfg(), genome, "random:2", str(tmp_path / "ray"), seed=2, progress=False,
                   evaluator=RayEvaluator(cluster.address, threads=1))
    strip = [{k: v for k, v in h.items() if k != "seconds"} for h in local["history"]]
    assert [{k: v for k, v in h.items() if k != "seconds"} for h in on_ray["history"]] == strip
    assert on_ray["best_fitness"] == local["best_fitness"]
    assert (tmp_path / "ray" / "best.json").read_text() == \
        (tmp_path / "local" / "best.json").read_text()
