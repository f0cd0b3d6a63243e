"""Stage 2 (DESIGN.md §2.6): the brain in the C++ episode (zero weights are
stage 1, per-cycle sampling, tail every step), eq. 12 against a numpy oracle
built from the recording, the groups of eq. 13, the check time of eq. 14, and
`patagia train` / `simulate --brain` end to end (including kill -9 and
--resume for the GA and CMA-ES, and run folders from before the optimisers'
ask/tell). The optimisers themselves: tests/test_optimizers.py."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.killing import kill_midway

from patagia import _core
from patagia.model.brain import Brain, Layout
from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.model.paths import FlightPath, builtin, generation_paths, parse_paths_spec, random_path
from patagia.runs import load_brain
from patagia.sim import pyloop
from patagia.sim.develop import develop
from patagia.sim.episode import core_brain, core_path, episode_settings, fly
from patagia.sim.evaluate import PathEvaluator
from patagia.stages.stage2 import next_check_time

ALT = 1000.0


def default_core_path(path: FlightPath) -> _core.Path:
    """The C++ path of `path` under the default config (start at ALT, target 1 s ahead)."""
    return core_path(path, Config())


BACKWARDS = FlightPath("backwards", [[0.0, 0.0, 0.0], [-2000.0, 0.0, -300.0]])


def genome(seed: int, segments: int = 4):
    return random_genome(np.random.default_rng(seed), Config().genome, segments=segments)


@pytest.fixture(scope="module")
def creature():
    return develop(genome(1), Config())


@pytest.fixture(scope="module")
def layout(creature):
    return Layout.for_genome(creature.genome, 0.5)


@pytest.fixture(scope="module")
def glider():
    """The hand-made glider (examples/glider.json), developed: it flies straight
    on with zero weights."""
    from patagia.model.genome import Genome

    cfg = Config()
    root = Path(__file__).resolve().parents[1]
    g = Genome.from_dict(json.loads((root / "examples" / "glider.json").read_text()),
                         cfg.genome)
    return develop(g, cfg)


def zero_brain(layout: Layout) -> _core.Brain:
    return core_brain(layout, np.zeros(layout.n_weights))


def body_states(creature, rec) -> tuple[np.ndarray, np.ndarray]:
    """Fuselage COM position and velocity (world) of every recorded row."""
    m, d, b = creature.model, mujoco.MjData(creature.model), creature.fuselage_body
    pos, vel = [], []
    for q, v in zip(rec["qpos"], rec["qvel"], strict=True):
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        x = d.xipos[b].copy()
        pos.append(x)
        vel.append(d.cvel[b, 3:] + np.cross(d.cvel[b, :3], x - d.subtree_com[m.body_rootid[b]]))
    return np.array(pos), np.array(vel)


# -------------------------------------------------- brain in the episode
@pytest.mark.parametrize("seed", [0, 2, 3, 5])
def test_zero_weights_reproduce_stage1_bit_for_bit(seed):
    cfg = Config()
    c = develop(genome(seed), cfg)
    lay = Layout.for_genome(c.genome, 1.0)
    s = episode_settings(cfg, steps=150, record=True)
    stage1 = fly([c], s)[0]
    straight, left = fly([c, c], s, 2, [zero_brain(lay)] * 2,
                         [default_core_path(builtin("straight")),
                          default_core_path(builtin("left"))])
    for r in (straight, left):
        for key in ("qpos", "qvel", "target", "time", "energy"):
            assert np.array_equal(stage1.recording[key], r.recording[key]), key
        assert r.fitness == stage1.fitness and r.time_aloft == stage1.time_aloft
        assert r.end_reason == stage1.end_reason == "timeout"
        assert np.all(r.recording["outputs"] == 0.0)
    # both paths start with the same straight leg, longer than this flight: the same
    # progress along it, the same score
    assert straight.completion * builtin("straight").length == pytest.approx(
        left.completion * builtin("left").length, rel=1e-12)
    assert straight.path_fitness == pytest.approx(left.path_fitness, rel=1e-12)


def _cycle_targets(creature, s, outputs: np.ndarray, rows: int,
                   first_cycle_from_network: bool) -> np.ndarray:
    """Joint targets at the last substep of each control step, replaying the
    schedule: s, p, D sampled from the network at each cycle start and held;
    q_target = (1 + s)·amplitude·U(t'), t' the time warp within the cycle."""
    pl = pyloop.plan(creature)
    g = Config().genome
    nu, h = len(pl.amplitude), creature.model.opt.timestep
    cycle, start, t = pl.cycle, 0.0, 0.0
    held = np.zeros(2 * nu)
    if first_cycle_from_network:
        out = outputs[1]
        held = out[:2 * nu].copy()
        cycle = float(np.clip(pl.cycle + out[2 * nu + 3] * 0.5 * (g.cycle[1] - g.cycle[0]),
                              *g.cycle))
    expected = [np.zeros(nu)]
    for step in range(rows - 1):
        out = outputs[step + 1]  # computed at the start of this step
        for k in range(s.substeps):
            while t >= start + cycle:
                start += cycle
                held = out[:2 * nu].copy()
                cycle = float(np.clip(pl.cycle + out[2 * nu + 3] * 0.5 *
                                      (g.cycle[1] - g.cycle[0]), *g.cycle))
            tau = t - start
            tgt = np.array([(1.0 + held[2 * j]) * pl.amplitude[j] * _core.controller(
                pl.points[j], cycle, _core.time_warp(tau, held[2 * j + 1], cycle))
                for j in range(nu)])
            t = (step * s.substeps + k + 1) * h
        expected.append(tgt)
    return np.array(expected)


@pytest.fixture(scope="module")
def warped_flight(creature, layout):
    cfg = Config()
    w = np.random.default_rng(0).normal(0.0, 0.3, layout.n_weights)
    s = episode_settings(cfg, steps=60, record=True)
    r = fly([creature], s, 1, [core_brain(layout, w)], [default_core_path(builtin("left"))])[0]
    assert r.end_reason == "timeout"
    return s, r


def test_scaling_phase_and_duration_are_sampled_per_cycle(creature, warped_flight):
    s, r = warped_flight
    rec = r.recording
    nu = len(creature.joint_names)
    d_out = rec["outputs"][1:, 2 * nu + 3]
    assert np.ptp(d_out) > 0.01 and np.abs(rec["outputs"][1:, :2 * nu]).max() > 0.1
    # a schedule that skipped the network in the first cycle would differ
    skipped = _cycle_targets(creature, s, rec["outputs"], len(rec["time"]), False)
    assert np.abs(rec["target"] - skipped).max() > 1e-3


def test_first_cycle_samples_the_network_too(creature, warped_flight):
    s, r = warped_flight
    rec = r.recording
    expected = _cycle_targets(creature, s, rec["outputs"], len(rec["time"]), True)
    np.testing.assert_allclose(rec["target"], expected, rtol=0, atol=1e-12)


def test_tail_outputs_act_from_the_first_control_step(creature, layout):
    """A network that drives only the tail (bias → hidden → tail bend) changes the
    flight in the first control step, long before the first cycle ends, while the
    wing targets stay those of stage 1."""
    cfg = Config()
    n = layout.n_dofs
    for out_index in (2 * n, 2 * n + 1, 2 * n + 2):  # bend, twist, spread
        w1 = np.zeros((layout.n_hidden, layout.n_in))
        w1[:, -1] = 1.0  # bias only
        w2 = np.zeros((layout.n_out, layout.n_hidden))
        w2[out_index] = 0.5
        b = core_brain(layout, np.concatenate([w1.ravel(), w2.ravel()]))
        s = episode_settings(cfg, steps=3, record=True)
        straight = default_core_path(builtin("straight"))
        base = fly([creature], s, 1, [zero_brain(layout)], [straight])[0]
        tail = fly([creature], s, 1, [b], [straight])[0]
        assert np.array_equal(base.recording["target"], tail.recording["target"])
        assert np.array_equal(base.recording["qpos"][0], tail.recording["qpos"][0])
        assert not np.array_equal(base.recording["qpos"][1], tail.recording["qpos"][1])
    assert creature.genome.cycle > cfg.sim.control_dt  # row 1 is inside the first cycle


# --------------------------------------------------------------- eq. 12
def _closest(world: np.ndarray, x: np.ndarray) -> tuple[float, int, float]:
    """Global closest point (distance, segment, arc) — the oracle for a path that
    does not come back near itself."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(world, axis=0), axis=1))])
    best = (np.inf, 0, 0.0)
    for i in range(len(world) - 1):
        a, b = world[i], world[i + 1]
        f = float(np.clip(np.dot(x - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0))
        d = float(np.linalg.norm(x - (a + f * (b - a))))
        if d < best[0]:
            best = (d, i, arc[i] + f * (arc[i + 1] - arc[i]))
    return best


@pytest.mark.parametrize("name,weights", [("left", 0.0), ("course", 0.0), ("left", 0.3)])
def test_path_fitness_equals_eq12_from_the_recording(creature, layout, name, weights):
    cfg = Config()
    st2 = cfg.stage2
    path = builtin(name)
    world = path.world(ALT)
    w = np.random.default_rng(1).normal(0.0, weights, layout.n_weights)
    s = episode_settings(cfg, steps=80, record=True)
    r = fly([creature], s, 1, [core_brain(layout, w)], [default_core_path(path)])[0]
    assert r.group == "survivor" and r.end_reason == "timeout"
    rec = r.recording
    pos, vel = body_states(creature, rec)
    dt = cfg.sim.control_dt
    f, dists, reached = 0.0, [], 0.0
    for k in range(1, len(pos)):
        d, seg, arc = _closest(world, pos[k])
        direction = (world[seg + 1] - world[seg]) / np.linalg.norm(world[seg + 1] - world[seg])
        # the recorded target: s* + max(L_min, |v| τ) along the path
        ahead = max(st2.target_min, np.linalg.norm(vel[k]) * st2.target_time)
        np.testing.assert_allclose(rec["path_target"][k], default_core_path(path).at(arc + ahead),
                                   rtol=0, atol=1e-9)
        to_target = rec["path_target"][k] - pos[k]
        a_t = np.dot((vel[k] - vel[k - 1]) / dt, to_target / np.linalg.norm(to_target))
        f += (st2.k1 * d - st2.k2 * np.dot(vel[k], direction) - st2.k3 * a_t) * dt
        dists.append(d)
        if d <= st2.reach_distance:
            reached = max(reached, arc)
    assert r.path_fitness == pytest.approx(f, rel=1e-10, abs=1e-9)
    assert r.mean_path_distance == pytest.approx(np.mean(dists), rel=1e-10)
    assert r.max_path_distance == pytest.approx(max(dists), rel=1e-10)
    assert r.completion == pytest.approx(reached / path.length, rel=1e-10)
    assert 0.0 < r.completion < 1.0


def test_completion_counts_only_the_path_passed_close_by(glider):
    """The hand-made glider flies straight on with zero weights; on 'left' the path
    turns away after 600 m. Completion counts the arc passed within reach_distance
    of the path, not the progress of the nearest point while flying elsewhere."""
    cfg = Config()
    c = glider
    lay = Layout.for_genome(c.genome, 0.1)
    path = builtin("left")
    s = episode_settings(cfg, steps=1600)
    s.check_time = 0.0
    near = fly([c], s, 1, [zero_brain(lay)], [default_core_path(path)])[0]
    s.reach_distance = 1e9
    anywhere = fly([c], s, 1, [zero_brain(lay)], [default_core_path(path)])[0]
    assert near.end_reason == anywhere.end_reason == "timeout"
    assert near.mean_path_distance == anywhere.mean_path_distance > 100.0
    straight_leg = 600.0 / path.length
    assert 0.0 < near.completion < straight_leg
    assert anywhere.completion > straight_leg + 0.15  # the nearest point ran on


def test_a_flight_ends_when_its_path_is_done(glider):
    """The glider with zero weights flies straight on; on a 200 m path its flight
    ends at the first step whose closest point is the path's end, and is the
    same flight as the fixed-period one up to there."""
    cfg = Config()
    c = glider
    z = zero_brain(Layout.for_genome(c.genome, 0.1))
    short = FlightPath("short", [[0.0, 0.0, 0.0], [200.0, 0.0, -30.0]])  # its glide slope
    world = short.world(ALT)
    s = episode_settings(cfg, steps=300, record=True)
    s.speed = 27.0  # its trim speed: no phugoid
    assert cfg.stage2.end_at_path_end and s.end_at_path_end
    done = fly([c], s, 1, [z], [default_core_path(short)])[0]
    s.end_at_path_end = False
    on = fly([c], s, 1, [z], [default_core_path(short)])[0]
    assert on.end_reason == "timeout" and on.steps == 300
    assert done.end_reason == "path_end" and 50 < done.steps < 300
    assert done.group == "survivor" and done.completion == 1.0
    n = len(done.recording["qpos"])
    np.testing.assert_array_equal(done.recording["qpos"], on.recording["qpos"][:n])
    pos, _ = body_states(c, done.recording)
    arcs = [_closest(world, x)[2] for x in pos]
    assert arcs[-1] == pytest.approx(short.length) and arcs[-2] < short.length - 1e-6
    # flying on past the end only adds the distance to the end point
    assert on.mean_path_distance > done.mean_path_distance
    assert on.max_path_distance > 3 * done.max_path_distance


def test_fitness_signs_closer_and_faster_is_better(creature, layout):
    cfg = Config()
    z = zero_brain(layout)
    on = builtin("straight")
    off = FlightPath("offset", on.waypoints + [0.0, 30.0, 0.0])
    s = episode_settings(cfg, steps=100)
    near, far = fly([creature] * 2, s, 1, [z, z], [default_core_path(on), default_core_path(off)])
    assert far.mean_path_distance > near.mean_path_distance + 10
    assert far.path_fitness > near.path_fitness  # the same flight, farther away: worse
    # distance term alone: f = k1 ∫ d dt > 0, and the offset one is larger
    s.k2 = s.k3 = 0.0
    near1, far1 = fly([creature] * 2, s, 1, [z, z], [default_core_path(on), default_core_path(off)])
    assert 0.0 < near1.path_fitness < far1.path_fitness
    assert near1.path_fitness == pytest.approx(near1.mean_path_distance * 100 * 0.05)
    # speed term alone: f = −k2 ∫ v_t dt ≈ −k2 · progress; a faster push goes farther
    progress = []
    for speed in (30.0, 50.0, 70.0):
        s = episode_settings(cfg, steps=100)
        s.k1 = s.k3 = 0.0
        s.speed = speed
        s.reach_distance = 1e9  # completion as the nearest point's progress
        r = fly([creature], s, 1, [z], [default_core_path(on)])[0]
        assert r.path_fitness == pytest.approx(-s.k2 * r.completion * on.length, rel=0.05)
        progress.append(r.path_fitness)
    assert progress[0] > progress[1] > progress[2]
    # flying the wrong way is worse than flying the right way
    s = episode_settings(cfg, steps=100)
    fwd, back = fly([creature] * 2, s, 1, [z, z],
                    [default_core_path(on), default_core_path(BACKWARDS)])
    assert back.path_fitness > fwd.path_fitness


# --------------------------------------------------------------- eq. 13
def _blowup_config() -> Config:
    cfg = Config()
    # air a thousand times too dense on joints without armature: the explicit
    # aerodynamic forces and the free wing chains outrun the substep at once
    # (stiff servos no longer do: the servo law is solved at the substep's end)
    cfg.set("aero.rho", 1000.0)
    cfg.set("servo.armature", 0.0)
    return cfg


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_huge_servo_gains_blow_up_reliably(seed):
    cfg = _blowup_config()
    c = develop(genome(seed), cfg)
    lay = Layout.for_genome(c.genome, 0.5)
    r = fly([c], episode_settings(cfg, steps=50), 1, [zero_brain(lay)],
            [default_core_path(builtin("straight"))])[0]
    assert r.end_reason == "blowup" and r.group == "blowup" and r.error == ""
    assert r.path_fitness == cfg.stage2.penalty_blowup  # Q + mean over 0 sound steps


def test_heading_failure_is_p_plus_mean_and_only_before_check_time(creature, layout):
    cfg = Config()
    z = zero_brain(layout)
    s = episode_settings(cfg, steps=40)
    s.check_time = 0.0  # never checked: flies on as a (bad) survivor
    free = fly([creature], s, 1, [z], [default_core_path(BACKWARDS)])[0]
    assert free.group == "survivor" and not free.heading_failure and free.steps == 40
    s.check_time = 0.01  # shorter than one control step: still never checked
    assert fly([creature], s, 1, [z], [default_core_path(BACKWARDS)])[0].group == "survivor"
    s.check_time = 1.0
    assert cfg.stage2.abort_heading_failures is False and not s.abort_on_heading_failure
    s.abort_on_heading_failure = True  # the cheap option: end the flight at the failure
    caught = fly([creature], s, 1, [z], [default_core_path(BACKWARDS)])[0]
    assert caught.group == "heading_failure" and caught.heading_failure
    assert caught.end_reason == "culled" and caught.steps == 1  # aborted at once
    s.abort_on_heading_failure = False  # the default: fly on, P + the mean of the integral
    flown = fly([creature], s, 1, [z], [default_core_path(BACKWARDS)])[0]
    assert flown.group == "heading_failure" and flown.steps == 40
    assert flown.path_fitness == pytest.approx(
        s.penalty_heading + free.path_fitness / (40 * cfg.sim.control_dt), rel=1e-12)
    # the right way round there is nothing to catch
    ok = fly([creature], s, 1, [z], [default_core_path(builtin("straight"))])[0]
    assert ok.group == "survivor" and not ok.heading_failure


def test_hitting_the_ground_is_a_heading_failure():
    cfg = Config()
    cfg.set("sim.altitude", 3.0)
    c = develop(genome(1), cfg)
    lay = Layout.for_genome(c.genome, 0.5)
    r = fly([c], episode_settings(cfg, steps=200), 1, [zero_brain(lay)],
            [core_path(builtin("straight"), cfg)])[0]
    assert r.end_reason == "ground" and r.group == "heading_failure"
    assert cfg.stage2.penalty_heading - 1e4 < r.path_fitness < cfg.stage2.penalty_blowup - 1e5


def test_groups_order_survivors_heading_failures_blowups(creature, layout):
    cfg = Config()
    cfg.stage2.steps = 60
    trainer = PathEvaluator(cfg, creature.genome, 2)
    rng = np.random.default_rng(3)
    pop = [np.zeros(trainer.layout.n_weights)] + \
        [rng.normal(0.0, 0.1, trainer.layout.n_weights) for _ in range(3)]
    good, _ = trainer.evaluate(pop, [builtin("straight")], check_time=3.0)
    bad, _ = trainer.evaluate(pop, [BACKWARDS], check_time=3.0)
    both, _ = trainer.evaluate(pop, [builtin("straight"), BACKWARDS], check_time=3.0)
    boom_cfg = _blowup_config()
    boom_cfg.stage2.steps = 60
    boom, _ = PathEvaluator(boom_cfg, creature.genome, 2).evaluate(pop, [builtin("straight")],
                                                             check_time=3.0)
    assert good.groups == ["survivor"] * 4
    assert bad.groups == ["heading_failure"] * 4
    assert both.groups == ["heading_failure"] * 4  # the worst group over the paths
    assert boom.groups == ["blowup"] * 4
    np.testing.assert_allclose(both.fitness, (good.fitness + bad.fitness) / 2, rtol=1e-12)
    assert good.fitness.max() < bad.fitness.min() <= bad.fitness.max() < boom.fitness.min()
    assert np.all(good.fitness < 1e5)


# --------------------------------------------------------------- eq. 14
@settings(max_examples=300, deadline=None)
@given(alpha=st.floats(0.0, 1.0), period=st.floats(0.1, 200.0),
       population=st.integers(1, 400), data=st.data())
def test_check_time_never_decreases_and_follows_eq14(alpha, period, population, data):
    survivors = data.draw(st.lists(st.integers(0, population), min_size=1, max_size=20))
    tc = alpha * period  # the start: a fraction α of the full duration
    for s in survivors:
        new = next_check_time(tc, s, population, period, alpha)
        eq14 = period * ((1.0 - alpha) * s / population + alpha)
        assert new >= tc
        assert new == max(tc, eq14)
        assert alpha * period - 1e-9 <= new <= period + 1e-9
        tc = new


def test_check_time_examples():
    assert next_check_time(2.5, 100, 200, 10.0, 0.25) == pytest.approx(10 * (0.75 * 0.5 + 0.25))
    assert next_check_time(9.0, 0, 200, 10.0, 0.25) == 9.0  # never decreasing
    assert next_check_time(0.0, 200, 200, 10.0, 0.25) == 10.0  # everyone survives: all of ζ
    assert next_check_time(10.0, 0, 200, 10.0, 1.0) == 10.0   # α = 1: fixed at ζ


def test_generation_paths():
    cfg = Config()
    assert [p.name for p in generation_paths("left", cfg, 0, 3)] == ["left"]
    g0 = generation_paths("random:3", cfg, 7, 0)
    assert len(g0) == 3
    again = generation_paths("random:3", cfg, 7, 0)
    assert all(np.array_equal(p.waypoints, q.waypoints) for p, q in zip(g0, again, strict=True))
    g1 = generation_paths("random:3", cfg, 7, 1)
    assert not np.array_equal(g0[0].waypoints, g1[0].waypoints)
    assert not np.array_equal(g0[0].waypoints, g0[1].waypoints)
    assert isinstance(random_path(np.random.default_rng(0)), FlightPath)
    assert parse_paths_spec("random:2") == "random:2"


# ------------------------------------------------------------ train (CLI)
CLI = [sys.executable, "-m", "patagia.cli"]
TINY = ["--set", "stage2.population=10", "--set", "stage2.generations=5",
        "--set", "stage2.steps=100", "--set", "stage2.hidden_ratio=0.2"]


def _train_cmd(genome_file: Path, out: Path, *extra: str) -> list[str]:
    # the paper's settings (Table 1): what these tests pin is the paper's GA and CMA-ES
    # over the whole network; the default preset's search is tests/test_pipeline.py's
    return [*CLI, "train", "--creature", str(genome_file), "--path", "straight", "--out",
            str(out), "--quiet", "--workers", "2", "--preset", "paper", *TINY, *extra]


def _history(run: Path) -> list[dict[str, str]]:
    with open(run / "history.csv", newline="") as f:
        return list(csv.DictReader(f))


def _without_seconds(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


@pytest.fixture(scope="module")
def genome_file(tmp_path_factory, creature) -> Path:
    f = tmp_path_factory.mktemp("creature") / "g.json"
    f.write_text(creature.genome.to_json())
    return f


@pytest.fixture(scope="module")
def ga_run(tmp_path_factory, genome_file) -> Path:
    """GA with a fixed check time (α = 1): a stationary objective."""
    out = tmp_path_factory.mktemp("ga") / "run"
    done = subprocess.run(_train_cmd(genome_file, out, "--set", "stage2.check_alpha=1.0"),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "best path fitness" in done.stdout
    return out


@pytest.fixture(scope="module")
def cmaes_run(tmp_path_factory, genome_file) -> Path:
    """CMA-ES with the default check time (α = 0.25, growing with the survivors)."""
    out = tmp_path_factory.mktemp("cmaes") / "run"
    done = subprocess.run(_train_cmd(genome_file, out, "--optimizer", "cmaes"),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return out


def _run_trainer(run: Path) -> tuple[PathEvaluator, float]:
    from patagia.stages.stage2 import _read_toml

    cfg = Config.from_dict(_read_toml(run / "config.toml"))
    brain = Brain.load(run / "best.json")
    return PathEvaluator(cfg, brain.genome, 2), cfg.stage2.steps * cfg.sim.control_dt


def test_train_ga_never_loses_its_best_on_a_stationary_objective(ga_run):
    rows = _history(ga_run)
    assert [int(r["generation"]) for r in rows] == [0, 1, 2, 3, 4]
    best = [float(r["best"]) for r in rows]
    period = 100 * 0.05
    assert all(float(r["check_time"]) == period for r in rows)
    # elites are re-evaluated on the same objective: the best never gets worse
    assert all(b1 <= b0 for b0, b1 in zip(best, best[1:], strict=False))
    trainer, _ = _run_trainer(ga_run)
    brain = Brain.load(ga_run / "best.json")
    assert brain.layout == trainer.layout
    zero = np.zeros(trainer.layout.n_weights)
    ev, _ = trainer.evaluate([brain.weights, zero], [builtin("straight")], period)
    # best.json is the run's best, and flies to exactly the recorded fitness
    assert ev.fitness[0] == min(best) == best[-1]
    # ... which is no worse than the stage-1 gait (zero weights) scored the same way
    assert ev.fitness[0] <= ev.fitness[1]
    assert ev.groups[0] == "survivor"
    assert len(list((ga_run / "generations").glob("gen_*.json"))) == 5
    assert (ga_run / "best.xml").read_text().startswith("<mujoco")


def test_a_short_train_run_improves_on_its_first_generation_and_on_the_stage1_gait(tmp_path):
    """The hand-made glider learns something of a left turn in 60 evaluations: the
    best fitness falls over the generations, and the best brain beats the zero brain
    (the stage-1 gait, which flies straight on) on the same objective."""
    glider = Path(__file__).resolve().parent.parent / "examples" / "glider.json"
    out = tmp_path / "run"
    done = subprocess.run(
        [*CLI, "train", "--creature", str(glider), "--path", "left", "--out", str(out),
         "--quiet", "--workers", "2", "--seed", "1", "--preset", "paper",
         "--set", "stage2.population=10",
         "--set", "stage2.generations=6", "--set", "stage2.steps=600",
         "--set", "stage2.check_alpha=1.0", "--set", "stage2.hidden_ratio=0.2"],
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    best = [float(r["best"]) for r in _history(out)]
    assert all(b1 <= b0 for b0, b1 in zip(best, best[1:], strict=False))
    assert best[-1] < best[0] - 10.0  # eq. 12 integrates over 30 s: tens, not rounding
    trainer, check = _run_trainer(out)
    brain = Brain.load(out / "best.json")
    zero = np.zeros(trainer.layout.n_weights)
    ev, _ = trainer.evaluate([brain.weights, zero], [builtin("left")], check)
    assert ev.fitness[0] == best[-1]
    assert ev.fitness[0] < ev.fitness[1]


def test_train_check_time_follows_eq14(cmaes_run):
    rows = _history(cmaes_run)
    period, alpha = 100 * 0.05, 0.25
    tc = [float(r["check_time"]) for r in rows]
    assert tc[0] == alpha * period
    for g in range(len(rows) - 1):
        s = int(rows[g]["survivors"])
        assert tc[g + 1] == next_check_time(tc[g], s, 10, period, alpha)
        assert tc[g + 1] >= tc[g]
    for r in rows:
        assert int(r["survivors"]) + int(r["heading_failures"]) + int(r["blowups"]) == 10
    # CMA-ES best.json is the best of the generations flown under the final check time
    # (a best scored under an earlier, weaker check may fail the stricter one),
    # re-evaluated at its generation's check time
    best = [float(r["best"]) for r in rows]
    first = max(g for g in range(len(rows)) if g == 0 or tc[g] > tc[g - 1])
    g = first + int(np.argmin(best[first:]))
    trainer, _ = _run_trainer(cmaes_run)
    ev, _ = trainer.evaluate([Brain.load(cmaes_run / "best.json").weights],
                             [builtin("straight")], tc[g])
    assert ev.fitness[0] == best[g]


@pytest.mark.parametrize("optimizer", ["ga", "cmaes"])
def test_resume_after_kill_equals_uninterrupted(tmp_path, genome_file, ga_run, cmaes_run,
                                                optimizer):
    full = ga_run if optimizer == "ga" else cmaes_run
    extra = ["--set", "stage2.check_alpha=1.0"] if optimizer == "ga" else \
        ["--optimizer", "cmaes"]
    out = tmp_path / "run"
    reached = kill_midway(_train_cmd(genome_file, out, *extra), out, after=2)
    assert 2 <= reached < 5
    done = subprocess.run([*CLI, "train", "--out", str(out), "--resume", "--quiet",
                           "--workers", "1"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert _without_seconds(_history(out)) == _without_seconds(_history(full))
    assert json.loads((out / "best.json").read_text()) == \
        json.loads((full / "best.json").read_text())
    for g in range(5):
        name = f"generations/gen_{g:04d}.json"
        assert (out / name).read_text() == (full / name).read_text(), name


def test_resume_refuses_config_changes_but_not_the_runs_own_settings(ga_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(ga_run, run)

    def resume(*extra):
        return subprocess.run([*CLI, "train", "--out", str(run), "--resume", "--quiet",
                               "--workers", "1", *extra], capture_output=True, text=True,
                              timeout=120)

    saved = Config.load(run / "config.toml")
    done = resume("--set", f"stage2.population={saved.stage2.population + 1}")
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"patagia: --set 'stage2.population={saved.stage2.population + 1}': the run has "
        f"stage2.population = {saved.stage2.population}; --resume continues with the run's "
        "saved config.toml (drop it, or start a new run)"]
    done = resume("--optimizer", "cmaes")
    assert done.returncode == 2 and "--optimizer cmaes: the run has stage2.optimizer = 'ga'" \
        in done.stderr
    assert resume("--config", str(run / "config.toml")).returncode == 2
    before = (run / "history.csv").read_text()
    # the command line the run was started with, plus --resume: the run is complete
    done = resume("--set", f"stage2.population={saved.stage2.population}",
                  "--optimizer", "ga")
    assert done.returncode == 0, done.stderr
    assert (run / "history.csv").read_text() == before


# ---------------------------------------------------------- simulate (CLI)
def test_simulate_with_brain_prints_path_metrics(ga_run, genome_file, creature):
    done = subprocess.run([*CLI, "simulate", str(genome_file), "--brain", str(ga_run),
                           "--path", "course", "--seconds", "4", "--json"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    m = json.loads(done.stdout)
    for key in ("path_fitness", "group", "mean_path_distance", "max_path_distance",
                "completion", "heading_failure", "fitness", "time_aloft", "steps"):
        assert key in m, key
    assert m["steps"] == 80
    assert m["group"] in ("survivor", "heading_failure", "blowup")
    assert 0.0 < m["completion"] < 1.0
    assert 0.0 <= m["mean_path_distance"] <= m["max_path_distance"]
    # the same flight in process: heading checked all along, never aborted
    cfg = Config()
    brain = load_brain(str(ga_run), cfg)
    s = episode_settings(cfg, steps=80)
    s.check_time = 80 * 0.05
    s.abort_on_heading_failure = False
    r = fly([creature], s, 1, [core_brain(brain.layout, brain.weights)],
            [default_core_path(builtin("course"))])[0]
    assert m["path_fitness"] == r.path_fitness and m["completion"] == r.completion
    # a brain file works as well as its run folder
    done2 = subprocess.run([*CLI, "simulate", str(genome_file), "--brain",
                            str(ga_run / "best.json"), "--path", "course", "--seconds", "4",
                            "--json"], capture_output=True, text=True, timeout=60)
    assert json.loads(done2.stdout) == m


def test_simulate_refuses_a_brain_for_another_creature(tmp_path, ga_run):
    other = tmp_path / "other.json"
    other.write_text(genome(9).to_json())
    cases = [
        ([str(other), "--brain", str(ga_run), "--path", "course"], "another creature"),
        ([str(other), "--brain", str(ga_run)], "go together"),
        ([str(other), "--brain", str(tmp_path / "nope.json"), "--path", "course"],
         "no such brain"),
        ([str(other), "--brain", str(other), "--path", "course"], "format must be"),
    ]
    for args, message in cases:
        done = subprocess.run([*CLI, "simulate", *args, "--seconds", "1", "--json"],
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2, (args, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], (args, lines)


def test_random_paths_training_is_the_same_at_any_worker_count(tmp_path, creature):
    from patagia.stages.stage2 import train

    def run(workers: int, out: str) -> tuple[list[dict[str, str]], dict]:
        cfg = Config()
        for key, value in (("population", 6), ("generations", 2), ("steps", 60),
                           ("hidden_ratio", 0.2)):
            cfg.set(f"stage2.{key}", value)
        summary = train(cfg, creature.genome, "random:2", str(tmp_path / out), seed=4,
                        workers=workers, progress=False)
        assert summary["generations"] == 2
        return _history(tmp_path / out), json.loads((tmp_path / out / "best.json").read_text())

    h1, b1 = run(1, "one")
    h2, b2 = run(2, "two")
    assert _without_seconds(h1) == _without_seconds(h2)
    assert b1 == b2


def test_train_ga_gives_the_same_run_whatever_the_cpus_numerical_kernels(
        ga_run, genome_file, tmp_path, other_kernels_env):
    """The GA's run, not CMA-ES's: the cma package's linear algebra goes through
    the BLAS, whose kernel is picked for the CPU (docs/model.md, Reproducibility)."""
    out = tmp_path / "other"
    done = subprocess.run(_train_cmd(genome_file, out, "--set", "stage2.check_alpha=1.0"),
                          capture_output=True, text=True, timeout=120, env=other_kernels_env)
    assert done.returncode == 0, done.stderr
    assert _without_seconds(_history(out)) == _without_seconds(_history(ga_run))
    assert (out / "best.json").read_text() == (ga_run / "best.json").read_text()


# --------------------------------------- the GA's settings and old run folders
BREEDING = {"elite": 0.5, "copy": 0.2, "crossover": 0.2, "graft": 0.5, "random": 0.1,
            "tournament": 0.6}


def _small(optimizer: str = "ga", generations: int = 4, **stage2) -> Config:
    cfg = Config()
    for key, value in (("population", 6), ("generations", generations), ("steps", 60),
                       ("hidden_ratio", 0.2), ("optimizer", optimizer), *stage2.items()):
        cfg.set(f"stage2.{key}", value)
    return cfg


def test_stage2_breeds_with_its_own_section_not_stage1s():
    """stage2.elite ... stage2.tournament (defaults: ga.*'s) are the stage-2 GA's
    breeding; ga.* is stage 1's alone; the four kinds must sum to 1."""
    from patagia.search.ga import Breeding
    from patagia.stages.stage2 import make_optimizer

    cfg = Config()
    assert Breeding.from_config(cfg.stage2) == Breeding.from_config(cfg.ga) == Breeding()
    for key, value in BREEDING.items():
        cfg.set(f"stage2.{key}", value)
    cfg.set("ga.elite", 0.0)
    opt = make_optimizer(cfg.stage2, np.zeros(4), seed=0)
    assert opt.breeding == Breeding(**BREEDING)
    bad = Config()
    with pytest.raises(ValueError, match=r"stage2.copy \+ stage2.crossover \+ stage2.graft "
                                         r"\+ stage2.random = 1.2, expected 1"):
        bad.apply_overrides(["stage2.copy=0.5"])


def _as_before_ask_tell(run: Path, generations: int) -> None:
    """Make `run` look as the driver wrote it before the optimisers had ask/tell
    and [stage2] its breeding keys: the breeding in [ga], the optimiser's state
    at the checkpoint's top level; and let it go on to `generations`."""
    import tomli_w

    from patagia.runs import RunDir
    from patagia.stages.stage2 import BREEDING_KEYS, STAGE, _read_toml

    doc = _read_toml(run / "config.toml")
    for key in BREEDING_KEYS:
        doc["ga"][key] = doc["stage2"].pop(key)
    doc["stage2"]["generations"] = generations
    (run / "config.toml").write_text(tomli_w.dumps(doc))
    folder = RunDir.open(run, STAGE)
    ckpt, _ = folder.read_checkpoint(STAGE)
    opt = ckpt["optimizer"]
    seed = json.loads((run / "train.json").read_text())["seed"]
    folder.write_checkpoint(STAGE, {
        "generation": ckpt["generation"], "check_time": ckpt["check_time"],
        "history": ckpt["history"],
        "rng": opt.get("rng", np.random.default_rng(seed).bit_generator.state),
        "population": opt.get("population", []), "fitness_log": opt.get("fitness_log", []),
        "best_weights": opt["best_x"], "best_fitness": opt["best_f"],
        "best_stale": opt["best_stale"]})


@pytest.mark.parametrize("optimizer", ["ga", "cmaes"])
def test_a_run_folder_from_before_ask_tell_resumes_as_it_was_started(tmp_path, creature,
                                                                      optimizer):
    """A run folder whose config.toml has no [stage2] breeding keys bred with
    [ga]'s, and whose checkpoint keeps the optimiser's state at its top level:
    resumed, it finishes as the run that never stopped."""
    from patagia.stages.stage2 import train

    def run(out: str, generations: int, resume: bool = False) -> dict:
        return train(_small(optimizer, generations, **BREEDING), creature.genome, "straight",
                     str(tmp_path / out), seed=2, workers=2, progress=False, resume=resume)

    full = run("full", 4)
    run("old", 2)
    _as_before_ask_tell(tmp_path / "old", 4)
    resumed = run("old", 4, resume=True)
    assert _without_seconds(_history(tmp_path / "old")) == \
        _without_seconds(_history(tmp_path / "full"))
    assert resumed["best_fitness"] == full["best_fitness"]
    # the same brain; the config it carries has the old folder's [ga] section
    old_brain, full_brain = (json.loads((tmp_path / r / "best.json").read_text())
                             for r in ("old", "full"))
    assert old_brain["config"]["stage2"] == full_brain["config"]["stage2"]
    assert {k: v for k, v in old_brain.items() if k != "config"} == \
        {k: v for k, v in full_brain.items() if k != "config"}
    if optimizer == "ga":  # and the breeding keys matter: the default ones breed another run
        other = train(_small(optimizer, 4), creature.genome, "straight",
                      str(tmp_path / "default"), seed=2, workers=2, progress=False)
        assert [h["mean"] for h in other["history"]] != [h["mean"] for h in full["history"]]


def test_train_refuses_an_existing_run_folder_unless_overwrite(genome_file, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    cmd = _train_cmd(genome_file, out, "--set", "stage2.generations=1")
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "--overwrite" in done.stderr
    done = subprocess.run([*cmd, "--overwrite"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert (out / "notes.txt").read_text() == "mine"  # only a run's own files are removed
    assert len(_history(out)) == 1


# ------------------------------------------------------- warm start (--init)
@pytest.mark.parametrize("optimizer", ["ga", "cmaes"])
def test_init_starts_from_the_given_brain(tmp_path, genome_file, ga_run, optimizer):
    """--init BRAIN: the GA's first individual is that brain, so generation 0's
    best is at least as good as it; CMA-ES's mean starts there; the start
    travels in train.json, so the run resumes the same."""
    from patagia.search.cmaes import CMAES

    start = Brain.load(ga_run / "best.json")
    out = tmp_path / optimizer
    done = subprocess.run(_train_cmd(genome_file, out, "--optimizer", optimizer, "--init",
                                     str(ga_run), "--set", "stage2.generations=1",
                                     "--set", "stage2.check_alpha=1.0"),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    meta = json.loads((out / "train.json").read_text())
    assert meta["init"] == start.weights.tolist()
    trainer, period = _run_trainer(out)
    ev, _ = trainer.evaluate([start.weights], [builtin("straight")], period)
    gen0 = float(_history(out)[0]["best"])
    if optimizer == "ga":
        assert gen0 <= ev.fitness[0]
    else:
        cfg = Config()
        es = CMAES(start.weights, cfg.stage2.cmaes_sigma, cfg.stage2.population, 0)
        assert np.array_equal(es.mean, start.weights)
    # a brain of another creature, or of another layout, is refused in one line
    other = tmp_path / "other.json"
    other.write_text(genome(9).to_json())
    for creature_file, extra, message in [
            (other, [], "another creature"),
            (genome_file, ["--set", "stage2.hidden_ratio=0.4"], "hidden neurons")]:
        done = subprocess.run(_train_cmd(creature_file, tmp_path / "refused", "--init",
                                         str(ga_run), *extra),
                              capture_output=True, text=True, timeout=60)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1 and message in lines[0], lines
        assert not (tmp_path / "refused").exists()


def test_resume_after_kill_with_init_equals_uninterrupted(tmp_path, genome_file, ga_run):
    # CMA-ES replays its generations from the initial mean: it must come back from train.json
    extra = ["--optimizer", "cmaes", "--init", str(ga_run)]
    full = tmp_path / "full"
    done = subprocess.run(_train_cmd(genome_file, full, *extra), capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    out = tmp_path / "run"
    reached = kill_midway(_train_cmd(genome_file, out, *extra), out, after=2)
    assert 2 <= reached < 5
    done = subprocess.run([*CLI, "train", "--out", str(out), "--resume", "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert _without_seconds(_history(out)) == _without_seconds(_history(full))
    assert (out / "best.json").read_text() == (full / "best.json").read_text()


def test_simulate_flies_a_brain_with_the_config_it_was_trained_under(tmp_path, genome_file,
                                                                    creature):
    """A brain trained with `--set stage2.gyro=gravity` reads the down direction:
    `simulate --brain RUN` (or a brain file in RUN) takes RUN's config.toml, so
    it flies as trained without repeating the --set."""
    out = tmp_path / "gravity"
    done = subprocess.run(_train_cmd(genome_file, out, "--set", "stage2.gyro=gravity",
                                     "--set", "stage2.generations=1"),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    # a brain that reads its gyro inputs, written into the run as its best
    trained = Brain.load(out / "best.json")
    weights = np.random.default_rng(0).normal(0.0, 1.0, trained.layout.n_weights)
    brain = Brain(trained.genome, trained.layout, weights)
    brain.save(out / "best.json")
    brain.save(out / "generations" / "gen_0000.json")
    flights = {}
    for gyro in ("rate", "gravity"):
        cfg = Config()
        cfg.set("stage2.gyro", gyro)
        s = episode_settings(cfg, steps=60)
        s.check_time = 60 * 0.05
        s.abort_on_heading_failure = False
        flights[gyro] = fly([creature], s, 1, [core_brain(brain.layout, brain.weights)],
                            [default_core_path(builtin("left"))])[0].path_fitness
    assert flights["rate"] != flights["gravity"]  # the setting matters for this brain
    for source in (out, out / "best.json", out / "generations" / "gen_0000.json"):
        done = subprocess.run([*CLI, "simulate", str(genome_file), "--brain", str(source),
                               "--path", "left", "--seconds", "3", "--json"],
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout)["path_fitness"] == flights["gravity"], source


def test_distance_objective_ranks_by_mean_distance_and_completion(tmp_path, genome_file):
    """stage2.objective = distance: what the GA minimises, logs as best and keeps
    in best.json is mean distance - completion_weight x completion."""
    out = tmp_path / "run"
    done = subprocess.run(_train_cmd(genome_file, out, "--set", "stage2.check_alpha=1.0",
                                     "--set", "stage2.objective=distance",
                                     "--set", "stage2.completion_weight=500"),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    rows = _history(out)
    best = [float(r["best"]) for r in rows]
    assert all(b1 <= b0 for b0, b1 in zip(best, best[1:], strict=False))  # elitism
    trainer, period = _run_trainer(out)
    brain = Brain.load(out / "best.json")
    ev, _ = trainer.evaluate([brain.weights], [builtin("straight")], period)
    assert ev.mean_distance[0] - 500 * ev.completion[0] == min(best)
    assert float(rows[-1]["best_mean_distance"]) == ev.mean_distance[0]
    done = subprocess.run(_train_cmd(genome_file, tmp_path / "bad", "--set",
                                     "stage2.objective=closest"),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "stage2.objective" in done.stderr


def test_evaluations_combine_as_means_and_the_worst_group():
    from patagia.stages.stage2 import Evaluation

    a = Evaluation(np.array([1.0, 4.0]), ["survivor", "blowup"], np.array([1.0, 0.5]),
                   np.array([2.0, 8.0]))
    b = Evaluation(np.array([3.0, 0.0]), ["heading_failure", "survivor"],
                   np.array([0.5, 0.5]), np.array([4.0, 2.0]))
    m = Evaluation.mean([a, b])
    np.testing.assert_array_equal(m.fitness, [2.0, 2.0])
    np.testing.assert_array_equal(m.completion, [0.75, 0.5])
    np.testing.assert_array_equal(m.mean_distance, [3.0, 5.0])
    assert m.groups == ["heading_failure", "blowup"]


# ------------------------------------------- validation of the kept brain
def test_validation_paths_are_drawn_from_seeds_no_training_or_held_out_path_uses():
    from patagia.model.paths import held_out_path, validation_paths

    cfg = Config()
    val = validation_paths(cfg, 0, 5)
    assert [p.waypoints.tolist() for p in validation_paths(cfg, 0, 5)] == \
        [p.waypoints.tolist() for p in val]
    others = [p for g in range(200) for p in generation_paths("random:2", cfg, 0, g)]
    others += [held_out_path(i) for i in range(20)]
    for p in val:
        assert not any(q.waypoints.shape == p.waypoints.shape
                       and np.allclose(q.waypoints, p.waypoints) for q in others)


def test_a_random_paths_run_keeps_the_candidate_best_on_its_validation_paths(tmp_path,
                                                                              creature):
    """stage2.validation_paths: the kept brain is the validation's lowest score
    among the last generations' bests, CMA-ES's mean and the search's best; it
    is the one best.json holds, and 0 (the paper's) keeps the search's best."""
    from patagia.model.paths import validation_paths
    from patagia.stages.stage2 import VALIDATION_GENERATIONS, train

    cfg = _small("cmaes", generations=3, validation_paths=3)
    summary = train(cfg, creature.genome, "random:1", str(tmp_path / "v"), seed=3,
                    progress=False)
    report = json.loads((tmp_path / "v" / "validation.json").read_text())
    assert report == summary["validation"] and report["paths"] == 3
    names = [c["candidate"] for c in report["candidates"]]
    assert names == [f"generation {g}" for g in range(min(3, VALIDATION_GENERATIONS))] + \
        ["mean", "best"]
    scores = [c["score"] for c in report["candidates"]]
    assert report["kept"]["score"] == min(scores) == summary["best_fitness"]
    # best.json is the kept candidate: flown again on the validation paths, the same figures
    run = tmp_path / "v"
    best = Brain.load(run / "best.json")
    trainer = PathEvaluator(cfg, creature.genome)
    ev, _ = trainer.evaluate([best.weights], validation_paths(cfg, 3, 3),
                             report["check_time"])
    assert ev.mean_distance[0] == pytest.approx(report["kept"]["mean_distance"], abs=1e-9)
    assert ev.completion[0] == pytest.approx(report["kept"]["completion"], abs=1e-12)
    # resumed when done, the same choice
    again = train(cfg, creature.genome, "random:1", str(run), resume=True, progress=False)
    assert again["validation"] == report
    # without validation: the search's best, and no validation.json
    plain = _small("cmaes", generations=3)
    summary = train(plain, creature.genome, "random:1", str(tmp_path / "p"), seed=3,
                    progress=False)
    assert summary["validation"] is None and not (tmp_path / "p" / "validation.json").exists()
    # ... the same search, so its best.json is the validated run's "best" candidate
    by_search = next(c for c in report["candidates"] if c["candidate"] == "best")
    ev, _ = trainer.evaluate([Brain.load(tmp_path / "p" / "best.json").weights],
                             validation_paths(cfg, 3, 3), report["check_time"])
    assert ev.mean_distance[0] == pytest.approx(by_search["mean_distance"], abs=1e-9)


def test_a_fixed_path_run_is_not_validated(tmp_path, creature):
    from patagia.stages.stage2 import train

    summary = train(_small("cmaes", generations=2, validation_paths=3), creature.genome,
                    "left", str(tmp_path / "f"), seed=3, progress=False)
    assert summary["validation"] is None and not (tmp_path / "f" / "validation.json").exists()
