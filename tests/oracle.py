"""An independent numpy model of patagia's aerodynamics (DESIGN.md §2.4, the
paper's eqs. 2-10), written from the formulas and never calling the C++ core;
the tests compare `_core` against it.

It differs from the C++ on purpose where the formulas allow: patches are cut
from the grid points of the triangle (centroid = mean of three corners), the
tail is a rotated fan, velocities of points come from MuJoCo's Jacobians
(`mj_jac`), and the fuselage's angular velocity from the free joint's qvel.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class Curves:
    """Coefficient-curve constants (DESIGN.md §2.4), angles in radians."""

    rho: float = 1.21
    cl0: float = 0.15
    a: float = 4.0
    alpha_s: float = np.deg2rad(17.0)
    m: float = 50.0
    cd0: float = 0.05
    ki: float = 0.08
    cd_max: float = 1.2
    body_cd: float = 1.0

    @classmethod
    def from_config(cls, aero) -> Curves:
        """From a patagia `AeroConfig` (or anything with its field names)."""
        return cls(rho=aero.rho, cl0=aero.cl0, a=aero.cl_slope, alpha_s=aero.alpha_stall,
                   m=aero.stall_sharpness, cd0=aero.cd0, ki=aero.induced,
                   cd_max=aero.cd_max, body_cd=aero.body_cd)


@dataclass(frozen=True)
class Patch:
    """A flat surface element fixed to `body`; vectors in that body's frame."""

    body: int
    center: np.ndarray  # (3,)
    normal: np.ndarray  # (3,) unit
    area: float


def _logistic(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # = 1 / (1 + e^-x), without overflow


def wrap(alpha: np.ndarray) -> np.ndarray:
    """Angle wrapped to (-pi, pi]."""
    out = np.pi - np.mod(np.pi - np.asarray(alpha, dtype=float), 2 * np.pi)
    return out


def coefficients(c: Curves, alpha) -> tuple[np.ndarray, np.ndarray]:
    """CL and CD at angle(s) of attack `alpha` (any real values)."""
    al = wrap(alpha)
    w = _logistic(-c.m * (al - c.alpha_s)) * _logistic(c.m * (al + c.alpha_s))
    attached = c.cl0 + c.a * al
    cl = w * attached + (1 - w) * 0.5 * c.cd_max * np.sin(2 * al)
    cd = c.cd0 + w * c.ki * attached**2 + (1 - w) * c.cd_max * np.sin(al) ** 2
    return cl, cd


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def plate_force(c: Curves, area: float, normal, forward, velocity) -> tuple[np.ndarray, float]:
    """eqs. 2-3 on one flat plate moving with `velocity` (air at rest).

    Returns the force and the angle of attack. `forward` gives the chord: its
    projection into the plate's plane (it must not be normal to the plate)."""
    n = _unit(np.asarray(normal, float))
    v = np.asarray(velocity, float)
    speed = np.linalg.norm(v)
    if speed == 0.0:
        return np.zeros(3), 0.0
    u = -v / speed                                   # stream direction
    f = np.asarray(forward, float)
    chord = _unit(f - (f @ n) * n)
    alpha = float(np.arctan2(u @ n, -(u @ chord)))
    cl, cd = coefficients(c, alpha)
    lift_dir = np.sign(np.cos(alpha)) * _unit(n - (n @ u) * u)
    q = 0.5 * c.rho * area * speed**2
    return q * (cl * lift_dir + cd * u), alpha


def subdivide(body: int, vertices: np.ndarray, n: int) -> list[Patch]:
    """The n*n congruent sub-triangles of triangle `vertices` (3, 3)."""
    v0, v1, v2 = (np.asarray(x, float) for x in vertices)

    def grid(i: int, j: int) -> np.ndarray:
        return v0 + (i * (v1 - v0) + j * (v2 - v0)) / n

    normal = np.cross(v1 - v0, v2 - v0)
    area = 0.5 * np.linalg.norm(normal) / n**2
    normal = _unit(normal)
    corners = []
    for i in range(n):
        for j in range(n - i):
            corners.append((grid(i, j), grid(i + 1, j), grid(i, j + 1)))
            if i + j < n - 1:
                corners.append((grid(i + 1, j), grid(i + 1, j + 1), grid(i, j + 1)))
    return [Patch(body, np.mean(tri, axis=0), normal, area) for tri in corners]


def _rot_x(a: float) -> np.ndarray:
    ca, sa = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])


def _rot_y(a: float) -> np.ndarray:
    ca, sa = np.cos(a), np.sin(a)
    return np.array([[ca, 0, sa], [0, 1, 0], [-sa, 0, ca]])


def tail_patches(body: int, radius: float, vertex, bend: float, twist: float,
                 spread: float) -> list[Patch]:
    """eq. 6 on each half of the fan: two sub-fans in the fuselage frame.

    At zero pose the fan lies in the body's x-y plane behind `vertex`, normal
    +z. Twist turns it right-handedly about its rearward midline, then bend
    pitches it about body y so that positive bend lowers the trailing edge."""
    if radius <= 0 or spread <= 0:
        return []
    rot = _rot_y(-bend) @ _rot_x(-twist)
    dist = 8 * radius * np.sin(spread / 4) / (3 * spread)
    area = radius**2 * spread / 4
    out = []
    for side in (+1.0, -1.0):
        local = dist * np.array([-np.cos(spread / 4), side * np.sin(spread / 4), 0.0])
        out.append(Patch(body, np.asarray(vertex, float) + rot @ local, rot @ [0, 0, 1.0], area))
    return out


def point_velocity(model: mujoco.MjModel, data: mujoco.MjData, body: int,
                   point: np.ndarray) -> np.ndarray:
    """World velocity of a world point fixed to `body`, from its Jacobian."""
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jac(model, data, jacp, None, np.asarray(point, float), body)
    return jacp @ data.qvel


def cylinder_wrench(c: Curves, model: mujoco.MjModel, data: mujoco.MjData, body: int,
                    radius: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """eqs. 7-10 on the fuselage (axis = body x, a free-joint root): force
    at its COM and torque, both world frame."""
    alpha_n = 0.5 * c.rho * c.body_cd
    rot = data.xmat[body].reshape(3, 3)
    v = point_velocity(model, data, body, data.xipos[body])
    speed = np.linalg.norm(v)
    force = np.zeros(3)
    if speed > 0:
        axis = rot[:, 0]
        sin_theta = np.sqrt(max(0.0, 1.0 - (axis @ v / speed) ** 2))
        force = -alpha_n * (2 * radius * length * sin_theta + np.pi * radius**2) * speed * v
    # free joint: qvel[3:6] is the angular velocity in the body's own axes
    dof = model.jnt_dofadr[model.body_jntadr[body]]
    w = data.qvel[dof + 3: dof + 6]
    h = length / 2 + radius
    # eqs. 8-9: 4 alpha_n R \int_0^h z^3 dz; eq. 10: 2 alpha_n (L+2R) \int_0^R r^3 dr
    k_tumble = 4 * alpha_n * radius * h**4 / 4
    k_spin = 2 * alpha_n * (length + 2 * radius) * radius**4 / 4
    torque_local = -np.array([k_spin, k_tumble, k_tumble]) * w * np.abs(w)
    return force, rot @ torque_local


def aero_wrench(c: Curves, model: mujoco.MjModel, data: mujoco.MjData,
                films: list[tuple[int, np.ndarray]], subdivisions: int, fuselage: int,
                body_radius: float, body_length: float, tail_radius: float,
                tail_vertex, tail_pose: tuple[float, float, float]) -> np.ndarray:
    """(nbody, 6) force and torque on every body about its COM (world frame).

    `films` holds (body, vertices (3, 3) in that body's frame); `data` must
    have kinematics and COM positions computed for its qpos and qvel."""
    out = np.zeros((model.nbody, 6))
    patches = [p for body, verts in films for p in subdivide(body, verts, subdivisions)]
    patches += tail_patches(fuselage, tail_radius, tail_vertex, *tail_pose)
    forward = data.xmat[fuselage].reshape(3, 3)[:, 0]
    for p in patches:
        rot = data.xmat[p.body].reshape(3, 3)
        center = data.xpos[p.body] + rot @ p.center
        v = point_velocity(model, data, p.body, center)
        force, _ = plate_force(c, p.area, rot @ p.normal, forward, v)
        out[p.body, :3] += force
        out[p.body, 3:] += np.cross(center - data.xipos[p.body], force)  # r x F
    force, torque = cylinder_wrench(c, model, data, fuselage, body_radius, body_length)
    out[fuselage, :3] += force
    out[fuselage, 3:] += torque
    return out


def creature_wrench(creature, data: mujoco.MjData, tail_pose=None, curves=None) -> np.ndarray:
    """`aero_wrench` for a developed patagia creature (reads only its tables)."""
    cfg = creature.config
    g = creature.genome
    pose = tail_pose if tail_pose is not None else (g.tail.bend, 0.0, g.tail.spread)
    return aero_wrench(curves or Curves.from_config(cfg.aero), creature.model, data,
                       [(f.body, f.vertices) for f in creature.films],
                       cfg.aero.film_subdivisions, creature.fuselage_body, g.body_radius,
                       g.body_length, g.tail.radius, creature.tail_vertex, pose)
