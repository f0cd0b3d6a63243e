"""Flight metrics (sim/metrics.py): the steady part and its glide, and the
gait as flown (wingbeat frequency, stroke amplitude, Strouhal number), on
flights built by hand with a known stroke and on flown ones; the mean pose of
--lock-wings (model/genome.py locked_wings)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from patagia import cli
from patagia.model.config import Config, preset
from patagia.model.genome import Genome, controller_mean, locked_wings
from patagia.sim import metrics
from patagia.sim.develop import develop
from patagia.sim.episode import Result
from patagia.sim.flight import Flight, fly_one
from patagia.sim.pyloop import controller

EX = Path(__file__).parent.parent / "examples"


def _cfg() -> Config:
    return preset("patagia", "simulate")


def _hand_flight(creature, freq: float, stroke: float, speed: float, sink: float,
                 seconds: float = 60.0, blown_from: float | None = None) -> Flight:
    """A flight built by hand: the fuselage level, moving at (speed, 0, -sink),
    both root flap joints (L0_theta, R0_theta) at stroke * sin(2 pi freq t)
    with that target, every other joint still at 0."""
    cfg = creature.config
    m = creature.model
    dt = cfg.sim.control_dt
    time = np.arange(round(seconds / dt) + 1) * dt
    qpos = np.zeros((len(time), m.nq))
    qvel = np.zeros((len(time), m.nv))
    qpos[:, 0] = speed * time
    qpos[:, 2] = cfg.sim.altitude - sink * time
    qpos[:, 3] = 1.0
    qvel[:, 0], qvel[:, 2] = speed, -sink
    angle = stroke * np.sin(2 * np.pi * freq * time)
    target = np.zeros((len(time), m.nu))
    qadr = m.jnt_qposadr[m.actuator_trnid[:, 0]]
    for name in ("L0_theta", "R0_theta"):
        a = creature.joint_names.index(name)
        target[:, a] = angle
        qpos[:, qadr[a]] = angle
    if blown_from is not None:
        qpos[time >= blown_from] = np.nan
    return Flight(result=Result(), time=time, qpos=qpos, qvel=qvel, joint_target=target,
                  energy=np.zeros(len(time)), tail=np.zeros((len(time), 3)))


def _flap_excursion(creature, angles: np.ndarray) -> float:
    """The left wingtip's peak-to-peak height, fuselage frame, when the whole
    wing turns rigidly by `angles` about the root flap axis (body x through the
    root joint): the rest geometry turned by a rotation matrix, no MuJoCo."""
    segs = [s for s in creature.segments if s.name.startswith("L")]
    tip = max(segs, key=lambda s: abs(s.start[1] + s.rot[1, 2] * s.length))
    rel = tip.start + tip.rot[:, 2] * tip.length - segs[0].start
    heights = [segs[0].start[2] + math.cos(a) * rel[2] + math.sin(a) * rel[1] for a in angles]
    return max(heights) - min(heights)


def test_a_sinusoidal_stroke_gives_the_frequency_amplitude_and_strouhal_it_was_built_with():
    cfg = _cfg()
    creature = develop(Genome.load(EX / "glider.json", cfg.genome), cfg)
    freq, stroke, speed, sink = 2.5, math.radians(20.0), 25.0, 2.5  # 8 samples a cycle
    flight = _hand_flight(creature, freq, stroke, speed, sink)
    got = metrics.flight_metrics(creature, flight)
    assert got["wingbeat_hz"] == pytest.approx(freq, rel=1e-4)
    assert got["stroke_amplitude_deg"] == pytest.approx(40.0, rel=1e-9)  # peaks are sampled
    steady = flight.time[flight.time >= metrics.STEADY_FROM]
    excursion = _flap_excursion(creature, stroke * np.sin(2 * np.pi * freq * steady))
    assert excursion > 0.5
    heights = metrics.wingtip_heights(creature, flight.qpos[metrics.steady_rows(flight)])
    assert np.ptp(heights, axis=0) == pytest.approx([excursion, excursion], rel=1e-9)
    u = math.hypot(speed, sink)
    assert got["strouhal"] == pytest.approx(freq * excursion / u, rel=1e-4)
    assert got["steady_speed"] == pytest.approx(u)
    assert got["steady_sink_rate"] == pytest.approx(sink)
    assert got["steady_glide_ratio"] == pytest.approx(speed / sink)


def test_stage_1s_strouhal_is_the_hand_strokes_at_the_genomes_wingbeat():
    """`flown_strouhal` (what `stage1.min_strouhal` judges): the genome's
    wingbeat, the wingtips' excursion and the rows' mean airspeed; and the
    energy term loses `strouhal_weight` per unit short of `min_strouhal`."""
    from patagia.stages.stage1 import energy_term

    cfg = _cfg()
    genome = Genome.load(EX / "glider.json", cfg.genome)
    creature = develop(genome, cfg)
    freq, stroke, speed, sink = 1.0 / genome.cycle, math.radians(20.0), 25.0, 2.5
    flight = _hand_flight(creature, freq, stroke, speed, sink)
    excursion = _flap_excursion(creature, stroke * np.sin(2 * np.pi * freq * flight.time))
    st = metrics.flown_strouhal(creature, flight.qpos, flight.qvel)
    assert st == pytest.approx(freq * excursion / math.hypot(speed, sink), rel=1e-9)
    assert metrics.flown_strouhal(creature, flight.qpos[:1], flight.qvel[:1]) == 0.0
    cfg.apply_overrides(["stage1.energy=true", "stage1.min_strouhal=0.3",
                         "stage1.strouhal_weight=100"])
    recording = {"time": flight.time, "qpos": flight.qpos, "qvel": flight.qvel}
    result = Result()
    result.end_reason, result.time_aloft = "timeout", float(flight.time[-1])
    short = energy_term(recording, result, cfg, 0.1) - energy_term(recording, result, cfg, 0.3)
    assert short == pytest.approx(-100.0 * 0.2)
    assert energy_term(recording, result, cfg, 0.5) == energy_term(recording, result, cfg, 0.3)


@pytest.mark.parametrize("period", [0.2, 0.37, 0.526, 0.6])
def test_gait_period_finds_the_period_across_the_cycle_range(period):
    """Periods that are and are not whole numbers of samples, the range's ends
    included, with a strong second harmonic (a multiple of the period folds
    nearly as smoothly, a half period does not)."""
    dt = 0.05
    t = np.arange(1600) * dt
    x = 0.3 * np.sin(2 * np.pi * t / period) + 0.5 * np.cos(4 * np.pi * t / period + 0.3)
    assert metrics.gait_period(x, dt, 0.2, 0.6) == pytest.approx(period, rel=1e-4)
    assert metrics.gait_period(np.full(100, 0.3), dt, 0.2, 0.6) is None


def test_a_flown_gait_beats_at_its_controller_cycle():
    """On a 25 s flight's 12.5 s steady part (24 cycles of 10.5 samples) the
    fold finds the cycle to a few parts in a thousand."""
    cfg = _cfg()
    genome = Genome.load(EX / "energy_slow_seed1.json", cfg.genome)
    creature = develop(genome, cfg)
    got = metrics.flight_metrics(creature, fly_one(creature, cfg))
    assert got["wingbeat_hz"] == pytest.approx(1.0 / genome.cycle, rel=2e-3)
    assert got["stroke_amplitude_deg"] > 1.0 and got["strouhal"] > 0


def test_no_stroke_has_no_wingbeat_and_no_strouhal(capsys):
    """The glider's gait holds its joints: wingbeat_hz and strouhal are null in
    simulate --json (never NaN), the glide's metrics numbers."""
    assert cli.main(["simulate", str(EX / "glider.json"), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["wingbeat_hz"] is None and got["strouhal"] is None
    assert 0 <= got["stroke_amplitude_deg"] < 0.1
    assert got["steady_glide_ratio"] > 1 and got["steady_sink_rate"] > 0


def test_the_steady_part_is_from_20_s_or_the_second_half_and_only_the_sound_part():
    cfg = _cfg()
    creature = develop(Genome.load(EX / "glider.json", cfg.genome), cfg)
    long = _hand_flight(creature, 2.5, 0.1, 25.0, 2.5, seconds=60.0)
    assert long.time[metrics.steady_rows(long)][[0, -1]].tolist() == pytest.approx([20.0, 60.0])
    short = _hand_flight(creature, 2.5, 0.1, 25.0, 2.5, seconds=10.0)
    assert short.time[metrics.steady_rows(short)][[0, -1]].tolist() == pytest.approx([5.0, 10.0])
    ended = _hand_flight(creature, 2.5, 0.1, 25.0, 2.5, seconds=60.0, blown_from=30.0)
    rows = ended.time[metrics.steady_rows(ended)]
    assert rows[0] == pytest.approx(15.0) and rows[-1] < 30.0
    assert all(v is None or math.isfinite(v)
               for v in metrics.flight_metrics(creature, ended).values())


def test_a_climbing_flight_reports_the_glide_ratio_cap():
    cfg = _cfg()
    creature = develop(Genome.load(EX / "glider.json", cfg.genome), cfg)
    glide = metrics.steady_glide(_hand_flight(creature, 2.5, 0.1, 25.0, -1.0))
    assert glide.sink_rate == pytest.approx(-1.0)
    assert glide.glide_ratio == metrics.MAX_GLIDE_RATIO


def test_controller_mean_is_the_cycle_mean_of_eq_1():
    points = np.array([[0.9, -0.4, 0.1, -1.0, 0.35]])
    cycle = 0.4
    t = (np.arange(20000) + 0.5) * cycle / 20000
    u = np.array([controller(points, cycle, x)[0] for x in t])
    assert controller_mean(points[0].tolist()) == pytest.approx(u.mean(), abs=1e-9)


def test_locked_wings_keeps_everything_but_the_controllers():
    g = Genome.load(EX / "energy_slow_seed1.json")
    locked = locked_wings(g)
    a, b = g.to_dict(), locked.to_dict()
    for s, t in zip(a.pop("segments"), b.pop("segments"), strict=True):
        for name in ("psi_controller", "theta_controller"):
            assert t.pop(name) == [pytest.approx(np.mean(s.pop(name)))] * g.control_points
        assert s == t
    assert a == b
    Genome.from_dict(locked.to_dict())  # within the ranges


@pytest.mark.parametrize("name", ["energy_slow_seed1", "energy_roll_seed1"])
def test_lock_wings_holds_every_wing_joint_within_a_degree_of_its_mean_pose(name, tmp_path):
    """simulate --lock-wings: once the servos have made their first move from
    the neutral start (2 s), every wing joint stays within 1 degree of its
    gait's mean pose (amplitude x cycle mean of U) for the whole flight."""
    cfg = _cfg()
    genome = Genome.load(EX / f"{name}.json", cfg.genome)
    out = tmp_path / "locked.npz"
    assert cli.main(["simulate", str(EX / f"{name}.json"), "--seconds", "30", "--lock-wings",
                     "--record", str(out)]) == 0
    creature = develop(genome, cfg)
    with np.load(out) as z:
        cols, data = [str(c) for c in z["columns"]], z["data"]
    settled = data[:, cols.index("time")] >= 2.0
    moving = 0.0
    for joint, amplitude in zip(creature.joint_names, creature.amplitudes, strict=True):
        segment, dof = joint.rsplit("_", 1)
        points = getattr(genome.segments[int(segment[1:])], f"{dof}_controller")
        pose = amplitude * controller_mean(points)
        angle = data[settled, cols.index(joint)]
        assert np.max(np.abs(angle - pose)) < math.radians(1.0), joint
        moving = max(moving, float(np.ptp(angle)))
    assert moving < math.radians(0.5)
    # the unlocked gait does move them
    plain = fly_one(creature, cfg, steps=200)
    assert np.max(np.ptp(plain.joint_target[40:], axis=0)) > math.radians(2.0)


def test_lock_wings_with_a_brain_is_refused(capsys):
    code = cli.main(["simulate", str(EX / "energy_slow_seed1.json"), "--lock-wings",
                     "--brain", str(EX / "energy_slow_seed1_course_brain.json"),
                     "--path", "course"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--lock-wings" in err
