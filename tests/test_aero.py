"""The C++ aerodynamics against closed forms (DESIGN.md §2.4, the paper's
eqs. 2-10) and against the independent numpy oracle in tests/oracle.py."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import oracle
import pytest

from patagia import _core
from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.sim.develop import Creature, develop
from patagia.sim.episode import aero_params

DEG = math.pi / 180


def _curves(cfg: Config) -> oracle.Curves:
    return oracle.Curves.from_config(cfg.aero)


def _core_coefficients(params: _core.AeroParams, alphas: np.ndarray) -> np.ndarray:
    return np.array([_core.coefficients(params, float(a)) for a in alphas])


# ------------------------------------------------------------ coefficients
def test_coefficients_match_oracle_curve_and_are_2pi_periodic(cfg: Config) -> None:
    params = aero_params(cfg)
    alphas = np.linspace(-math.pi, math.pi, 2001)[1:]  # (-pi, pi]
    cl, cd = oracle.coefficients(_curves(cfg), alphas)
    got = _core_coefficients(params, alphas)
    np.testing.assert_allclose(got[:, 0], cl, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[:, 1], cd, rtol=0, atol=1e-12)
    for turns in (-3, -1, 1, 2):
        shifted = _core_coefficients(params, alphas + 2 * math.pi * turns)
        np.testing.assert_allclose(shifted, got, rtol=0, atol=1e-11)


def test_coefficient_curve_has_the_design_maxima(cfg: Config) -> None:
    """DESIGN §2.4: CLmax ≈ 1.07 at 14°, (L/D)max ≈ 7.9 at 9°; CD > 0."""
    params = aero_params(cfg)
    alphas = np.arange(-180.0, 180.0, 0.01)[1:] * DEG
    c = _core_coefficients(params, alphas)
    cl, cd = c[:, 0], c[:, 1]
    i = int(np.argmax(cl))
    assert cl[i] == pytest.approx(1.07, abs=0.01)
    assert alphas[i] / DEG == pytest.approx(14.0, abs=1.0)
    ld = cl / cd
    j = int(np.argmax(ld))
    assert ld[j] == pytest.approx(7.9, abs=0.05)
    assert alphas[j] / DEG == pytest.approx(9.0, abs=1.0)
    assert cd.min() >= cfg.aero.cd0 - 1e-12
    # flat plate broadside: no lift, CD = CD0 + CDmax
    for a in (90 * DEG, -90 * DEG):
        cl90, cd90 = _core.coefficients(params, a)
        assert cl90 == pytest.approx(0.0, abs=1e-9)
        assert cd90 == pytest.approx(cfg.aero.cd0 + cfg.aero.cd_max, abs=1e-9)
    # smooth (no jump anywhere, the wrap at ±180° included): 0.01° steps move
    # CL by at most slope * step, with the stall's transition the steepest part
    steps = np.abs(np.diff(np.vstack([c, c[:1]]), axis=0))
    assert steps.max() < 0.01


# ------------------------------------------------------------ one plate
def _plate_velocity(normal: np.ndarray, chord: np.ndarray, alpha: float, speed: float,
                    span: float = 0.0) -> np.ndarray:
    """Velocity whose stream u = -v/|v| meets the plate at angle `alpha`."""
    spanwise = np.cross(normal, chord)
    u = math.sin(alpha) * normal - math.cos(alpha) * chord + span * spanwise
    return -speed * u / np.linalg.norm(u)


def test_plate_force_matches_formula_at_any_alpha(cfg: Config) -> None:
    """eqs. 2-3 for α across (-180°, 180°], back face included: drag along
    the stream, lift across it, magnitudes ½ρA|v|²·CD and ½ρA|v|²·|CL|."""
    params = aero_params(cfg)
    curves = _curves(cfg)
    rng = np.random.default_rng(7)
    area, speed = 0.37, 23.0
    q = 0.5 * cfg.aero.rho * area * speed**2
    for alpha in np.linspace(-180, 180, 721)[1:] * DEG:
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]  # random frame for the plate
        normal, chord = rot[:, 2], rot[:, 0]
        forward = chord + rng.normal() * normal  # only its in-plane part matters
        v = _plate_velocity(normal, chord, alpha, speed)
        force, got_alpha = _core.patch_force(params, area, normal, forward, v)
        force = np.array(force)
        assert oracle.wrap(got_alpha) == pytest.approx(oracle.wrap(alpha), abs=1e-9)
        cl, cd = oracle.coefficients(curves, alpha)
        u = -v / speed
        drag = force @ u
        lift = force - drag * u
        assert drag == pytest.approx(q * cd, rel=1e-12, abs=1e-9)
        assert np.linalg.norm(lift) == pytest.approx(q * abs(cl), rel=1e-10, abs=1e-9)
        assert abs(lift @ u) < 1e-9 * q
        # lift lies in the plane of stream and normal, on the side sgn(cos α)·n
        assert abs(lift @ np.cross(normal, u)) < 1e-9 * q
        if abs(cl) > 1e-6 and abs(math.cos(alpha)) > 1e-6:
            assert np.sign(lift @ normal) == np.sign(cl * math.cos(alpha))
        expect, _ = oracle.plate_force(curves, area, normal, forward, v)
        np.testing.assert_allclose(force, expect, rtol=0, atol=1e-10 * q)


def test_plate_force_matches_oracle_for_any_stream(cfg: Config) -> None:
    """Streams with a spanwise part too, random plates, areas and speeds."""
    params = aero_params(cfg)
    curves = _curves(cfg)
    rng = np.random.default_rng(11)
    for _ in range(500):
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        forward = rng.normal(size=3)
        v = rng.normal(size=3) * rng.uniform(0.1, 80)
        area = rng.uniform(1e-3, 2.0)
        force, _ = _core.patch_force(params, area, normal, forward, v)
        expect, _ = oracle.plate_force(curves, area, normal, forward, v)
        scale = 0.5 * cfg.aero.rho * area * (v @ v)
        np.testing.assert_allclose(force, expect, rtol=0, atol=1e-10 * scale)
        assert np.array(force) @ v <= 1e-12 * scale * np.linalg.norm(v)  # never adds energy


def test_plate_beyond_stall_pushes_along_its_normal(cfg: Config) -> None:
    """Past stall the curves are a flat plate's: besides the skin drag CD0
    along the stream, the force is CDmax·|sin α| normal to the plate and
    pushes it the way the air flows, on either face."""
    params = aero_params(cfg)
    normal, chord = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    speed = 30.0
    q = 0.5 * cfg.aero.rho * speed**2
    for alpha in np.r_[np.linspace(40, 140, 41), -np.linspace(40, 140, 41)] * DEG:
        v = _plate_velocity(normal, chord, alpha, speed)
        force = np.array(_core.patch_force(params, 1.0, normal, chord, v)[0])
        pressure = force - q * cfg.aero.cd0 * (-v / speed)
        assert np.linalg.norm(np.cross(pressure, normal)) < 1e-6 * np.linalg.norm(pressure)
        assert abs(pressure @ normal) == pytest.approx(
            q * cfg.aero.cd_max * abs(math.sin(alpha)), rel=1e-6)
        assert np.sign(pressure @ normal) == np.sign(-v @ normal)


def test_plate_force_scales_with_density_area_and_speed_squared(cfg: Config) -> None:
    params = aero_params(cfg)
    normal, forward = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    v = np.array([-20.0, 0.0, -3.0])
    base = np.array(_core.patch_force(params, 0.5, normal, forward, v)[0])
    np.testing.assert_allclose(_core.patch_force(params, 1.5, normal, forward, v)[0],
                               3 * base, rtol=1e-12)
    np.testing.assert_allclose(_core.patch_force(params, 0.5, normal, forward, 2 * v)[0],
                               4 * base, rtol=1e-12)
    thick = aero_params(dataclasses.replace(cfg, aero=dataclasses.replace(cfg.aero, rho=2.42)))
    np.testing.assert_allclose(_core.patch_force(thick, 0.5, normal, forward, v)[0],
                               2 * base, rtol=1e-12)
    still, alpha = _core.patch_force(params, 0.5, normal, forward, np.zeros(3))
    assert still == (0.0, 0.0, 0.0) and alpha == 0.0


# ------------------------------------------------------------ films
def _triangle_area(v: np.ndarray) -> float:
    return 0.5 * float(np.linalg.norm(np.cross(v[1] - v[0], v[2] - v[0])))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_film_patches_cut_each_triangle_into_n_squared_equal_parts(n: int) -> None:
    cfg = Config()
    cfg.aero.film_subdivisions = n
    c = develop(random_genome(np.random.default_rng(n), segments=5), cfg)
    got = c.core.film_patches
    expect = [p for f in c.films for p in oracle.subdivide(f.body, f.vertices, n)]
    assert len(got["area"]) == len(expect) == n * n * len(c.films)
    for body in {f.body for f in c.films}:
        mine = [p for p in expect if p.body == body]
        sel = got["body"] == body
        # same patches, possibly in another order
        a = np.array(sorted(map(tuple, np.round(got["center"][sel], 12))))
        b = np.array(sorted(tuple(np.round(p.center, 12)) for p in mine))
        np.testing.assert_allclose(a, b, atol=1e-11)
        np.testing.assert_allclose(got["normal"][sel], [p.normal for p in mine], atol=1e-12)
        np.testing.assert_allclose(got["area"][sel], [p.area for p in mine], rtol=1e-12)
    for f in c.films:
        sel = got["body"] == f.body
        area = got["area"][sel]
        assert area.sum() == pytest.approx(_triangle_area(f.vertices), rel=1e-12)
        centroid = (area[:, None] * got["center"][sel]).sum(0) / area.sum()
        np.testing.assert_allclose(centroid, f.vertices.mean(0), atol=1e-12)


def test_film_normals_point_up_at_rest_on_both_wings(cfg: Config) -> None:
    """DESIGN §2.2: the vertex order gives a normal that points up at rest,
    mirrored on the left wing; every patch lies in its film's plane."""
    for seed in range(4):
        c = develop(random_genome(np.random.default_rng(seed)), cfg)
        d = mujoco.MjData(c.model)
        mujoco.mj_kinematics(c.model, d)
        patches = c.core.film_patches
        for body, normal in zip(patches["body"].astype(int), patches["normal"], strict=True):
            world = d.xmat[body].reshape(3, 3) @ normal
            assert world[2] > 0.99, (seed, body, world)
        names = {mujoco.mj_id2name(c.model, mujoco.mjtObj.mjOBJ_BODY, f.body)[0]
                 for f in c.films}
        assert names == {"L", "R"}


# ------------------------------------------------------------ tail (eq. 6)
@pytest.mark.parametrize("spread_deg", [30.0, 57.0, 90.0, 120.0])
def test_tail_sub_fans_match_eq6(cfg: Config, spread_deg: float) -> None:
    """Each sub-fan: area R²θ/4, centroid 8R sin(θ/4)/(3θ) from the vertex on
    its bisector (±θ/4 off the midline); together: the fan's 4R sin(θ/2)/(3θ)."""
    c = develop(random_genome(np.random.default_rng(5)), cfg)
    radius, vertex, theta = c.genome.tail.radius, c.tail_vertex, spread_deg * DEG
    tail = c.core.tail_patches(0.0, 0.0, theta)
    assert len(tail["area"]) == 2
    np.testing.assert_allclose(tail["area"], radius**2 * theta / 4, rtol=1e-12)
    offsets = tail["center"] - vertex
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1),
                               8 * radius * math.sin(theta / 4) / (3 * theta), rtol=1e-12)
    angles = np.sort(np.arctan2(offsets[:, 1], -offsets[:, 0]))  # from the rearward midline
    np.testing.assert_allclose(angles, [-theta / 4, theta / 4], atol=1e-12)
    np.testing.assert_allclose(offsets[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(tail["normal"], [[0, 0, 1], [0, 0, 1]], atol=1e-12)
    combined = (tail["area"][:, None] * offsets).sum(0) / tail["area"].sum()
    np.testing.assert_allclose(combined, [-4 * radius * math.sin(theta / 2) / (3 * theta), 0, 0],
                               atol=1e-12)
    # eq. 6 itself, against a quadrature of the half-sector's centroid
    r, phi = np.meshgrid(np.linspace(0, radius, 2001)[1:], np.linspace(0, theta / 2, 2001))
    weight = r  # polar area element r dr dphi
    mean_x = (weight * r * np.cos(phi - theta / 4)).sum() / weight.sum()
    assert mean_x == pytest.approx(8 * radius * math.sin(theta / 4) / (3 * theta), rel=2e-3)


def test_tail_pose_moves_the_fan_as_a_rigid_body(cfg: Config) -> None:
    """Bend and twist rotate the fan about its vertex (oracle: rotations
    Ry(-bend)·Rx(-twist)); positive bend lowers the trailing edge."""
    c = develop(random_genome(np.random.default_rng(6)), cfg)
    rng = np.random.default_rng(0)
    for _ in range(50):
        bend, twist = rng.uniform(-30, 30, 2) * DEG
        spread = rng.uniform(30, 120) * DEG
        got = c.core.tail_patches(bend, twist, spread)
        expect = oracle.tail_patches(1, c.genome.tail.radius, c.tail_vertex, bend, twist, spread)
        order = np.argsort(got["center"][:, 1])
        mine = sorted(expect, key=lambda p: p.center[1])
        np.testing.assert_allclose(got["center"][order], [p.center for p in mine], atol=1e-12)
        np.testing.assert_allclose(got["normal"][order], [p.normal for p in mine], atol=1e-12)
        np.testing.assert_allclose(got["area"], [p.area for p in mine], rtol=1e-12)
        mid = got["center"].mean(0) - c.tail_vertex
        assert np.sign(mid[2]) == -np.sign(bend)
        assert abs(got["normal"][0] @ mid) < 1e-12


# ------------------------------------------------------------ fuselage (eqs. 7-10)
def _film_free(cfg: Config) -> Config:
    """Coefficient curves all zero: films and tail make no force, only the
    fuselage's eqs. 7-10 remain."""
    aero = dataclasses.replace(cfg.aero, cl0=0.0, cl_slope=0.0, cd0=0.0, induced=0.0,
                               cd_max=0.0)
    return dataclasses.replace(cfg, aero=aero)


def _wrench_at(c: Creature, cfg: Config, lin: np.ndarray, ang_body: np.ndarray) -> np.ndarray:
    qpos = np.zeros(c.model.nq)
    qpos[2], qpos[3] = 100.0, 1.0
    qvel = np.zeros(c.model.nv)
    qvel[:3], qvel[3:6] = lin, ang_body
    g = c.genome
    return _core.aero_wrench(c.core, qpos, qvel, aero_params(cfg), g.tail.bend, 0.0,
                             g.tail.spread)


def test_fuselage_resistance_matches_eqs_7_to_10(cfg: Config) -> None:
    c = develop(random_genome(np.random.default_rng(2)), cfg)
    free = _film_free(cfg)
    R, L = c.genome.body_radius, c.genome.body_length
    alpha_n = 0.5 * cfg.aero.rho * cfg.aero.body_cd
    h = L / 2 + R
    for lin, sin_theta in (([30.0, 0, 0], 0.0), ([0, 0, -30.0], 1.0), ([0, 12.0, 0], 1.0),
                           ([20.0, 0, 20.0], math.sqrt(0.5))):
        lin = np.array(lin)
        w = _wrench_at(c, free, lin, np.zeros(3))
        expect = -alpha_n * (2 * R * L * sin_theta + math.pi * R**2) * np.linalg.norm(lin) * lin
        np.testing.assert_allclose(w[1, :3], expect, rtol=1e-12)
        np.testing.assert_allclose(w[1, 3:], 0.0, atol=1e-9)
        np.testing.assert_allclose(w[2:], 0.0, atol=1e-12)  # wings: nothing
    # spin about the axis (eq. 10) and tumbling about y and z (eqs. 8-9), body at rest
    for axis, k in ((0, 0.5 * alpha_n * (L + 2 * R) * R**4), (1, alpha_n * R * h**4),
                    (2, alpha_n * R * h**4)):
        for omega in (3.0, -1.5):
            ang = np.zeros(3)
            ang[axis] = omega
            w = _wrench_at(c, free, np.zeros(3), ang)
            expect = np.zeros(3)
            expect[axis] = -k * omega * abs(omega)
            np.testing.assert_allclose(w[1, 3:], expect, rtol=1e-12, atol=1e-14)


def test_spars_feel_eq_7_with_the_option_and_nothing_without(cfg: Config) -> None:
    """aero.spar_drag (a research option; off, the paper's spars feel no air):
    each wing spar, a capsule of the genome's wing radius r and its segment's
    length l, takes eq. 7's drag at its centre, -a (2 r l sin θ + π r²) |v| v,
    θ between its axis (its body's z) and v; the fuselage's is unchanged."""
    c = develop(random_genome(np.random.default_rng(2)), cfg)
    free = _film_free(cfg)
    on = dataclasses.replace(free, aero=dataclasses.replace(free.aero, spar_drag=True))
    spars = develop(c.genome, on)
    alpha_n = 0.5 * cfg.aero.rho * cfg.aero.body_cd
    r = cfg.genome.wing_radius
    m, d = spars.model, mujoco.MjData(spars.model)
    d.qpos[2], d.qpos[3] = 100.0, 1.0
    mujoco.mj_kinematics(m, d)
    for lin in ([30.0, 0, 0], [0, 0, -30.0], [20.0, 5.0, 20.0]):
        lin = np.array(lin)
        speed = np.linalg.norm(lin)
        base = _wrench_at(c, free, lin, np.zeros(3))
        w = _wrench_at(spars, on, lin, np.zeros(3))
        np.testing.assert_array_equal(w[1], base[1])  # the fuselage's eqs. 7-10
        np.testing.assert_allclose(base[2:], 0.0, atol=1e-12)  # off: the wings feel nothing
        for side in "LR":
            for i, seg in enumerate(c.genome.segments):
                b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{side}{i}")
                axis = d.xmat[b].reshape(3, 3)[:, 2]
                sin_theta = np.linalg.norm(np.cross(axis, lin)) / speed
                area = 2 * r * seg.length * sin_theta + math.pi * r**2
                np.testing.assert_allclose(w[b, :3], -alpha_n * area * speed * lin,
                                           rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(w[b, 3:], 0.0, atol=1e-9)  # at its centre


# ------------------------------------------------------------ whole creature
def random_state(model: mujoco.MjModel, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Joint angles within their ranges, any orientation, flight-like speeds."""
    qpos = np.zeros(model.nq)
    qpos[:3] = rng.normal(size=3) * [10, 10, 10] + [0, 0, 500]
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    qpos[7:] = rng.uniform(lo, hi)
    qvel = np.zeros(model.nv)
    qvel[:3] = rng.normal(size=3) * 15 + [rng.uniform(0, 60), 0, 0]
    qvel[3:6] = rng.normal(size=3) * 2
    qvel[6:] = rng.normal(size=model.nv - 6) * 4
    return qpos, qvel


@pytest.mark.parametrize("seed", range(8))
def test_aero_wrench_matches_numpy_oracle_on_random_states(seed: int) -> None:
    cfg = Config()
    cfg.aero.film_subdivisions = 2 + seed % 2
    c = develop(random_genome(np.random.default_rng(seed)), cfg)
    m = c.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(100 + seed)
    for _ in range(6):
        qpos, qvel = random_state(m, rng)
        pose = (rng.uniform(-30, 30) * DEG, rng.uniform(-30, 30) * DEG,
                rng.uniform(30, 120) * DEG)
        got = _core.aero_wrench(c.core, qpos, qvel, aero_params(cfg), *pose)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        expect = oracle.creature_wrench(c, d, pose)
        scale = np.abs(expect).max()
        assert scale > 1.0  # a real load, not two zeros agreeing
        np.testing.assert_allclose(got, expect, rtol=0, atol=1e-10 * scale)
        # aerodynamics never adds energy: total power of the wrench <= 0
        power = 0.0
        for b in range(1, m.nbody):
            jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jac(m, d, jacp, jacr, d.xipos[b], b)
            power += got[b, :3] @ (jacp @ qvel) + got[b, 3:] @ (jacr @ qvel)
        assert power <= 1e-9 * scale * np.abs(qvel).max()


def test_aero_wrench_is_zero_when_aero_is_off(cfg: Config) -> None:
    c = develop(random_genome(np.random.default_rng(1)), cfg)
    qpos, qvel = random_state(c.model, np.random.default_rng(1))
    off = aero_params(cfg, enabled=False)
    w = _core.aero_wrench(c.core, qpos, qvel, off, 0.0, 0.0, 1.0)
    assert w.shape == (c.model.nbody, 6)
    assert not w.any()
