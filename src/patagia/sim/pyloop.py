"""The episode of cpp/episode.cc written as a plain Python loop over MuJoCo's
Python bindings with numpy aerodynamics: the speed baseline of `patagia bench`
and a second, independent oracle for the C++ loop (tests/test_bench.py)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from .. import _core
from .develop import Creature
from .episode import Result

_DIVERGENCE_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                        mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADCTRL)


@dataclass(frozen=True)
class Patches:
    """Flat aerodynamic elements fixed to bodies (P patches)."""

    body: np.ndarray    # (P,) int MuJoCo body ids
    center: np.ndarray  # (P, 3) centres, body frame
    normal: np.ndarray  # (P, 3) unit normals, body frame
    area: np.ndarray    # (P,) m^2
    exposed: np.ndarray  # (P,) the fraction of `area` the air meets (film shielding)

    @staticmethod
    def concat(parts: list[Patches]) -> Patches:
        return Patches(body=np.concatenate([p.body for p in parts]).astype(np.intp),
                       center=np.concatenate([p.center for p in parts]).reshape(-1, 3),
                       normal=np.concatenate([p.normal for p in parts]).reshape(-1, 3),
                       area=np.concatenate([p.area for p in parts]),
                       exposed=np.concatenate([p.exposed for p in parts]))


@dataclass(frozen=True)
class Plan:
    """What the Python loop needs from a developed creature (A actuators, Nc points)."""

    qposadr: np.ndarray    # (A,) int
    dofadr: np.ndarray     # (A,) int
    amplitude: np.ndarray  # (A,) joint target = amplitude * U(t)
    kp: np.ndarray         # (A,)
    kv: np.ndarray         # (A,) the PD law's damping
    kv_step: np.ndarray    # (A,) MuJoCo's velocity gain of the servo: the law's slope
    m_adr: np.ndarray      # (A,) int, each servo dof's diagonal in d.M
    tau_max: np.ndarray    # (A,) N m
    points: np.ndarray     # (A, Nc) control points
    cycle: float           # s
    mass: float            # kg
    patches: Patches       # film patches then the two tail sub-fans
    fuselage_body: int
    # eqs. 7-10's cylinders: (body, radius, length, body axis), the fuselage (x)
    # first, then with aero.spar_drag each wing spar (z)
    cylinders: list[tuple[int, float, float, int]]
    fourier: bool = False  # sim.controller = "fourier": `controller`'s trigonometric interpolant


def subdivide_triangle(body: int, v: np.ndarray, n: int) -> Patches:
    """Cut triangle v (3, 3) into n*n equal sub-triangles, in the C++ order."""
    e1, e2 = v[1] - v[0], v[2] - v[0]
    nrm = np.cross(e1, e2)
    twice_area = float(np.sqrt(nrm @ nrm))
    centers: list[np.ndarray] = []
    if twice_area >= 1e-14 and n >= 1:
        for i in range(n):
            for j in range(n - i):
                centers.append(v[0] + ((i + 1 / 3) * e1 + (j + 1 / 3) * e2) / n)
                if i + j + 1 < n:
                    centers.append(v[0] + ((i + 2 / 3) * e1 + (j + 2 / 3) * e2) / n)
    k = len(centers)
    return Patches(body=np.full(k, body, dtype=np.intp),
                   center=np.array(centers).reshape(k, 3),
                   normal=np.tile(nrm / max(twice_area, 1e-300), (k, 1)),
                   area=np.full(k, 0.5 * twice_area / max(n * n, 1)), exposed=np.ones(k))


def tail_patches(radius: float, vertex: np.ndarray, bend: float, twist: float, spread: float,
                 body: int) -> Patches:
    """The tail's two sub-fans (eq. 6 on each half-fan), fuselage frame."""
    if not (radius > 0.0 and spread > 0.0):
        return Patches(np.zeros(0, np.intp), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                       np.zeros(0))
    cb, sb = math.cos(bend), math.sin(bend)
    mid = np.array([-cb, 0.0, -sb])
    n0 = np.array([-sb, 0.0, cb])
    normal = math.cos(twist) * n0 + math.sin(twist) * np.cross(mid, n0)
    side = np.cross(normal, mid)
    r = 8.0 * radius * math.sin(spread / 4.0) / (3.0 * spread)  # eq. 6
    c, s = math.cos(spread / 4.0), math.sin(spread / 4.0)
    centers = [vertex + r * (c * mid + sgn * s * side) for sgn in (-1, 1)]
    return Patches(body=np.full(2, body, dtype=np.intp), center=np.array(centers),
                   normal=np.tile(normal, (2, 1)),
                   area=np.full(2, 0.25 * radius * radius * spread), exposed=np.ones(2))


def plan(creature: Creature) -> Plan:
    """Actuator tables and aero patches of `creature`, rebuilt from its genome."""
    m, g, cfg = creature.model, creature.genome, creature.config
    joints = m.actuator_trnid[:, 0]
    points = []
    for name in creature.joint_names:
        segment, dof = name.rsplit("_", 1)
        gene = g.segments[int(segment[1:])]
        points.append(gene.theta_controller if dof == "theta" else gene.psi_controller)
    n = cfg.aero.film_subdivisions
    parts = [subdivide_triangle(f.body, np.asarray(f.vertices, float), n) for f in creature.films]
    if cfg.aero.film_shielding:  # the core's exposed fractions (computed once, at rest)
        films = Patches.concat(parts)
        parts = [dataclasses.replace(films, exposed=creature.core.film_patches["exposed"])]
    parts.append(tail_patches(g.tail.radius, creature.tail_vertex, g.tail.bend, 0.0,
                              g.tail.spread, creature.fuselage_body))
    dofadr = m.jnt_dofadr[joints].astype(np.intp)
    return Plan(qposadr=m.jnt_qposadr[joints].astype(np.intp), dofadr=dofadr,
                amplitude=np.asarray(creature.amplitudes, float), kp=creature.kp,
                kv=creature.kv, kv_step=-m.actuator_biasprm[:, 2].copy(),
                m_adr=(m.M_rowadr[dofadr] + m.M_rownnz[dofadr] - 1).astype(np.intp),
                tau_max=creature.tau_max,
                points=np.array(points, dtype=float).reshape(len(joints), -1),
                cycle=g.cycle, mass=creature.mass, patches=Patches.concat(parts),
                fuselage_body=creature.fuselage_body,
                cylinders=[(creature.fuselage_body, g.body_radius, g.body_length, 0)]
                + _spars(creature), fourier=cfg.sim.controller == "fourier")


def _spars(creature: Creature) -> list[tuple[int, float, float, int]]:
    """With aero.spar_drag each wing segment's spar, from the genome: side L
    and R, segment i is body L{i} / R{i}, a capsule of the genome's wing radius
    and the segment's length along its body's z."""
    cfg, m = creature.config, creature.model
    if not cfg.aero.spar_drag:
        return []
    return [(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{side}{i}"),
             cfg.genome.wing_radius, s.length, 2)
            for side in "LR" for i, s in enumerate(creature.genome.segments)]


def controller(points: np.ndarray, cycle: float, t: float, fourier: bool = False) -> np.ndarray:
    """eq. 1 for every row of `points` (A, Nc) at time t; with `fourier`, the
    trigonometric polynomial of lowest degree through the points instead
    (sim.controller, cpp/control.h), clipped to [-1, 1]."""
    n = points.shape[1]
    if n == 0 or not cycle > 0.0:
        return np.zeros(points.shape[0])
    tau = math.fmod(t, cycle)
    if tau < 0.0:
        tau += cycle
    x = n * tau / cycle
    if fourier:
        j = np.arange(n)
        u = points.mean(axis=1)
        for m in range(1, (n - 1) // 2 + 1):
            w, at = 2 * math.pi * m * j / n, 2 * math.pi * m * x / n
            a, b = (points * np.cos(w)).sum(axis=1), (points * np.sin(w)).sum(axis=1)
            u = u + (2.0 / n) * (a * math.cos(at) + b * math.sin(at))
        if n % 2 == 0:
            u = u + (points * (-1.0) ** j).sum(axis=1) / n * math.cos(math.pi * x)
        return np.clip(u, -1.0, 1.0)
    k = min(int(x), n - 1)
    phi = (x - k) * math.pi
    a, b = points[:, k], points[:, (k + 1) % n]
    return 0.5 * (a + b) + 0.5 * (a - b) * math.cos(phi)


def coefficients(p: _core.AeroParams, alpha: np.ndarray, sin_a: np.ndarray,
                 cos_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lift and drag coefficients (DESIGN §2.4) at angles of attack alpha in
    (-pi, pi], given their sines and cosines."""
    m = p.stall_sharpness
    w = (1.0 / (1.0 + np.exp(m * (alpha - p.alpha_stall)))) \
        * (1.0 / (1.0 + np.exp(-m * (alpha + p.alpha_stall))))
    attached = p.cl0 + p.cl_slope * alpha
    cl = w * attached + (1.0 - w) * p.cd_max * sin_a * cos_a  # (CDmax/2) sin 2α
    cd = p.cd0 + w * p.induced * attached * attached + (1.0 - w) * p.cd_max * sin_a * sin_a
    return cl, cd


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def patch_forces(p: _core.AeroParams, area: np.ndarray, normal: np.ndarray,
                 forward: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """eqs. 2-3 on P patches: (P, 3) world forces from (P, 3) normals and
    velocities; the chord is the forward axis projected into the patch plane."""
    speed2 = _dot(vel, vel)
    moving = np.sqrt(speed2) > 1e-9
    speed = np.sqrt(np.where(moving, speed2, 1.0))
    u = -vel / speed[:, None]  # stream
    chord = forward - (normal @ forward)[:, None] * normal
    cn = np.sqrt(_dot(chord, chord))
    normal_to_forward = cn < 1e-9
    if np.any(normal_to_forward):  # forward axis normal to a patch: the in-plane stream
        alt = -(u - _dot(u, normal)[:, None] * normal)
        chord = np.where(normal_to_forward[:, None], alt, chord)
        cn = np.where(normal_to_forward, np.sqrt(_dot(alt, alt)), cn)
        degenerate = cn < 1e-12
        chord = np.where(degenerate[:, None], np.array([1.0, 0.0, 0.0]), chord)
        cn = np.where(degenerate, 1.0, cn)
    chord = chord / cn[:, None]
    un = _dot(u, normal)
    ux = -_dot(u, chord)
    alpha = np.arctan2(un, ux)
    r = np.sqrt(un * un + ux * ux)
    some = r > 0.0
    r = np.where(some, r, 1.0)
    cl, cd = coefficients(p, alpha, np.where(some, un / r, 0.0), np.where(some, ux / r, 1.0))
    # lift: perpendicular to the stream, toward the normal's side when the air
    # meets the leading edge first (cos α ≥ 0)
    lift = normal - un[:, None] * u
    ln = np.sqrt(_dot(lift, lift))
    q = 0.5 * p.rho * area * speed2
    sign = np.where(ux >= 0.0, 1.0, -1.0)
    lift_scale = np.where(ln > 1e-12, sign * q * cl / np.where(ln > 1e-12, ln, 1.0), 0.0)
    force = lift_scale[:, None] * lift + (q * cd)[:, None] * u
    return np.where(moving[:, None], force, 0.0)


def point_velocities(m: mujoco.MjModel, d: mujoco.MjData, body: np.ndarray,
                     point: np.ndarray) -> np.ndarray:
    """World velocities (P, 3) of points (P, 3) fixed to bodies, from d.cvel."""
    cvel = d.cvel[body]
    r = point - d.subtree_com[m.body_rootid[body]]
    return cvel[:, 3:] + np.cross(cvel[:, :3], r)


def apply_aero(m: mujoco.MjModel, d: mujoco.MjData, p: _core.AeroParams, pl: Plan) -> None:
    """Every aerodynamic force and torque into d.xfrc_applied (as cpp/aero.cc)."""
    d.xfrc_applied[:] = 0.0
    if not p.enabled:
        return
    fb = pl.fuselage_body
    forward = d.xmat[fb].reshape(3, 3)[:, 0]
    pt = pl.patches
    mats = d.xmat[pt.body].reshape(-1, 3, 3)
    center = np.einsum("pij,pj->pi", mats, pt.center) + d.xpos[pt.body]
    normal = np.einsum("pij,pj->pi", mats, pt.normal)
    force = patch_forces(p, pt.area * pt.exposed, normal, forward,
                         point_velocities(m, d, pt.body, center))
    torque = np.cross(center - d.xipos[pt.body], force)  # r x F
    np.add.at(d.xfrc_applied, pt.body, np.hstack([force, torque]))
    # eqs. 7-10: linear and angular resistance of each cylinder
    alpha_n = 0.5 * p.rho * p.body_cd
    for b, radius, length, axis in pl.cylinders:
        mat = d.xmat[b].reshape(3, 3)
        vel = point_velocities(m, d, np.array([b]), d.xipos[b][None])[0]
        speed = math.sqrt(vel @ vel)
        f = d.xfrc_applied[b]
        if speed > 1e-12:
            c = np.cross(mat[:, axis], vel)
            sin_theta = math.sqrt(c @ c) / speed
            area = 2.0 * radius * length * sin_theta + math.pi * radius * radius  # eq. 7
            f[:3] -= alpha_n * area * speed * vel
        w = mat.T @ d.cvel[b, :3]
        h = 0.5 * length + radius
        k = np.full(3, alpha_n * radius * h**4)                            # eqs. 8-9
        k[axis] = 0.5 * alpha_n * (length + 2.0 * radius) * radius**4      # eq. 10
        f[3:] += mat @ (-k * w * np.abs(w))


def _diverged(d: mujoco.MjData) -> bool:
    return any(d.warning[w].number > 0 for w in _DIVERGENCE_WARNINGS)


_RESIDUAL = 1e-10  # no Newton step below this impulse, × dt·τmax (as cpp/episode.cc)


@dataclass
class ServoStep:
    """Every servo's PD law over one substep (docs/model.md, "Servos"): at the
    step's end, q' = q + dt·q̇', it is law − slope·(q̇' − q̇); `command`, the law
    clamped at the start, is what MuJoCo's position servo is made to yield."""
    qd: np.ndarray
    law: np.ndarray
    slope: np.ndarray
    command: np.ndarray

    @staticmethod
    def start(d: mujoco.MjData, pl: Plan, targets: np.ndarray, dt: float) -> ServoStep:
        """Before mj_step2: the laws toward `targets`, and the servos' controls
        set so MuJoCo's position servo (damping kv_step) yields each command."""
        q, qd = d.qpos[pl.qposadr].copy(), d.qvel[pl.dofadr].copy()
        law = pl.kp * (targets - q - dt * qd) - pl.kv * qd
        command = np.clip(law, -pl.tau_max, pl.tau_max)
        d.ctrl[:] = q + (command + pl.kv_step * qd) / pl.kp
        return ServoStep(qd=qd, law=law, slope=pl.kv + dt * pl.kp, command=command)


def servo_power(d: mujoco.MjData, pl: Plan, tau: np.ndarray) -> float:
    """The positive work the servos did over the step, over dt: Σ max(0, τ·q̇'),
    τ from `servo_torques`."""
    return float(np.maximum(0.0, tau * d.qvel[pl.dofadr]).sum())


def servo_torques(m: mujoco.MjModel, d: mujoco.MjData, pl: Plan, sv: ServoStep) -> np.ndarray:
    """After mj_step2: each servo's torque, its law clamped at the step's end,
    with one Newton step where a law is clamped (cpp/episode.cc servo_torques)."""
    law, slope, command = sv.law, sv.slope, sv.command
    dt = m.opt.timestep
    dv = d.qvel[pl.dofadr] - sv.qd
    end = law - slope * dv
    torque = np.clip(end, -pl.tau_max, pl.tau_max)
    inside = (end > -pl.tau_max) & (end < pl.tau_max)
    residual = dt * (torque - (command - pl.kv_step * dv))
    if np.all(np.abs(residual) <= _RESIDUAL * dt * pl.tau_max):
        return torque
    diag = d.M[pl.m_adr].copy()
    d.M[pl.m_adr] = np.where(inside, diag + dt * slope, diag)
    rhs = np.zeros((1, m.nv))
    rhs[0, pl.dofadr] = residual
    p = np.zeros((1, m.nv))
    mujoco.mj_factorM(m, d)
    mujoco.mj_solveM(m, d, p, rhs)
    d.M[pl.m_adr] = diag
    p = p[0]
    alpha = _line_search(dt, pl, law, slope, dv, inside, residual, p[pl.dofadr])
    dv = dv + alpha * p[pl.dofadr]
    step = p * alpha
    d.qvel[:] += step
    mujoco.mj_integratePos(m, d.qpos, step, dt)
    return np.clip(law - slope * dv, -pl.tau_max, pl.tau_max)


def _line_search(dt: float, pl: Plan, law: np.ndarray, slope: np.ndarray, dv: np.ndarray,
                 inside: np.ndarray, residual: np.ndarray, p: np.ndarray) -> float:
    """The exact minimum along the Newton direction (cpp/episode.cc line_search),
    term by term in the C++ order."""
    g = rise = 0.0
    kinks = []
    for j in range(len(p)):
        pj = float(p[j])
        term = dt * float(slope[j]) * pj * pj
        g -= pj * float(residual[j])
        if inside[j]:
            rise -= term
        if pj == 0.0:
            continue
        end, speed, tau_max = float(law[j] - slope[j] * dv[j]), float(slope[j]) * pj, \
            float(pl.tau_max[j])
        to_upper, to_lower = (end - tau_max) / speed, (end + tau_max) / speed
        enter, leave = min(to_upper, to_lower), max(to_upper, to_lower)
        if leave <= 0.0:
            continue
        if enter > 0.0:
            kinks.append((enter, term))
        else:
            rise += term
        kinks.append((leave, -term))
    rise -= g
    if not g < 0.0:
        return 0.0
    at = 0.0
    for alpha, change in sorted(kinks):
        nxt = g + rise * (alpha - at)
        if nxt >= 0.0:
            break
        g, at, rise = nxt, alpha, rise + change
    return at - g / rise


def run_episode(creature: Creature, settings: _core.EpisodeSettings,
                pl: Plan | None = None, inputs: list[np.ndarray] | None = None) -> Result:
    """One stage-1 flight (no brain, no path, no recording) exactly as
    cpp/episode.cc run_episode. When
    `inputs` is a list, each substep appends its MuJoCo inputs (ctrl then
    xfrc_applied, flat), to replay the flight open-loop in bare MuJoCo."""
    m, s = creature.model, settings
    pl = pl or plan(creature)
    if abs(m.opt.timestep * s.substeps - s.control_dt) > 1e-9 * s.control_dt:
        raise ValueError("model timestep * substeps must equal control_dt")
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    d.qpos[2] = s.altitude
    d.qvel[0] = s.speed
    d.qvel[3] = s.roll_rate
    mujoco.mj_forward(m, d)
    b = pl.fuselage_body
    z0 = float(d.qpos[2])
    pos = d.qpos[:3].copy()
    time = integral = speed_sum = power_sum = 0.0
    cycle_start = 0.0  # start of the current controller cycle
    substeps_done, step, end = 0, 0, "timeout"
    dt = m.opt.timestep
    bodies = np.arange(1, m.nbody)
    while step < s.steps and end == "timeout":
        for k in range(s.substeps):
            while time >= cycle_start + pl.cycle:
                cycle_start += pl.cycle
            mujoco.mj_step1(m, d)
            targets = pl.amplitude * controller(pl.points, pl.cycle, time - cycle_start,
                                                pl.fourier)
            # the torque limit inside the control law (see cpp/episode.cc)
            sv = ServoStep.start(d, pl, targets, dt)
            apply_aero(m, d, s.aero, pl)
            if inputs is not None:
                inputs.append(np.concatenate([d.ctrl, d.xfrc_applied.ravel()]))
            mujoco.mj_step2(m, d)
            time = (step * s.substeps + k + 1) * dt
            substeps_done += 1
            if _diverged(d):
                end = "blowup"
                break
            power_sum += servo_power(d, pl, servo_torques(m, d, pl, sv))
        if end == "blowup":
            break
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        v_all = point_velocities(m, d, bodies, d.xipos[1:])
        fastest = np.sqrt(np.einsum("ij,ij->i", v_all, v_all)).max()
        if not fastest <= s.blowup_speed:  # NaN counts as a blow-up
            end = "blowup"
            break
        step += 1
        pos = d.qpos[:3].copy()
        v = v_all[b - 1]
        integral += (s.kb * v[0] - s.kc * math.sqrt(d.cvel[b, :3] @ d.cvel[b, :3])) \
            * s.control_dt  # eq. 11, d_f = +x
        speed_sum += math.sqrt(v @ v)
        if d.xipos[b, 2] <= 0.0:
            end = "ground"
        elif step == s.cull_step and s.ka * time + integral < s.cull_threshold:
            end = "culled"
    t_sound = step * s.control_dt
    power = power_sum / substeps_done / pl.mass if substeps_done else 0.0
    return Result(
        fitness=s.ka * time + (0.0 if end == "blowup" else integral),  # eq. 11
        time_aloft=time, end_reason=end, distance_forward=float(pos[0]),
        mean_speed=speed_sum / max(1, step),
        mean_sink_rate=(float(pos[2]) - z0) / t_sound if t_sound > 0 else 0.0,
        mean_power_per_kg=power if math.isfinite(power) else 0.0,
        final_position=[float(x) for x in pos], steps=step)

