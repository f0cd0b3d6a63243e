"""No genome crashes the core: random, mutated and extreme genomes develop and
fly; divergence is a 'blowup' result; results do not depend on the thread
count; a MuJoCo error inside C++ becomes an error result, not a dead process."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from patagia.model.config import Config, GenomeRanges
from patagia.model.genome import Genome, Tail, WingSegment, random_genome, random_segment, validate
from patagia.sim.develop import develop
from patagia.sim.episode import END_REASONS, Result, episode_settings, fly

METRICS = ("fitness", "time_aloft", "distance_forward", "mean_speed", "mean_sink_rate",
           "mean_power_per_kg")


def corner_genome(rng: np.random.Generator, r: GenomeRanges) -> Genome:
    """Every gene at one end of its range; control points ±1."""
    def end(span: tuple[float, float]) -> float:
        return float(span[int(rng.integers(0, 2))])

    nc = int(end(r.control_points))
    n = int(end(r.segments))
    pattern = rng.integers(0, 3)  # all +1, all -1, or alternating (hardest flapping)

    def points() -> list[float]:
        if pattern == 0:
            return [1.0] * nc
        if pattern == 1:
            return [-1.0] * nc
        return [float((-1) ** k) for k in range(nc)]

    return Genome(
        body_radius=end(r.body_radius), body_length=end(r.body_length), cycle=end(r.cycle),
        control_points=nc,
        tail=Tail(radius=end(r.tail_radius), bend=end(r.tail_bend), spread=end(r.tail_spread)),
        segments=[WingSegment(length=end(r.segment_length), lpercent=int(rng.integers(0, 2)),
                              psi=end(r.psi), theta=0.0, psi_controller=points(),
                              theta_controller=points()) for _ in range(n)])


def mutant(rng: np.random.Generator, r: GenomeRanges) -> Genome:
    """A random genome pushed hard: large Gaussian steps clipped to the ranges,
    flipped Lpercents, segments added or removed."""
    g = random_genome(rng, r)

    def step(x: float, span: tuple[float, float]) -> float:
        lo, hi = span
        return float(np.clip(x + rng.normal(0, 0.5 * (hi - lo)), lo, hi))

    g.body_radius = step(g.body_radius, r.body_radius)
    g.body_length = step(g.body_length, r.body_length)
    g.cycle = step(g.cycle, r.cycle)
    g.tail = Tail(radius=step(g.tail.radius, r.tail_radius), bend=step(g.tail.bend, r.tail_bend),
                  spread=step(g.tail.spread, r.tail_spread))
    for s in g.segments:
        s.length = step(s.length, r.segment_length)
        s.psi = step(s.psi, r.psi)
        s.lpercent = int(rng.integers(0, 2))
        s.psi_controller = [step(x, (-1.0, 1.0)) for x in s.psi_controller]
        s.theta_controller = [step(x, (-1.0, 1.0)) for x in s.theta_controller]
    target = int(rng.integers(r.segments[0], r.segments[1] + 1))
    while len(g.segments) > target:
        g.segments.pop(int(rng.integers(0, len(g.segments))))
    while len(g.segments) < target:
        g.segments.insert(int(rng.integers(0, len(g.segments) + 1)),
                          random_segment(rng, r, g.control_points))
    return g


def check_results(genomes: list[Genome], results: list[Result], cfg: Config) -> dict:
    """Every result is sound: a known end, finite metrics, blow-ups honest."""
    steps, dt = cfg.fitness.steps, cfg.sim.control_dt
    counts = dict.fromkeys(END_REASONS, 0)
    for g, r in zip(genomes, results, strict=True):
        where = g.to_json()
        assert r.end_reason in END_REASONS, where
        counts[r.end_reason] += 1
        values = [getattr(r, k) for k in METRICS] + list(r.final_position)
        assert all(math.isfinite(v) for v in values), (where, r.metrics())
        assert r.error == "", (where, r.error)
        assert 0 <= r.steps <= steps
        assert 0 <= r.time_aloft <= steps * dt + 1e-9
        assert r.mean_power_per_kg >= 0
        if r.end_reason == "timeout":
            assert r.steps == steps
        if r.end_reason == "ground":
            assert r.final_position[2] < 1000.0
        if r.end_reason != "blowup":
            assert r.time_aloft == pytest.approx(r.steps * dt, abs=1e-9)
        else:  # a blow-up keeps only its time aloft (eq. 11's ka term)
            assert r.fitness == pytest.approx(cfg.fitness.ka * r.time_aloft, rel=1e-12)
    return counts


def fly_all(genomes: list[Genome], cfg: Config) -> dict:
    for g in genomes:
        validate(g, cfg.genome)  # inside the ranges: the core must cope with all of them
    creatures = [develop(g, cfg) for g in genomes]
    settings = episode_settings(cfg)
    results = []
    for k in range(0, len(creatures), 100):
        results += fly(creatures[k:k + 100], settings, threads=2)
    counts = check_results(genomes, results, cfg)
    print(f"{len(genomes)} genomes: {counts}")
    return counts


def test_extreme_mutated_and_random_genomes_fly_without_crashing(cfg: Config) -> None:
    """200 genomes: 70 at the corners of the ranges, 70 hard mutants and 60
    random ones (4-10 segments), each flown 25 s."""
    rng = np.random.default_rng(2024)
    r = cfg.genome
    genomes = [corner_genome(rng, r) for _ in range(70)]
    # the two extreme corners, spelled out
    for pick in (0, 1):
        genomes.append(Genome(
            body_radius=r.body_radius[pick], body_length=r.body_length[pick],
            cycle=r.cycle[pick], control_points=r.control_points[pick],
            tail=Tail(r.tail_radius[pick], r.tail_bend[pick], r.tail_spread[pick]),
            segments=[WingSegment(r.segment_length[pick], pick, r.psi[pick], 0.0,
                                  [1.0, -1.0] * 3, [-1.0, 1.0] * 3)
                      for _ in range(r.segments[pick])]))
        for s in genomes[-1].segments:
            s.psi_controller = s.psi_controller[:genomes[-1].control_points]
            s.theta_controller = s.theta_controller[:genomes[-1].control_points]
    genomes += [mutant(rng, r) for _ in range(68)]
    genomes += [random_genome(np.random.default_rng([7, k]), r, segments=4 + k % 7)
                for k in range(60)]
    assert len(genomes) == 200
    fly_all(genomes, cfg)


@pytest.mark.slow
def test_a_thousand_random_genomes_fly_without_crashing(cfg: Config) -> None:
    """1,000 random genomes, several seeds and every segment count 4-10."""
    genomes = [random_genome(np.random.default_rng([seed, k]), cfg.genome, segments=k)
               for k in range(4, 11) for seed in range(143)][:1000]
    counts = fly_all(genomes, cfg)
    assert counts["timeout"] + counts["ground"] > 900  # blow-ups stay rare


# ------------------------------------------------------------ determinism
def test_same_genome_same_result_on_one_thread_or_two(cfg: Config) -> None:
    genomes = [random_genome(np.random.default_rng([99, k])) for k in range(10)]
    settings = episode_settings(cfg, steps=200, record=True)
    one = fly([develop(g, cfg) for g in genomes], settings, threads=1)
    two = fly([develop(g, cfg) for g in genomes], settings, threads=2)
    again = fly([develop(g, cfg) for g in reversed(genomes)], settings, threads=2)[::-1]
    for a, b, c in zip(one, two, again, strict=True):
        assert a.metrics() == b.metrics() == c.metrics()
        for key in ("time", "qpos", "qvel", "target", "energy"):
            assert np.array_equal(a.recording[key], b.recording[key], equal_nan=True), key
            assert np.array_equal(a.recording[key], c.recording[key], equal_nan=True), key


# ------------------------------------------------------------ errors inside C++
_ARENA_SCRIPT = textwrap.dedent("""
    import json
    import re
    import mujoco
    import numpy as np
    from patagia import _core
    from patagia.model.config import Config
    from patagia.sim.develop import develop
    from patagia.sim.episode import aero_params, episode_settings, fly
    from patagia.model.genome import random_genome

    cfg = Config()
    g = random_genome(np.random.default_rng(0))
    for s in g.segments:  # flap into the joint limits: the solver then needs memory
        s.psi_controller = [(-1.0) ** k for k in range(g.control_points)]
        s.theta_controller = [(-1.0) ** (k + 1) for k in range(g.control_points)]
    good = develop(g, cfg)

    out = {}
    for memory in ("4K", "6K", "8K", "12K", "16K"):
        xml = re.sub(r'<size memory="[^"]*"/>', f'<size memory="{memory}"/>', good.xml)
        assert f'memory="{memory}"' in xml
        try:
            small = mujoco.MjModel.from_xml_string(xml)
        except ValueError:
            continue  # too small even to compile
        out["memory"] = memory
        break
    settings = episode_settings(cfg, steps=500)
    bad = _core.Creature(small, good.spec)  # the same creature, a too-small arena
    solo = _core.run_batch([good.core], settings, 1)[0]
    batch = _core.run_batch([good.core, bad, good.core, bad], settings, 2)
    out["bad"] = [{k: getattr(batch[i], k) for k in ("end_reason", "error", "steps")}
                  for i in (1, 3)]
    out["good_unharmed"] = all(batch[i].fitness == solo.fitness and
                               batch[i].steps == solo.steps for i in (0, 2))
    q = np.zeros(small.nq)
    q[3] = 1.0
    w = _core.aero_wrench(bad, q, np.ones(small.nv), aero_params(cfg), 0.0, 0.0, 1.0)
    out["wrench_finite"] = bool(np.isfinite(w).all())
    try:  # MuJoCo's own Python error path still works afterwards
        mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><geom type='nope'/></worldbody></mujoco>")
        out["python_error"] = None
    except ValueError as e:
        out["python_error"] = str(e)[:80]
    wrong = episode_settings(cfg, steps=10)
    wrong.substeps = 7  # timestep * substeps != control_dt
    out["bad_settings"] = {k: getattr(_core.run_batch([good.core], wrong, 1)[0], k)
                           for k in ("end_reason", "error")}
    print(json.dumps(out))
""")


def test_mujoco_error_inside_cpp_becomes_an_error_result() -> None:
    """A creature whose model has a too-small memory arena: MuJoCo raises
    mj_stackAlloc's error mid-flight (when the joint limits need solver
    rows); the C++ loop turns it into an error result (end_reason blowup)
    for that creature only, and the process lives on (run in a subprocess
    so a crash could not take pytest down)."""
    proc = subprocess.run([sys.executable, "-c", _ARENA_SCRIPT], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    print(out)
    assert "memory" in out
    for bad in out["bad"]:
        assert bad["end_reason"] == "blowup"
        assert "mj_stackAlloc" in bad["error"] and "memory" in bad["error"], bad["error"]
        assert "increase <size memory" in bad["error"]
    assert out["good_unharmed"]
    assert out["wrench_finite"]
    assert out["python_error"] and "nope" in out["python_error"].lower()
    assert out["bad_settings"]["end_reason"] == "blowup"
    assert "substeps" in out["bad_settings"]["error"]
