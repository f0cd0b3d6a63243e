"""The wind tunnel (sim/tunnel.py, `patagia tunnel`): a held flat plate gives
the patch formula's lift and drag, a glide's thrust is a drag, the gait's
servo power is its flight's, and bad input is one line and exit 2."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import oracle
import pytest

from patagia import cli
from patagia.model.config import preset
from patagia.model.genome import Genome, locked_wings
from patagia.sim.develop import develop
from patagia.sim.flight import fly_one
from patagia.sim.tunnel import held_pose, run_tunnel

EX = Path(__file__).parent.parent / "examples"
CFG = preset("patagia", "tunnel")


def _flat_plate():
    """The glider with every wing segment and the tail in the fuselage's x-y
    plane (theta 0, tail bend 0) and its joints held (its gait is still)."""
    d = json.loads((EX / "glider.json").read_text())
    for s in d["segments"]:
        s["theta"] = 0.0
    d["tail"]["bend"] = 0.0
    return develop(Genome.from_dict(d, CFG.genome), CFG)


@pytest.mark.parametrize("pitch", [0.0, 5.0, 10.0])
def test_a_held_flat_plate_gives_the_patch_formulas_lift_and_drag(pitch):
    creature = _flat_plate()
    speed = 27.0
    run = run_tunnel(creature, CFG, speed, pitch, seconds=4.0)
    r = run.result
    # the measured wrench is the oracle's (tests/oracle.py) on the held state
    d = mujoco.MjData(creature.model)
    d.qpos[:], d.qvel[:] = run.qpos, run.qvel
    mujoco.mj_forward(creature.model, d)
    assert d.qpos[3:7] == pytest.approx(held_pose(pitch))
    assert d.qvel[:3] == pytest.approx([speed, 0.0, 0.0])
    wrench = oracle.creature_wrench(creature, d)
    assert run.force[-1] == pytest.approx(wrench[1:, :3].sum(axis=0), rel=1e-9, abs=1e-9)
    # and the closed form of one plate at the pitch as angle of attack, plus
    # the fuselage's drag (eq. 7), to the joints' small give under the load
    curves = oracle.Curves.from_config(CFG.aero)
    g = creature.genome
    area = sum(0.5 * np.linalg.norm(np.cross(f.vertices[1] - f.vertices[0],
                                             f.vertices[2] - f.vertices[0]))
               for f in creature.films) + 0.5 * g.tail.radius**2 * g.tail.spread
    cl, cd = oracle.coefficients(curves, math.radians(pitch))
    q = 0.5 * CFG.aero.rho * speed**2
    body = 0.5 * CFG.aero.rho * CFG.aero.body_cd * speed**2 * (
        2 * g.body_radius * g.body_length * abs(math.sin(math.radians(pitch)))
        + math.pi * g.body_radius**2)
    assert r.lift.mean == pytest.approx(q * area * cl, rel=1e-2)
    assert -r.thrust.mean == pytest.approx(q * area * cd + body, rel=1e-2)
    assert r.lift.std < 1e-3 and r.power_per_kg.mean < 1e-3  # held still


def test_a_locked_glide_has_drag_and_a_restoring_pitching_moment():
    creature = develop(locked_wings(Genome.load(EX / "glider.json", CFG.genome)), CFG)
    rs = [run_tunnel(creature, CFG, 27.0, p, seconds=3.0).result for p in (0.0, 5.0, 10.0)]
    assert all(r.thrust.mean < 0 for r in rs)
    assert rs[0].lift.mean < rs[1].lift.mean < rs[2].lift.mean
    # statically stable: nose-up pitch gives a nose-down moment change
    assert rs[0].pitching_moment.mean > rs[1].pitching_moment.mean > rs[2].pitching_moment.mean


def test_a_flapping_gaits_thrust_and_power_are_its_flights():
    """energy_slow_seed1 descends in flight (a glide: the air's force along its
    path is a drag), and its servos spend in the tunnel what they spend in flight."""
    genome = Genome.load(EX / "energy_slow_seed1.json", CFG.genome)
    creature = develop(genome, CFG)
    flight = fly_one(creature, CFG)
    assert flight.result.mean_sink_rate < 0
    r = run_tunnel(creature, CFG, 27.0, 5.0, seconds=4.0).result
    assert r.cycles >= 3 and r.window == pytest.approx(r.cycles * genome.cycle, abs=0.006)
    assert r.thrust.mean < 0 and r.thrust.std > 0 and r.lift.std > 0
    assert r.power_per_kg.mean == pytest.approx(flight.result.mean_power_per_kg, rel=0.1)


def test_tunnel_json_and_polar(tmp_path, capsys):
    out = tmp_path / "polar.png"
    assert cli.main(["tunnel", str(EX / "glider.json"), "--speed", "20", "30", "--pitch", "0",
                     "5", "--seconds", "2", "--json", "--plot", str(out)]) == 0
    cap = capsys.readouterr()
    data = json.loads(cap.out)
    assert [(x["speed"], x["pitch_deg"]) for x in data] == [(20, 0), (20, 5), (30, 0), (30, 5)]
    for x in data:
        assert {"lift_N", "thrust_N", "pitching_moment_Nm", "power_per_kg", "weight_N"} <= set(x)
        assert set(x["lift_N"]) == {"mean", "std", "min", "max"}
    assert out.stat().st_size > 1000 and "wrote" in cap.err
    assert cli.main(["tunnel", str(EX / "glider.json"), "--speed", "25", "--seconds", "1",
                     "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["speed"] == 25


@pytest.mark.parametrize("argv, needle", [
    (["--speed", "0"], "--speed"), (["--speed", "-5"], "--speed"),
    (["--speed", "inf"], "--speed"), (["--speed", "27", "--pitch", "120"], "--pitch"),
    (["--speed", "27", "--pitch", "nan"], "--pitch"), (["--speed", "27", "--seconds", "0"],
                                                      "--seconds"),
    ([], "--speed"), (["--speed", "27", "--plot", "x.txt"], "--plot"),
    (["--speed", "27", "--plot", "no/such/dir/p.png"], "does not exist"),
    (["--speed", "27", "--set", "sim.speed=30"], "sim.speed"),
])
def test_bad_tunnel_input_is_one_line_and_exit_2(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["tunnel", str(EX / "glider.json"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err


def test_a_missing_creature_is_one_line_and_exit_2(capsys, tmp_path):
    assert cli.main(["tunnel", str(tmp_path / "none.json"), "--speed", "27"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "none.json" in err


def test_flap_tunnel_sets_a_stroke_about_the_gaits_mean():
    """experiments/flap_tunnel.py replaces the root θ controller by a stroke of
    the given amplitude about its mean, at the given cycle, and the tunnel's
    servos fly it."""
    from support.experiments import load

    ft = load("flap_tunnel")
    g = Genome.load(EX / "energy_slow_seed1.json")
    s = ft.with_stroke(g, 0.4, 0.3)
    before, after = g.segments[0].theta_controller, s.segments[0].theta_controller
    assert s.cycle == 0.3 and np.mean(after) == pytest.approx(np.mean(before))
    assert np.ptp(after) == pytest.approx(0.4 * 1.5)  # cos at 0, 120, 240° (3 points)
    assert s.segments[1:] == g.segments[1:] and g.segments[0].theta_controller == before
    c = develop(s, CFG)
    run = run_tunnel(c, CFG, 27.0, 0.0, seconds=1.0)
    assert run.result.power_per_kg.mean > 1.0  # the servos work to stroke


def test_the_front_keeps_the_gaits_no_other_beats_in_power_and_sink():
    from support.experiments import load

    front = load("sink_power_front").front
    points = [(1.0, 5.0), (2.0, 4.0), (3.0, 6.0), (0.5, 7.0), (2.0, 4.5)]
    assert front(points) == [3, 0, 1]


def test_elastic_wings_carry_a_sinusoidal_strokes_inertia():
    """In still air (aero off) a stroke's servo work is the wings' inertia and
    weight. A 2-point controller is a sinusoid; with servo.elastic = 1 the
    springs, resonant at the wingbeat, carry its inertia and the servos'
    positive work all but vanishes. 4 points stop the joint at each one, so
    the springs carry only part of it, unless the Fourier controller joins them
    by a sinusoid (docs/model.md, "Servos": elastic wings; "Controllers")."""
    d = json.loads((EX / "glider.json").read_text())
    d["cycle"] = 0.25
    power = {}
    for points, controller in (([0.5, -0.5], "cosine"), ([0.0, 0.5, 0.0, -0.5], "cosine"),
                               ([0.0, 0.5, 0.0, -0.5], "fourier")):
        d["control_points"] = len(points)
        for s in d["segments"]:
            s["theta_controller"] = s["psi_controller"] = [0.0] * len(points)
        d["segments"][0]["theta_controller"] = points
        for elastic in (0.0, 1.0):
            cfg = preset("patagia", "tunnel")
            cfg.apply_overrides(["aero.enabled=false", "servo.torque_limit=50",
                                 "genome.spar_hollow=0.75", f"servo.elastic={elastic}",
                                 f"sim.controller={controller}"])
            creature = develop(Genome.from_dict(d, cfg.genome), cfg)
            power[len(points), controller, elastic] = run_tunnel(
                creature, cfg, 25.0, 0.0, seconds=4.0).result.power_per_kg.mean
    for key in ((2, "cosine"), (4, "fourier")):
        assert power[(*key, 0.0)] > 50.0 and power[(*key, 1.0)] < 0.05 * power[(*key, 0.0)]
    stops = power[4, "cosine", 0.0], power[4, "cosine", 1.0]
    assert stops[0] > 50.0 and 0.5 * stops[0] < stops[1] < stops[0]
