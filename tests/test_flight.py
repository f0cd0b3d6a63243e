"""Whole flights in the C++ episode loop against closed forms: free fall,
terminal speed, mirror symmetry, energy and glide ratio (DESIGN.md §5)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import oracle
import pytest

from patagia.model.config import Config
from patagia.model.genome import Genome, Tail, WingSegment, random_genome
from patagia.sim.develop import Creature, develop
from patagia.sim.episode import Result, episode_settings, fly

DEG = math.pi / 180
EXAMPLES = Path(__file__).parent.parent / "examples"
BEST_FILM_LD = 7.9  # (L/D)max of the default coefficient curves (test_aero pins it)


def holding(genome: Genome) -> Genome:
    """The genome with every control point 0: servo targets stay at neutral."""
    for s in genome.segments:
        s.psi_controller = [0.0] * genome.control_points
        s.theta_controller = [0.0] * genome.control_points
    return genome


def fan(psi_deg: float = 36.0, body_radius: float = 0.3, body_length: float = 1.0,
        segment: float = 0.6) -> Genome:
    """Four equal spars fanned out from the wing root (all Lpercent 0) at
    36°, 72°, 108°, 144° from the body axis: the wings' centre of mass lies
    exactly at the fuselage's, so drag on the fuselage makes no moment."""
    return Genome(
        body_radius=body_radius, body_length=body_length, cycle=0.4, control_points=2,
        tail=Tail(radius=0.5, bend=0.0, spread=60 * DEG),
        segments=[WingSegment(length=segment, lpercent=0, psi=psi_deg * DEG, theta=0.0,
                              psi_controller=[0.0, 0.0], theta_controller=[0.0, 0.0])
                  for _ in range(4)])


def glider() -> Genome:
    """A light hand-made glider: thin short body, four long spars, tail at
    -10°. Tried here (50 s flights, tail bend -5/-10/-20°): ψ 10-60°, and
    Lpercent patterns 0000, 1111, 0101, 1010, 0011; ψ = 60° with 0101 glides
    best at L/D ≈ 6, small ψ makes thin films and glides worse (L/D 3-5)."""
    return Genome(
        body_radius=0.1, body_length=0.6, cycle=0.4, control_points=2,
        tail=Tail(radius=0.6, bend=-10 * DEG, spread=90 * DEG),
        segments=[WingSegment(length=0.8, lpercent=lp, psi=60 * DEG, theta=0.0,
                              psi_controller=[0.0, 0.0], theta_controller=[0.0, 0.0])
                  for lp in (0, 1, 0, 1)])


def rotations(qpos: np.ndarray) -> np.ndarray:
    """(T, 3, 3) fuselage rotation matrices from recorded qpos."""
    mats = np.zeros((len(qpos), 9))
    for i, quat in enumerate(qpos[:, 3:7]):
        mujoco.mju_quat2Mat(mats[i], quat)
    return mats.reshape(-1, 3, 3)


def film_free(cfg: Config) -> Config:
    """Coefficient curves all zero: only the fuselage's eqs. 7-10 act."""
    aero = dataclasses.replace(cfg.aero, cl0=0.0, cl_slope=0.0, cd0=0.0, induced=0.0,
                               cd_max=0.0)
    return dataclasses.replace(cfg, aero=aero)


def flight(creature: Creature, cfg: Config, steps: int, speed: float | None = None,
           altitude: float | None = None, aero: bool = True) -> Result:
    s = episode_settings(cfg, steps=steps, aero=aero, record=True)
    if speed is not None:
        s.speed = speed
    if altitude is not None:
        s.altitude = altitude
    return fly([creature], s)[0]


# ------------------------------------------------------------ free fall
def test_free_fall_without_aero_is_ballistic(cfg: Config) -> None:
    """x = 50 t, z = 1000 - ½gt²; the integrator (semi-implicit Euler at h)
    gives exactly z_n = 1000 - g h² n(n+1)/2, i.e. ½ g t h below ½gt²."""
    for seed in (3, 4):
        c = develop(holding(random_genome(np.random.default_rng(seed))), cfg)
        r = flight(c, cfg, steps=100, aero=False)
        assert r.end_reason == "timeout"
        t, q, v = r.recording["time"], r.recording["qpos"], r.recording["qvel"]
        g, h = cfg.sim.gravity, cfg.sim.substep
        np.testing.assert_allclose(t, np.arange(101) * cfg.sim.control_dt, atol=1e-12)
        np.testing.assert_allclose(q[:, 0], 50.0 * t, atol=1e-9)
        n = np.round(t / h)
        np.testing.assert_allclose(q[:, 2], 1000.0 - g * h * h * n * (n + 1) / 2, atol=1e-9)
        assert np.abs(q[:, 2] - (1000.0 - 0.5 * g * t**2)).max() <= 0.5 * g * t[-1] * h + 1e-9
        np.testing.assert_allclose(v[:, 2], -g * t, atol=1e-9)
        np.testing.assert_allclose(q[:, 1], 0.0, atol=1e-12)
        np.testing.assert_allclose(q[:, 3:7], np.tile([1.0, 0, 0, 0], (101, 1)), atol=1e-12)
        np.testing.assert_allclose(q[:, 7:], 0.0, atol=1e-12)  # servos hold the pose
        assert r.distance_forward == pytest.approx(50.0 * t[-1], abs=1e-9)
        assert r.mean_sink_rate == pytest.approx((q[-1, 2] - 1000.0) / t[-1], rel=1e-12)


# ------------------------------------------------------------ terminal speed
def test_falling_fuselage_follows_the_quadratic_drag_law(cfg: Config) -> None:
    """Films and tail switched off (zero curves): a creature dropped from rest
    falls belly-first, its fuselage broadside (eq. 7 with sin θ = 1), so
    v(t) = -v_t tanh(g t / v_t) with m g = αn (2RL + πR²) v_t²."""
    free = film_free(cfg)
    c = develop(fan(), free)
    r = flight(c, free, steps=1200, speed=0.0, altitude=20000.0)
    assert r.end_reason == "timeout"
    t, vz = r.recording["time"], r.recording["qvel"][:, 2]
    R, L = c.genome.body_radius, c.genome.body_length
    alpha_n = 0.5 * cfg.aero.rho * cfg.aero.body_cd
    v_t = math.sqrt(c.mass * cfg.sim.gravity / (alpha_n * (2 * R * L + math.pi * R**2)))
    expect = -v_t * np.tanh(cfg.sim.gravity * t / v_t)
    assert np.abs(vz - expect).max() < 2e-4 * v_t
    assert vz[-1] == pytest.approx(-v_t, rel=1e-4)
    assert np.abs(r.recording["qvel"][:, :2]).max() < 1e-6  # no drift


def test_dropped_creature_reaches_the_terminal_speed_its_drag_implies(cfg: Config) -> None:
    """Full aerodynamics. Dropped from rest, the fan creature tips nose down
    and settles in a steady vertical dive, films edge-on. Two comparisons:
    (1) the drag the oracle computes for the final state balances the weight,
    i.e. the final speed is sqrt(m g / K) with K = |drag| / |v|² of that
    attitude; (2) the closed form for an exactly edge-on creature (films and
    tail at α = 0, eq. 7 with sin θ = 0) is within 5%: it trims about 2° off
    vertical, which adds cross-flow drag (measured here: 142.0 vs 146.3 m/s)."""
    c = develop(fan(), cfg)
    r = flight(c, cfg, steps=2400, speed=0.0, altitude=40000.0)
    assert r.end_reason == "timeout"
    q, v = r.recording["qpos"], r.recording["qvel"]
    speed = np.linalg.norm(v[:, :3], axis=1)
    assert abs(speed[-1] - speed[-101]) < 1e-4 * speed[-1]  # steady over the last 5 s
    axis = rotations(q[-1:])[0][:, 0]
    assert axis[2] < -0.99  # nose down
    d = mujoco.MjData(c.model)
    d.qpos[:], d.qvel[:] = q[-1], v[-1]
    mujoco.mj_kinematics(c.model, d)
    mujoco.mj_comPos(c.model, d)
    mujoco.mj_comVel(c.model, d)
    total = oracle.creature_wrench(c, d)[:, :3].sum(0)
    weight = c.mass * cfg.sim.gravity
    np.testing.assert_allclose(total, [0.0, 0.0, weight], atol=2e-3 * weight)
    k = np.linalg.norm(total) / speed[-1] ** 2
    assert speed[-1] == pytest.approx(math.sqrt(weight / k), rel=1e-3)
    # closed form, exactly edge-on
    curves = oracle.Curves.from_config(cfg.aero)
    _, cd0 = oracle.coefficients(curves, 0.0)
    film_area = sum(0.5 * np.linalg.norm(np.cross(f.vertices[1] - f.vertices[0],
                                                  f.vertices[2] - f.vertices[0]))
                    for f in c.films)
    tail_area = 0.5 * c.genome.tail.radius**2 * c.genome.tail.spread
    R = c.genome.body_radius
    k_edge = 0.5 * cfg.aero.rho * (cfg.aero.body_cd * math.pi * R**2
                                   + float(cd0) * (film_area + tail_area))
    v_edge = math.sqrt(weight / k_edge)
    print(f"terminal dive: simulated {speed[-1]:.2f} m/s, edge-on closed form {v_edge:.2f} m/s")
    assert speed[-1] == pytest.approx(v_edge, rel=0.05)
    assert speed[-1] < v_edge  # trimming off-vertical can only add drag


# ------------------------------------------------------------ symmetry
def _asymmetry(r: Result) -> tuple[float, float, float]:
    """max |y| (m), |roll| and |yaw| (rad) of the fuselage over the flight:
    a mirror-symmetric flight keeps the body's y axis on world y."""
    q = r.recording["qpos"]
    y_axis = rotations(q)[:, :, 1]
    roll = np.arcsin(np.clip(y_axis[:, 2], -1, 1))
    yaw = np.arcsin(np.clip(-y_axis[:, 0], -1, 1))
    return float(np.abs(q[:, 1]).max()), float(np.abs(roll).max()), float(np.abs(yaw).max())


def test_symmetric_creature_with_symmetric_gait_flies_straight() -> None:
    """Random genomes (mirror-symmetric by construction) with their own random
    gaits, servos strong enough to track (torque limit 1000 instead of 10):
    over 5 s no sideways drift, roll or yaw beyond 1e-3 m / rad."""
    cfg = Config()
    cfg.servo.torque_limit = 1000.0
    creatures = [develop(random_genome(np.random.default_rng(seed)), cfg) for seed in range(1, 9)]
    results = fly(creatures, episode_settings(cfg, steps=100, record=True), threads=2)
    for seed, r in zip(range(1, 9), results, strict=True):
        assert r.end_reason == "timeout", seed
        y, roll, yaw = _asymmetry(r)
        assert y < 1e-3 and roll < 1e-3 and yaw < 1e-3, (seed, y, roll, yaw)


def test_both_wings_are_treated_alike(cfg: Config) -> None:
    """Default servos: left and right joints agree to round-off after 0.5 s,
    so nothing in development or the C++ loop favours one side."""
    creatures = [develop(random_genome(np.random.default_rng(seed)), cfg) for seed in range(6)]
    results = fly(creatures, episode_settings(cfg, steps=10, record=True), threads=2)
    for c, r in zip(creatures, results, strict=True):
        q = r.recording["qpos"]
        half = (c.model.nq - 7) // 2
        assert c.joint_names[half].startswith("R0")
        assert np.abs(q[:, 7:7 + half] - q[:, 7 + half:]).max() < 1e-9
        assert max(_asymmetry(r)) < 1e-9


def test_a_start_roll_rate_is_the_bodys_and_mirrors(cfg: Config) -> None:
    """`sim.roll_rate` starts the fuselage rolling about its forward axis (the
    lateral disturbance that a symmetric flight never has); −r flies the mirror
    image of +r: y, roll and yaw change sign, x and z do not."""
    c = develop(glider(), cfg)
    flights = {}
    for r in (0.4, -0.4):
        cfg.sim.roll_rate = r
        flights[r] = flight(c, cfg, steps=100)
    q_plus, q_minus = flights[0.4].recording["qpos"], flights[-0.4].recording["qpos"]
    v_plus = flights[0.4].recording["qvel"]
    assert v_plus[0, 3] == 0.4 and np.abs(v_plus[0, 4:6]).max() == 0.0
    np.testing.assert_allclose(q_plus[:, [0, 2]], q_minus[:, [0, 2]], rtol=0, atol=1e-9)
    np.testing.assert_allclose(q_plus[:, 1], -q_minus[:, 1], rtol=0, atol=1e-9)
    y_plus, y_minus = rotations(q_plus)[:, :, 1], rotations(q_minus)[:, :, 1]
    np.testing.assert_allclose(y_plus[:, 2], -y_minus[:, 2], rtol=0, atol=1e-9)  # roll
    np.testing.assert_allclose(y_plus[:, 0], -y_minus[:, 0], rtol=0, atol=1e-9)  # yaw
    assert np.abs(y_plus[:, 2]).max() > 0.05  # it did roll


@pytest.mark.xfail(strict=True, reason=(
    "chaos, not a coding asymmetry: with the default torque limit (10x outboard weight) "
    "random gaits saturate their servos and the flailing wing chains are chaotic "
    "(a 1e-12 change of the start speed grows to O(1) in 3-5 s, aero on or off); round-off "
    "differences between the wings grow the same way, ~10x per 0.2 s, to O(1) roll and yaw "
    "within 5 s. Passes with torque_limit 1000 (test above)."))
def test_symmetric_gait_stays_symmetric_with_default_servos(cfg: Config) -> None:
    creatures = [develop(random_genome(np.random.default_rng(seed)), cfg) for seed in range(4)]
    results = fly(creatures, episode_settings(cfg, steps=100, record=True), threads=2)
    worst = max(max(_asymmetry(r)) for r in results)
    assert worst < 1e-3, worst


# ------------------------------------------------------------ energy
def test_energy_without_aero_drifts_only_by_the_integrators_known_amount(cfg: Config) -> None:
    """Aero off, servos holding: E_n = E_0 - ½ m g² h t_n exactly (the
    semi-implicit Euler's drift in free fall); no servo work."""
    c = develop(holding(random_genome(np.random.default_rng(8))), cfg, energy=True)
    r = flight(c, cfg, steps=200, aero=False)
    e, t = r.recording["energy"], r.recording["time"]
    g, h = cfg.sim.gravity, cfg.sim.substep
    expect = e[0] - 0.5 * c.mass * g**2 * h * t
    np.testing.assert_allclose(e, expect, rtol=0, atol=1e-9 * abs(e[0]))


def test_energy_never_rises_when_servos_hold(cfg: Config) -> None:
    """Aero on, every servo holding its pose: drag only dissipates, lift does
    no work, so kinetic + potential energy never rises (tolerance 1e-9 of
    the start energy; the servo springs store at most ~10 J here)."""
    creatures = [develop(holding(random_genome(np.random.default_rng(seed))), cfg, energy=True)
                 for seed in range(6)]
    creatures.append(develop(glider(), cfg, energy=True))
    results = fly(creatures, episode_settings(cfg, steps=500, record=True), threads=2)
    for r in results:
        assert r.end_reason in ("timeout", "ground")
        e = r.recording["energy"]
        assert np.isfinite(e).all()
        assert np.diff(e).max() <= 1e-9 * abs(e[0]), np.diff(e).max()
        assert e[-1] < e[0]


def _glide(r: Result, start: float) -> tuple[float, float, float]:
    """(ratio, energy ratio, sink m/s) over t >= start: horizontal distance
    over height lost, and over energy height z + v²/2g lost."""
    t, q, v = r.recording["time"], r.recording["qpos"], r.recording["qvel"]
    i = int(np.searchsorted(t, start))
    dist = float(np.hypot(q[-1, 0] - q[i, 0], q[-1, 1] - q[i, 1]))
    drop = float(q[i, 2] - q[-1, 2])
    g = 9.81

    def energy_height(k: int) -> float:
        return float(q[k, 2] + v[k, :3] @ v[k, :3] / (2 * g))

    return dist / drop, dist / (energy_height(i) - energy_height(-1)), drop / (t[-1] - t[i])


def test_no_glide_beats_the_films_best_lift_to_drag(cfg: Config) -> None:
    """With servos holding, every patch sees the same stream, so the whole
    creature's L/D cannot exceed the best film's 7.9 (the fuselage only adds
    drag): the glide ratio by energy height stays below it, for hand-made
    gliders of many shapes and for random creatures."""
    shapes = []
    for psi in (20.0, 45.0, 60.0):
        for lps in ((0, 0, 0, 0), (1, 1, 1, 1), (0, 1, 0, 1)):
            g = glider()
            for s, lp in zip(g.segments, lps, strict=True):
                s.psi, s.lpercent = psi * DEG, lp
            shapes.append(g)
    shapes += [holding(random_genome(np.random.default_rng(seed))) for seed in range(6)]
    creatures = [develop(g, cfg) for g in shapes]
    results = fly(creatures, episode_settings(cfg, steps=1000, record=True), threads=2)
    best = 0.0
    for r in results:
        if r.recording["time"][-1] < 20.0:
            continue  # hit the ground early: no later part to measure
        _, ratio, _ = _glide(r, start=r.recording["time"][-1] / 2)
        best = max(best, ratio)
        assert 0 < ratio < BEST_FILM_LD, ratio
    print(f"best glide ratio by energy height: {best:.2f}")
    assert best > 3.0  # some of these shapes really glide


def test_hand_built_light_glider_glides(cfg: Config) -> None:
    """The glider flies 50 s from 1000 m; over the last 25 s its sink is a
    fraction of a random creature's (those fall at 35-57 m/s) and its glide
    ratio is a real glide's, below the films' 7.9 (measured: L/D ≈ 6.0 by
    energy height, 6.6 by height, sink ≈ 4.1 m/s)."""
    c = develop(glider(), cfg)
    randoms = [develop(holding(random_genome(np.random.default_rng(s))), cfg) for s in range(3)]
    results = fly([c, *randoms], episode_settings(cfg, steps=1000, record=True), threads=2)
    r = results[0]
    assert r.end_reason == "timeout"
    ratio, energy_ratio, sink = _glide(r, start=25.0)
    speed = float(np.linalg.norm(r.recording["qvel"][-1, :3]))
    print(f"glider: L/D {ratio:.2f} (by energy height {energy_ratio:.2f}), sink {sink:.2f} m/s, "
          f"speed {speed:.1f} m/s, mass {c.mass:.1f} kg")
    assert 3.0 < energy_ratio < BEST_FILM_LD
    assert 3.0 < ratio < BEST_FILM_LD
    assert sink < 8.0
    for other in results[1:]:
        assert -other.mean_sink_rate > 4 * sink


def test_a_clamped_servo_drives_its_joint_against_its_own_inertia(cfg: Config) -> None:
    """Every servo pushing at its torque limit from rest, no air: after one
    substep the joints move as τmax acting on the inertia matrix alone,
    M Δq̇ = dt (τ - bias). MuJoCo's implicit step damps a clamped servo all the
    same (an extra inertia dt·(kv + dt kp), 2.2x the servo's own at 0.005 s);
    the episode takes that damping off (docs/model.md, "Servos")."""
    g = fan()
    for s in g.segments:
        s.psi_controller = [1.0, 1.0]  # targets at the end of the range from t = 0
        s.theta_controller = [1.0, 1.0]
    one = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, control_dt=cfg.sim.substep))
    c = develop(g, one)
    r = flight(c, one, steps=1, speed=0.0, aero=False)
    m = c.model
    d = mujoco.MjData(m)
    d.qpos[:] = r.recording["qpos"][0]
    mujoco.mj_forward(m, d)
    inertia = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, inertia)
    torque = -d.qfrc_bias.copy()  # gravity, at rest
    torque[m.jnt_dofadr[m.actuator_trnid[:, 0]]] += c.tau_max  # every law clamped at +τmax
    expect = one.sim.substep * np.linalg.solve(inertia, torque)
    np.testing.assert_allclose(r.recording["qvel"][1], expect, rtol=1e-9, atol=1e-12)


CONVERGED = ("fitness", "time_aloft", "distance_forward", "mean_speed", "mean_sink_rate",
             "mean_power_per_kg")


def test_servo_power_converges_with_the_substep(cfg: Config) -> None:
    """10 s flights at the default 0.005 s substep report what 0.001 s does,
    within 10%: servo power and every figure fitness uses, for random
    creatures (the issue's seeds 1, 3 and 4) and the evolved and hand-made
    examples. Measured on the EPYC: at most 8.3% (seed 4's power); before the
    servos' implicit solve, seed 4 reported 164 W/kg against 396 and
    energy_seed3 80 against 13. Seed 2 is left out: its distance at 10 s is
    chaotic at every substep (0.001 and 0.0005 s differ by 15%)."""
    genomes = [random_genome(np.random.default_rng(seed), cfg.genome) for seed in (1, 3, 4)]
    genomes += [Genome.load(EXAMPLES / f"{name}.json")
                for name in ("energy_seed3", "energy_slow_seed1", "energy_roll_seed1", "glider")]
    flown = {}
    for substep in (0.005, 0.001):
        sub = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, substep=substep))
        flown[substep] = fly([develop(g, sub) for g in genomes],
                             episode_settings(sub, steps=200), threads=2)
    for coarse, fine in zip(flown[0.005], flown[0.001], strict=True):
        assert coarse.end_reason == fine.end_reason == "timeout"
        for key in CONVERGED:
            assert getattr(coarse, key) == pytest.approx(getattr(fine, key), rel=0.1), key
