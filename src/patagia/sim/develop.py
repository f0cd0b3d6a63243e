"""Development: genome -> creature (MJCF -> MjModel, film and tail tables,
servo gains sized from inertia) and standalone MJCF export (DESIGN.md §2.2).

Frames (see docs/model.md): world and fuselage x forward, y left, z up. Each
wing segment is a capsule along its local z from its start point (the joint)
to its end; its local x is the wing normal (up at rest). A child's rest frame
is parent · Rz(θ0) · Rx(ψ0); its θ joint turns about the parent's axis
(dihedral; for the first segment, flapping about the body axis) and its ψ
joint about its own normal (sweep). The right wing is the mirror image
y -> -y of the left, with joint senses mirrored so equal joint values give
mirror-image poses.

Every product of matrices and vectors here is `_mul`, in a fixed order of IEEE
multiplications and additions, and every sine and cosine is `math`'s: numpy's
`@` hands them to the BLAS, whose kernel is picked for the CPU at run time and
rounds differently (OpenBLAS's Prescott kernel against this CPU's did), so the same
genome would develop a creature a few ulps off on another machine. A flight
is chaotic, so that is another flight, and a GA run with the same seed another run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import mujoco
import numpy as np

from .. import _core
from ..model.config import Config
from ..model.genome import Genome, controller_mean

_MIRROR = np.diag([1.0, -1.0, 1.0])
_NO_GAINS = (1.0, 0.0, 0.0, 0.0, 0.0)  # kp, kv, armature, spring stiffness, spring rest


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`a @ b` for a matrix or vector `b` of k rows, summed over k in order, with
    no BLAS (see the module docstring)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if b.ndim == 1:
        out = a[..., 0] * b[0]
        for k in range(1, len(b)):
            out = out + a[..., k] * b[k]
    else:
        out = a[..., 0, None] * b[0]
        for k in range(1, len(b)):
            out = out + a[..., k, None] * b[k]
    return out


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def tail_frame(bend: float, twist: float) -> np.ndarray:
    """The tail fan's frame in the fuselage frame, (3, 3) with columns midline,
    side, normal: the geometry of cpp/aero.cc tail_patches. The midline
    (-cos b, 0, -sin b) points backward (positive bend lowers the trailing
    edge), the normal starts at (-sin b, 0, cos b) and twist turns it about
    the midline; side = normal x midline, so midline x side = normal."""
    cb, sb = math.cos(bend), math.sin(bend)
    mid = np.array([-cb, 0.0, -sb])
    n0 = np.array([-sb, 0.0, cb])
    normal = math.cos(twist) * n0 + math.sin(twist) * np.cross(mid, n0)
    side = np.cross(normal, mid)
    return np.column_stack([mid, side, normal])


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot).reshape(9))
    return q


def _fmt(v) -> str:
    return " ".join(f"{x:.17g}" for x in np.atleast_1d(v))


@dataclass
class Segment:
    """Rest geometry of one wing segment (world frame at the start state)."""

    name: str
    parent: str           # MJCF body name of the parent
    start: np.ndarray     # joint / start point
    rot: np.ndarray       # 3x3, columns = local axes in world
    length: float
    rel_pos: np.ndarray   # in the parent body's frame
    rel_rot: np.ndarray
    theta_axis: np.ndarray  # local
    psi_axis: np.ndarray    # local
    psi_range: float        # ψ joint moves ±ψ0 about neutral
    film: np.ndarray | None  # (3, 3) vertices in this segment's local frame


@dataclass
class Film:
    body: int             # MuJoCo body id (the child)
    vertices: np.ndarray  # (3, 3) in the child's local frame; normal by right-hand rule


@dataclass
class Creature:
    """A developed genome: MuJoCo model plus the tables the C++ core needs."""

    genome: Genome
    config: Config
    model: mujoco.MjModel
    # joint -> (kp, kv, armature, spring stiffness, spring rest)
    gains: dict[str, tuple[float, float, float, float, float]]
    segments: list[Segment]
    energy: bool
    films: list[Film]
    joint_names: list[str]      # one per actuator, in actuator order
    amplitudes: np.ndarray      # joint target = amplitude * U(t)
    kp: np.ndarray
    kv: np.ndarray
    tau_max: np.ndarray
    mass: float
    tail_vertex: np.ndarray
    spec: _core.CreatureSpec = field(repr=False)  # what `core` was built from
    core: _core.Creature = field(repr=False)

    @property
    def fuselage_body(self) -> int:
        return 1

    @cached_property
    def xml(self) -> str:
        """Standalone MJCF of this model, gains included (built when first asked:
        a GA's flights never need it)."""
        return build_xml(self.genome, self.config, gains=self.gains, energy=self.energy,
                         segments=self.segments)


def _wing(genome: Genome, cfg: Config, side: str) -> list[Segment]:
    """Rest geometry of one wing; `side` is 'L' (+y) or 'R' (mirror)."""
    R = genome.body_radius
    # wing-root: on the body side, its axis along the body forward axis
    root_rot = np.column_stack([[0, 0, 1.0], [0, -1.0, 0], [1.0, 0, 0]])
    prev_start, prev_rot, prev_len = np.array([0.0, R, 0.0]), root_rot, genome.body_length / 2
    prev_name = "fuselage"
    prev_body_start, prev_body_rot = np.zeros(3), np.eye(3)  # fuselage body frame
    out: list[Segment] = []
    for i, g in enumerate(genome.segments):
        attach = prev_start + g.lpercent * prev_len * prev_rot[:, 2]
        other = prev_start + (1 - g.lpercent) * prev_len * prev_rot[:, 2]
        rot = _mul(_mul(prev_rot, _rz(g.theta)), _rx(g.psi))
        end = attach + g.length * rot[:, 2]
        theta_axis = _mul(rot.T, prev_rot[:, 2])
        psi_axis = np.array([1.0, 0, 0])
        verts = np.array([attach, other, end])
        n = np.cross(verts[1] - verts[0], verts[2] - verts[0])
        if math.sqrt(float(_mul(n, n))) < 1e-9:
            film_world = None
        else:
            film_world = verts if n[2] >= 0 else verts[[0, 2, 1]]
        start_w, rot_w = attach, rot
        pb_start, pb_rot = prev_body_start, prev_body_rot
        if side == "R":
            start_w, rot_w = _mul(_MIRROR, attach), _mul(_mul(_MIRROR, rot), _MIRROR)
            pb_start = _mul(_MIRROR, prev_body_start)
            pb_rot = _mul(_mul(_MIRROR, prev_body_rot), _MIRROR)
            theta_axis, psi_axis = -_mul(_MIRROR, theta_axis), -_mul(_MIRROR, psi_axis)
            if film_world is not None:  # mirror keeps the normal up
                film_world = _mul(film_world, _MIRROR)[[0, 2, 1]]
        film_local = None if film_world is None else _mul(film_world - start_w, rot_w)
        name = f"{side}{i}"
        out.append(Segment(
            name=name, parent=prev_name if i else "fuselage", start=start_w, rot=rot_w,
            length=g.length, rel_pos=_mul(pb_rot.T, start_w - pb_start),
            rel_rot=_mul(pb_rot.T, rot_w),
            theta_axis=theta_axis, psi_axis=psi_axis, psi_range=g.psi, film=film_local,
        ))
        prev_start, prev_rot, prev_len, prev_name = attach, rot, g.length, name
        prev_body_start, prev_body_rot = attach, rot
    return out


def wing_segments(genome: Genome, cfg: Config) -> list[Segment]:
    """Rest geometry of both wings, left then right."""
    return _wing(genome, cfg, "L") + _wing(genome, cfg, "R")


def build_xml(genome: Genome, cfg: Config,
              gains: dict[str, tuple[float, ...]] | None = None,
              energy: bool = False, segments: list[Segment] | None = None) -> str:
    """MJCF of the creature; `gains` maps joint name -> (kp, kv, armature,
    spring stiffness, spring rest);
    `segments` is `wing_segments(genome, cfg)` when the caller has it already."""
    r = cfg.genome
    if segments is None:
        segments = wing_segments(genome, cfg)
    children: dict[str, list[Segment]] = {}
    for s in segments:
        children.setdefault(s.parent, []).append(s)
    half = genome.body_length / 2
    flags = '<flag contact="disable" energy="enable"/>' if energy else \
        '<flag contact="disable"/>'
    lines = [
        '<mujoco model="patagia-creature">',
        '  <compiler angle="radian" autolimits="true"/>',
        '  <size memory="1M"/>',  # a flight needs ~50 kB; the default arena is 15 MB
        f'  <option timestep="{cfg.sim.substep:.17g}" integrator="implicitfast" '
        f'gravity="0 0 {-cfg.sim.gravity:.17g}">',
        f'    {flags}',
        '  </option>',
        f'  <default><geom contype="0" conaffinity="0" density="{r.density:.17g}"/></default>',
        '  <worldbody>',
        '    <body name="fuselage" pos="0 0 0">',
        '      <freejoint name="root"/>',
        f'      <geom name="fuselage" type="capsule" size="{genome.body_radius:.17g}" '
        f'fromto="{-half:.17g} 0 0 {half:.17g} 0 0" rgba="0.55 0.45 0.35 1"/>',
    ]

    # a hollow spar (research option) weighs its solid share; solid, the
    # paper's, keeps the default density
    spar_density = f' density="{(1.0 - r.spar_hollow) * r.density:.17g}"' \
        if r.spar_hollow > 0.0 else ""

    def emit(parent: str, depth: int) -> None:
        for s in children.get(parent, []):
            pad = "  " * depth
            lines.append(f'{pad}<body name="{s.name}" pos="{_fmt(s.rel_pos)}" '
                         f'quat="{_fmt(_quat(s.rel_rot))}">')
            for dof, axis, lim in (("theta", s.theta_axis, r.theta_motion),
                                   ("psi", s.psi_axis, s.psi_range)):
                _, _, arm, k, ref = (gains or {}).get(f"{s.name}_{dof}", _NO_GAINS)
                spring = f' stiffness="{k:.17g}" springref="{ref:.17g}"' if k > 0 else ""
                lines.append(f'{pad}  <joint name="{s.name}_{dof}" type="hinge" '
                             f'axis="{_fmt(axis)}" range="{-lim:.17g} {lim:.17g}" '
                             f'armature="{arm:.17g}"{spring}/>')
            lines.append(f'{pad}  <geom type="capsule" size="{r.wing_radius:.17g}" '
                         f'fromto="0 0 0 0 0 {s.length:.17g}"{spar_density} '
                         'rgba="0.3 0.3 0.35 1"/>')
            emit(s.name, depth + 1)
            lines.append(f'{pad}</body>')

    emit("fuselage", 3)
    lines += ['    </body>', '  </worldbody>', '  <actuator>']
    for s in segments:
        for dof in ("theta", "psi"):
            j = f"{s.name}_{dof}"
            kp, kv = (gains or {}).get(j, _NO_GAINS)[:2]
            lines.append(f'    <position name="{j}" joint="{j}" kp="{kp:.17g}" '
                         f'kv="{kv:.17g}"/>')
    lines += ['  </actuator>', '</mujoco>', '']
    return "\n".join(lines)


def _servo_sizing(model: mujoco.MjModel, cfg: Config) -> tuple[np.ndarray, ...]:
    """Per actuator: composite (locked outboard) inertia about the joint axis
    and the outboard mass moment, at the rest pose."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    n = model.nu
    inertia, moment = np.zeros(n), np.zeros(n)
    subtree = _subtrees(model.body_parentid)
    # MjModel/MjData fields are read once (each access builds a new array view),
    # as Python floats: the sums below run in a fixed order, with no BLAS
    xaxis, xanchor, xipos = data.xaxis.tolist(), data.xanchor.tolist(), data.xipos.tolist()
    ximat = data.ximat.tolist()  # row-major: the body axes are its columns
    body_inertia, body_mass = model.body_inertia.tolist(), model.body_mass.tolist()
    joint_body = model.jnt_bodyid.tolist()
    for a, j in enumerate(model.actuator_trnid[:, 0].tolist()):
        (ax, ay, az), (ox, oy, oz) = xaxis[j], xanchor[j]
        for k in subtree[joint_body[j]]:
            rx, ry, rz = xipos[k][0] - ox, xipos[k][1] - oy, xipos[k][2] - oz
            along = rx * ax + ry * ay + rz * az
            px, py, pz = rx - along * ax, ry - along * ay, rz - along * az
            perp2 = px * px + py * py + pz * pz
            m = ximat[k]  # the axis in body k's frame: ximat^T axis
            lx = m[0] * ax + m[3] * ay + m[6] * az
            ly = m[1] * ax + m[4] * ay + m[7] * az
            lz = m[2] * ax + m[5] * ay + m[8] * az
            ix, iy, iz = body_inertia[k]
            inertia[a] += (lx * (ix * lx) + ly * (iy * ly) + lz * (iz * lz)) + body_mass[k] * perp2
            moment[a] += body_mass[k] * math.sqrt(perp2)
    return inertia, moment


def _subtrees(parent: np.ndarray) -> list[list[int]]:
    """For each body, itself and its descendants in increasing id (not the world's)."""
    out: list[list[int]] = [[] for _ in parent]
    for k in range(1, len(parent)):
        b = k
        while b > 0:
            out[b].append(k)
            b = parent[b]
    return out


def _springs(cfg: Config, genome: Genome, inertia: np.ndarray, amplitudes: list[float],
             points: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
    """Per actuator, the research option of elastic wings (`servo.elastic`):
    the joint spring's stiffness, `elastic` · I · (2π / cycle)² with I the
    servo's sizing inertia (armature included), and its rest, the joint's
    mean target amplitude · mean(U) (`controller_mean`), so a wing held at
    its mean pose feels no spring. Zero stiffness when the option is off."""
    n = len(amplitudes)
    if cfg.servo.elastic <= 0.0:
        return np.zeros(n), np.zeros(n)
    w = 2.0 * math.pi / genome.cycle
    stiffness = cfg.servo.elastic * inertia * (w * w)
    rest = np.array([a * controller_mean(p) for a, p in zip(amplitudes, points, strict=True)])
    return stiffness, rest


def develop(genome: Genome, cfg: Config | None = None, energy: bool = False) -> Creature:
    """Build the MuJoCo creature for `genome` (validated by the caller)."""
    cfg = cfg or Config()
    segments = wing_segments(genome, cfg)
    model = mujoco.MjModel.from_xml_string(build_xml(genome, cfg, energy=energy,
                                                     segments=segments))
    inertia, moment = _servo_sizing(model, cfg)
    omega, zeta = cfg.servo.omega, cfg.servo.zeta
    armature = cfg.servo.armature * inertia
    inertia = inertia + armature  # the servo also drives its rotor
    kp = inertia * omega**2
    kv = 2.0 * zeta * np.sqrt(kp * inertia)
    tau_max = cfg.servo.torque_limit * cfg.sim.gravity * moment
    # MuJoCo's implicit step damps each servo with this velocity gain, the
    # slope of the PD law at the step's end in the end velocity (the law holds
    # the step's end position q + dt q̇' too): so it solves that law exactly
    # for every servo inside its torque limit (docs/model.md, "Servos")
    kv_step = kv + cfg.sim.substep * kp
    model.actuator_gainprm[:, 0] = kp
    model.actuator_biasprm[:, 1] = -kp
    model.actuator_biasprm[:, 2] = -kv_step
    model.dof_armature[model.jnt_dofadr[model.actuator_trnid[:, 0]]] = armature
    # constants derived at compile time (dof_invweight0, which sets how soft
    # the joint limits are, actuator_acc0, ...) depend on the armature: redo
    # them so this model flies exactly like its exported MJCF
    mujoco.mj_setConst(model, mujoco.MjData(model))
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(model.nu)]
    seg_of = {s.name: genome.segments[int(s.name[1:])] for s in segments}
    amplitudes, points = [], []
    for nm in names:
        seg_name, dof = nm.rsplit("_", 1)
        g = seg_of[seg_name]
        if dof == "theta":
            amplitudes.append(cfg.genome.theta_motion)
            points.append(g.theta_controller)
        else:
            amplitudes.append(g.psi)
            points.append(g.psi_controller)
    stiffness, rest = _springs(cfg, genome, inertia, amplitudes, points)
    joints = model.actuator_trnid[:, 0]
    model.jnt_stiffness[joints] = stiffness
    model.qpos_spring[model.jnt_qposadr[joints]] = rest
    gains = {nm: (float(kp[a]), float(kv_step[a]), float(armature[a]), float(stiffness[a]),
                  float(rest[a])) for a, nm in enumerate(names)}

    films = []
    for s in segments:
        if s.film is not None:
            films.append(Film(body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, s.name),
                              vertices=s.film))
    tail_vertex = np.array([-(genome.body_length / 2 + genome.body_radius), 0.0, 0.0])
    spec = creature_spec(genome, cfg, model, films, np.array(amplitudes), points, kp, kv, tau_max,
                         tail_vertex)
    core = _core.Creature(model, spec)
    return Creature(genome=genome, config=cfg, model=model, gains=gains, segments=segments,
                    energy=energy, films=films,
                    joint_names=names, amplitudes=np.array(amplitudes), kp=kp, kv=kv,
                    tau_max=tau_max, mass=float(model.body_mass.sum()),
                    tail_vertex=tail_vertex, spec=spec, core=core)


def creature_spec(genome: Genome, cfg: Config, model: mujoco.MjModel, films: list[Film],
                  amplitudes: np.ndarray, points: list, kp: np.ndarray, kv: np.ndarray,
                  tau_max: np.ndarray, tail_vertex: np.ndarray) -> _core.CreatureSpec:
    """The C++ core's description of a developed creature, every field set:
    `_core.Creature(model, spec)` flies it. `points` holds each actuator's
    control points, in actuator order."""
    joints = model.actuator_trnid[:, 0]
    spec = _core.CreatureSpec()
    spec.fuselage_body = 1
    spec.fuselage_radius, spec.fuselage_length = genome.body_radius, genome.body_length
    spec.tail_radius, spec.tail_vertex = genome.tail.radius, tail_vertex.tolist()
    spec.tail_bend, spec.tail_twist, spec.tail_spread = genome.tail.bend, 0.0, genome.tail.spread
    spec.film_vertices = np.array([f.vertices for f in films], dtype=np.float64).ravel().tolist()
    spec.film_body = [f.body for f in films]
    spec.film_subdivisions = cfg.aero.film_subdivisions
    spec.film_shielding = cfg.aero.film_shielding
    if cfg.aero.spar_drag:  # every wing body's capsule, as compiled (size: radius, half-length)
        spars = [g for g in range(model.ngeom) if model.geom_bodyid[g] > spec.fuselage_body]
        spec.spar_body = model.geom_bodyid[spars].tolist()
        spec.spar_radius = model.geom_size[spars, 0].tolist()
        spec.spar_length = (2.0 * model.geom_size[spars, 1]).tolist()
    spec.act_qposadr = model.jnt_qposadr[joints].tolist()
    spec.act_dofadr = model.jnt_dofadr[joints].tolist()
    spec.act_amplitude = np.asarray(amplitudes, dtype=np.float64).tolist()
    spec.act_kp, spec.act_kv = np.asarray(kp).tolist(), np.asarray(kv).tolist()
    spec.act_tau_max = np.asarray(tau_max).tolist()
    spec.act_points = np.array(points, dtype=np.float64).ravel().tolist()
    spec.fourier_controller = cfg.sim.controller == "fourier"
    spec.cycle, spec.mass = genome.cycle, float(model.body_mass.sum())
    return spec


def export_mjcf(genome: Genome, cfg: Config | None = None) -> str:
    """Standalone MJCF (gains included) that plain MuJoCo loads."""
    return develop(genome, cfg).xml
