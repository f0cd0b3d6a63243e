"""Genome: random genomes within Table 1, exact JSON round trip, validation
naming the offending field; development into MuJoCo and MJCF export."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from patagia.model.config import Config, GenomeRanges
from patagia.model.genome import Genome, GenomeError, random_genome, validate
from patagia.sim.develop import build_xml, develop, export_mjcf


@pytest.mark.parametrize("seed", range(20))
def test_random_genome_is_within_table1_ranges_and_round_trips_exactly(seed):
    r = GenomeRanges()
    g = random_genome(np.random.default_rng(seed), r)
    validate(g, r)
    assert r.segments[0] <= len(g.segments) <= r.segments[1]
    assert 0.1 <= g.body_radius <= 0.4 and 0.2 <= g.cycle <= 0.6
    back = Genome.from_json(g.to_json())
    assert back == g  # dataclass equality: every float bit for bit
    assert back.to_json() == g.to_json()


def _valid() -> dict:
    return random_genome(np.random.default_rng(1), segments=5).to_dict()


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["body"].__setitem__("radius", 0.9), "body.radius"),
    (lambda d: d["body"].__setitem__("length", "long"), "body.length"),
    (lambda d: d.__setitem__("cycle", 0.1), "cycle"),
    (lambda d: d["tail"].__setitem__("spread", 3.0), "tail.spread"),
    (lambda d: d["tail"].pop("bend"), "'bend'"),
    (lambda d: d["segments"][2].__setitem__("length", 0.1), "segments[2].length"),
    (lambda d: d["segments"][3].__setitem__("lpercent", 2), "segments[3].lpercent"),
    (lambda d: d["segments"][1].__setitem__("psi", math.radians(80)), "segments[1].psi"),
    (lambda d: d["segments"][0]["theta_controller"].__setitem__(0, 1.5),
     "segments[0].theta_controller[0]"),
    (lambda d: d["segments"][0]["psi_controller"].pop(), "segments[0].psi_controller"),
    (lambda d: d.__setitem__("segments", d["segments"][:3]), "segments"),
    (lambda d: d.__setitem__("version", 99), "version"),
    (lambda d: d.__setitem__("extra", 1), "'extra'"),
    (lambda d: d["segments"][0].__setitem__("length", float("nan")), "segments[0].length"),
])
def test_validation_names_the_offending_field(mutate, field):
    d = _valid()
    mutate(d)
    with pytest.raises(GenomeError) as e:
        Genome.from_dict(d)
    msg = str(e.value)
    assert field in msg and "\n" not in msg


def test_broken_json_is_refused_with_one_line():
    with pytest.raises(GenomeError, match="not valid JSON"):
        Genome.from_json('{"format": ')


def test_develop_builds_mirror_wings_with_two_dof_joints_and_servos():
    cfg = Config()
    g = random_genome(np.random.default_rng(3), segments=6)
    c = develop(g, cfg)
    m = c.model
    assert m.nbody == 1 + 1 + 2 * 6  # world, fuselage, two wings
    assert m.nu == 4 * 6 == g.n_dofs
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # no collisions anywhere (flight only)
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    # density 1000: fuselage mass of its capsule
    r, L = g.body_radius, g.body_length
    assert m.body_mass[1] == pytest.approx(1000 * (math.pi * r * r * L + 4 / 3 * math.pi * r**3),
                                           rel=1e-6)
    # joint ranges: θ ±45°, ψ ±ψ0
    for k, s in enumerate(g.segments):
        for side in "LR":
            jt = m.joint(f"{side}{k}_theta")
            jp = m.joint(f"{side}{k}_psi")
            np.testing.assert_allclose(jt.range, [-math.radians(45), math.radians(45)])
            np.testing.assert_allclose(jp.range, [-s.psi, s.psi])
    # mirror image at rest: left body positions are right ones with y negated
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    for k in range(6):
        left, right = d.body(f"L{k}").xpos, d.body(f"R{k}").xpos
        np.testing.assert_allclose(left * [1, -1, 1], right, atol=1e-12)
        assert left[1] > 0  # the left wing is on +y
    # films point up at rest, both wings
    for f in c.films:
        v = f.vertices
        n = d.xmat[f.body].reshape(3, 3) @ np.cross(v[1] - v[0], v[2] - v[0])
        assert n[2] > 0
    # gains sized from inertia: kp / (armature + composite inertia) = ω²
    assert np.all(c.kp > 0) and np.all(c.kv > 0) and np.all(c.tau_max > 0)


def test_exported_mjcf_loads_in_plain_mujoco_with_the_same_gains(tmp_path):
    cfg = Config()
    g = random_genome(np.random.default_rng(4))
    xml = export_mjcf(g, cfg)
    f = tmp_path / "c.xml"
    f.write_text(xml)
    m = mujoco.MjModel.from_xml_path(str(f))
    c = develop(g, cfg)
    assert m.nbody == c.model.nbody and m.nu == c.model.nu
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], c.model.actuator_gainprm[:, 0], rtol=1e-12)
    np.testing.assert_allclose(m.dof_armature, c.model.dof_armature, rtol=1e-12)
    np.testing.assert_allclose(m.body_mass, c.model.body_mass, rtol=1e-12)


def test_genome_json_file_is_plain_json(tmp_path):
    g = random_genome(np.random.default_rng(5))
    p = tmp_path / "g.json"
    g.save(p)
    data = json.loads(p.read_text())
    assert data["format"] == "patagia.genome" and data["version"] == 1
    assert Genome.load(p) == g


def test_developed_model_flies_exactly_like_its_exported_mjcf(tmp_path):
    """The armature is set after compiling: the compile-time constants must be
    redone, or the exported MJCF's joint limits are softer or stiffer."""
    cfg = Config()
    g = random_genome(np.random.default_rng(11), segments=7)
    c = develop(g, cfg)
    m = mujoco.MjModel.from_xml_string(c.xml)
    for name in ("dof_invweight0", "body_invweight0", "actuator_acc0", "dof_M0"):
        np.testing.assert_allclose(getattr(m, name), getattr(c.model, name), rtol=1e-9,
                                   err_msg=name)



def test_hollow_spars_weigh_their_solid_share_and_solid_is_the_papers_model():
    """genome.spar_hollow (a research option, docs/model.md "Wings"): each wing
    body's mass is (1 - h) times the solid one and the fuselage keeps its own;
    at 0 the MJCF is the paper's byte for byte (no density on the spars)."""
    g = Genome.load(Path(__file__).parent.parent / "examples" / "glider.json")
    solid = Config()
    hollow = Config()
    hollow.set("genome.spar_hollow", 0.75)
    ms, mh = develop(g, solid).model, develop(g, hollow).model
    assert mh.body_mass[1] == ms.body_mass[1]  # the fuselage
    np.testing.assert_allclose(mh.body_mass[2:], 0.25 * ms.body_mass[2:], rtol=1e-12)
    xml = build_xml(g, solid)
    assert xml.count("density=") == 1  # the default's only
    assert build_xml(g, hollow).count("density=") == 1 + 2 * len(g.segments)


def test_elastic_wings_spring_each_joint_to_resonate_at_the_wingbeat():
    """servo.elastic (a research option, docs/model.md "Servos"): every wing
    joint gets a passive spring of stiffness elastic · I · (2π/cycle)², I the
    servo's sizing inertia (kp = I ω²), resting at the joint's mean target;
    the exported MJCF carries it, and off the MJCF has no spring at all."""
    g = Genome.load(Path(__file__).parent.parent / "examples" / "energy_slow_seed1.json")
    cfg = Config()
    cfg.set("servo.elastic", 1.0)
    c = develop(g, cfg)
    m, joints = c.model, c.model.actuator_trnid[:, 0]
    inertia = c.kp / cfg.servo.omega**2
    np.testing.assert_allclose(np.sqrt(m.jnt_stiffness[joints] / inertia),
                               2 * math.pi / g.cycle, rtol=1e-12)
    segment = [g.segments[int(n.split("_")[0][1:])] for n in c.joint_names]
    rest = [a * np.mean(s.theta_controller if n.endswith("theta") else s.psi_controller)
            for a, n, s in zip(c.amplitudes, c.joint_names, segment, strict=True)]
    np.testing.assert_allclose(m.qpos_spring[m.jnt_qposadr[joints]], rest, rtol=1e-12, atol=1e-15)
    exported = mujoco.MjModel.from_xml_string(c.xml)
    np.testing.assert_array_equal(exported.jnt_stiffness, m.jnt_stiffness)
    np.testing.assert_array_equal(exported.qpos_spring, m.qpos_spring)
    # the spring is MuJoCo's passive force −k (q − rest)
    d = mujoco.MjData(m)
    d.qpos[m.jnt_qposadr[joints]] = 0.1
    mujoco.mj_forward(m, d)
    k, q0 = m.jnt_stiffness[joints], m.qpos_spring[m.jnt_qposadr[joints]]
    np.testing.assert_allclose(d.qfrc_spring[m.jnt_dofadr[joints]], -k * (0.1 - q0), rtol=1e-12)
    off = develop(g, Config())
    assert not off.model.jnt_stiffness.any() and "stiffness" not in off.xml
