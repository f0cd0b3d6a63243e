"""`patagia bench` runs and reports every figure; the Python loop (pyloop) is a
second, independent oracle of the C++ episode loop."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from patagia import _core
from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.sim import pyloop
from patagia.sim.develop import develop
from patagia.sim.episode import episode_settings, fly

BENCH_KEYS = {
    "bare_us_per_substep", "full_us_per_substep", "full_over_bare", "python_us_per_substep",
    "cpp_over_python", "threads2_over_1", "episodes_per_second", "peak_memory_mb_200", "cpu",
    "cores", "python", "mujoco", "misses_targets",
}


@pytest.fixture(scope="module")
def creatures() -> list:
    cfg = Config()
    return [develop(random_genome(np.random.default_rng(seed), cfg.genome, segments=7), cfg)
            for seed in (0, 1)]


def test_bench_quick_json_prints_every_figure():
    done = subprocess.run([sys.executable, "-m", "patagia.cli", "bench", "--json", "--quick"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert BENCH_KEYS <= set(report)
    assert report["mode"] == "quick"
    assert report["mujoco"] == mujoco.__version__
    for key in BENCH_KEYS - {"cpu", "cores", "python", "mujoco", "misses_targets"}:
        assert math.isfinite(report[key]) and report[key] > 0, key
    assert report["full_over_bare"] == pytest.approx(
        report["full_us_per_substep"] / report["bare_us_per_substep"])
    assert report["cpp_over_python"] == pytest.approx(
        report["python_us_per_substep"] / report["full_us_per_substep"])
    # the random and the evolved creature, film shielding off and on
    rows = report["creatures"]
    assert set(rows) == {"random_seed0_7", "random_seed0_7_shielded", "energy_seed3",
                         "energy_seed3_shielded"}
    assert rows["energy_seed3"]["bodies"] == 21 and rows["random_seed0_7"]["bodies"] == 15
    for name, row in rows.items():
        assert row["film_shielding"] == name.endswith("_shielded")
        assert row["ends"] == "timeout", name
        assert row["full_over_bare"] == pytest.approx(
            row["full_us_per_substep"] / row["bare_us_per_substep"]), name


def test_pyloop_patches_equal_the_cores(creatures):
    for c in creatures:
        g = c.genome
        films = c.core.film_patches
        tail = c.core.tail_patches(g.tail.bend, 0.0, g.tail.spread)
        p = pyloop.plan(c).patches
        for key in ("center", "normal", "area"):
            np.testing.assert_allclose(getattr(p, key), np.concatenate([films[key], tail[key]]),
                                       rtol=0, atol=1e-15)
        np.testing.assert_array_equal(p.body, np.concatenate([films["body"], tail["body"]]))


def _aero_matches_the_cores_at_random_states(c, cfg: Config, rng: np.random.Generator) -> None:
    """pyloop.apply_aero against the core's aero_wrench at 5 random flight states."""
    params = episode_settings(cfg).aero
    m, pl, g = c.model, pyloop.plan(c), c.genome
    d = mujoco.MjData(m)
    for _ in range(5):
        d.qpos[:] = 0.0
        d.qpos[2] = 1000.0
        d.qpos[3:7] = rng.normal(size=4) / 2 + [1, 0, 0, 0]
        d.qpos[3:7] /= np.linalg.norm(d.qpos[3:7])
        d.qpos[7:] = rng.uniform(-0.5, 0.5, size=m.nq - 7)
        d.qvel[:] = rng.normal(size=m.nv) * 3
        d.qvel[:3] += [50.0, 0.0, -5.0]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        pyloop.apply_aero(m, d, params, pl)
        ref = _core.aero_wrench(c.core, d.qpos.copy(), d.qvel.copy(), params, g.tail.bend,
                                0.0, g.tail.spread)
        np.testing.assert_allclose(d.xfrc_applied, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_pyloop_aero_wrench_matches_the_cores_at_random_states(creatures):
    rng = np.random.default_rng(3)
    for c in creatures:
        _aero_matches_the_cores_at_random_states(c, Config(), rng)


def test_pyloop_spars_that_feel_air_match_the_cores():
    """aero.spar_drag: the oracle's spars (from the genome) and the core's (from
    the compiled capsules), at random states and over a 2 s flight."""
    cfg = Config()
    cfg.aero.spar_drag = True
    c = develop(random_genome(np.random.default_rng(4), cfg.genome, segments=7), cfg)
    assert len(pyloop.plan(c).cylinders) == 1 + 2 * len(c.genome.segments)
    _aero_matches_the_cores_at_random_states(c, cfg, np.random.default_rng(5))
    s = episode_settings(cfg, steps=40)
    _same(pyloop.run_episode(c, s), fly([c], s)[0], rtol=1e-6)


def _same(a, b, rtol: float) -> None:
    assert a.end_reason == b.end_reason
    assert a.steps == b.steps
    for key in ("fitness", "time_aloft", "distance_forward", "mean_speed", "mean_sink_rate",
                "mean_power_per_kg"):
        x, y = getattr(a, key), getattr(b, key)
        assert x == pytest.approx(y, rel=rtol, abs=rtol), key
    np.testing.assert_allclose(a.final_position, b.final_position, rtol=rtol, atol=rtol)


def test_pyloop_flies_like_the_cpp_loop_for_two_seconds(creatures):
    # flapping creatures are chaotic: round-off differences grow ~10x per 0.25 s,
    # from 1e-15 at the start to ~1e-8 after 2 s (and ~1e-4 after 3 s)
    s = episode_settings(Config(), steps=40)
    for c in creatures:
        _same(pyloop.run_episode(c, s), fly([c], s)[0], rtol=1e-6)


def test_pyloop_flies_like_the_cpp_loop_with_a_start_roll_rate(creatures):
    cfg = Config()
    cfg.sim.roll_rate = 0.5
    s = episode_settings(cfg, steps=40)
    for c in creatures[:2]:
        _same(pyloop.run_episode(c, s), fly([c], s)[0], rtol=1e-6)


def test_pyloop_matches_the_cpp_loops_early_ends(creatures):
    cfg = Config()
    c = creatures[0]
    low = Config()
    low.sim.altitude = 3.0  # hits the ground within a second
    ground = episode_settings(low, steps=100)
    cull = episode_settings(cfg, steps=40, cull_threshold=1e9)
    blowup = episode_settings(cfg, steps=10)
    blowup.blowup_speed = 20.0  # the start speed (50 m/s) already exceeds it
    for s, reason in ((ground, "ground"), (cull, "culled"), (blowup, "blowup")):
        py, cpp = pyloop.run_episode(c, s), fly([c], s)[0]
        assert cpp.end_reason == reason
        _same(py, cpp, rtol=1e-9)


def test_pyloop_controller_is_eq1_of_the_core():
    points = np.array([[0.3, -0.8, 0.5], [1.0, 0.0, -1.0]])
    for t in np.linspace(-0.7, 2.3, 41):
        u = pyloop.controller(points, 0.4, float(t))
        for row, value in zip(points, u, strict=True):
            assert value == pytest.approx(_core.controller(row, 0.4, float(t)), abs=1e-15)


def test_the_fourier_controller_is_the_trigonometric_interpolant_in_both_loops():
    """sim.controller = "fourier" (research option, docs/model.md "Controllers"):
    the core's and the Python loop's controllers agree, pass through every
    point, give back the sinusoid 4 points sample and eq. 1 for 2 points, and
    a 2 s flight of the core matches the Python loop's."""
    rng = np.random.default_rng(8)
    for n in range(1, 8):
        pts = rng.uniform(-0.6, 0.6, size=(3, n))
        for t in rng.uniform(-1.0, 2.0, size=20):
            want = pyloop.controller(pts, 0.37, float(t), fourier=True)
            got = [_core.fourier_controller(np.ascontiguousarray(p), 0.37, float(t)) for p in pts]
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
        for j in range(n):
            np.testing.assert_allclose(pyloop.controller(pts, 0.37, 0.37 * j / n, fourier=True),
                                       pts[:, j], atol=1e-14)
    t = np.linspace(0.0, 1.0, 50)
    sine = [_core.fourier_controller(np.array([0.1, 0.9, 0.1, -0.7]), 0.5, x) for x in t]
    np.testing.assert_allclose(sine, 0.1 + 0.8 * np.sin(4 * np.pi * t), atol=1e-14)
    two = np.array([0.3, -0.7])
    np.testing.assert_allclose([_core.fourier_controller(two, 0.5, x) for x in t],
                               [_core.controller(two, 0.5, x) for x in t], atol=1e-15)
    cfg = Config()
    cfg.sim.controller = "fourier"
    c = develop(random_genome(np.random.default_rng(4), cfg.genome, segments=7), cfg)
    assert pyloop.plan(c).fourier and c.spec.fourier_controller
    s = episode_settings(cfg, steps=40)
    _same(pyloop.run_episode(c, s), fly([c], s)[0], rtol=1e-6)
    off = fly([develop(c.genome, Config())], s)[0]
    assert off.fitness != fly([c], s)[0].fitness
