"""`patagia render`: video and stills of a flight. MuJoCo's offscreen Renderer
draws a render-only copy of the creature's MJCF (films and tail as thin
meshes, sky, checker ground, sun) from a chase camera; force arrows, a trail
and a path/target overlay are added to the scene each frame.

The OpenGL backend (EGL, else OSMesa) is probed in a subprocess and chosen
before MuJoCo's rendering is used, so import nothing of MuJoCo at module level.
"""

from __future__ import annotations

import ctypes.util
import importlib
import importlib.util
import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InputError
from ..files import atomic_open, atomic_path
from .meshes import film_meshes, prism, tail_triangles

if TYPE_CHECKING:
    from ..model.config import Config
    from ..sim.develop import Creature
    from ..sim.flight import Flight


class RenderError(InputError):
    """Rendering cannot run here: no offscreen OpenGL (one line naming what to install)."""


# (MUJOCO_GL value, shared library, Debian package), in order of preference
GL_BACKENDS = (("egl", "EGL", "libegl1"), ("osmesa", "OSMesa", "libosmesa6"))

FILM_GROUP = 3    # geom group of the films in the render model
TAIL_GROUP = 4    # geom group of the tail
GROUND_GROUP = 2  # the ground plane (hidden in strips, whose poses are laid out, not flown)
FILM_THICKNESS = 0.008  # m; films and tail are drawn as thin prisms
FILM_RGBA = (0.96, 0.62, 0.26, 1.0)
TAIL_RGBA = (0.85, 0.42, 0.20, 1.0)
TRAIL_RGBA = (1.0, 1.0, 1.0, 0.9)
STRIP_LINE_RGBA = (0.35, 0.38, 0.45, 1.0)
PATH_RGBA = (0.15, 0.35, 0.95, 1.0)
TARGET_RGBA = (0.95, 0.1, 0.1, 1.0)
LIFT_RGBA = (0.1, 0.75, 0.2, 1.0)
EXTENT = 10.0     # m: MuJoCo scales znear/zfar by the model extent
ZFAR = 40000.0    # m: the skybox sphere sits near zfar; far enough for a flat horizon from 1000 m
GROUND_SQUARE = 25.0  # m: checker square of the ground
GROUND_HALF = 100000.0  # m: half side of the ground plane
FOG = (400.0, 15000.0)  # m: distance fog on the ground gives a sense of altitude
HORIZON_RGBA = (0.72, 0.81, 0.94, 1.0)
STRIP_EVERY = 30  # control steps between poses of a strip (the paper's Fig. 18)

_backend: str | None = None


# ------------------------------------------------------------------ OpenGL
_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string(
    '<mujoco><visual><headlight ambient="1 1 1"/></visual>'
    '<worldbody><geom type="sphere" size="1"/></worldbody></mujoco>')
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 32, 32)
r.update_scene(d)
img = r.render()
r.close()
assert img.shape == (32, 32, 3) and img.max() > 0, "blank probe image"
"""


def _probe(backend: str) -> tuple[bool, str]:
    """Whether MuJoCo renders offscreen with MUJOCO_GL=backend (a subprocess,
    as the backend is fixed when MuJoCo's GL context module is imported)."""
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                           text=True, timeout=120)
    except subprocess.TimeoutExpired:
        return False, "probe timed out"
    lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
    return p.returncode == 0, (lines[-1] if lines else "")


def _activate(backend: str) -> None:
    os.environ["MUJOCO_GL"] = backend
    os.environ["PYOPENGL_PLATFORM"] = backend
    import mujoco  # noqa: F401
    from mujoco.rendering.classic import gl_context

    if getattr(gl_context, "_MUJOCO_GL", None) != backend:
        # MuJoCo was imported before the backend was chosen: rebind its GLContext
        importlib.reload(gl_context)


def gl_unavailable_message(errors: dict[str, str]) -> str:
    """One line naming what to install when no backend works."""
    missing = [pkg for _, lib, pkg in GL_BACKENDS if ctypes.util.find_library(lib) is None]
    if len(missing) == len(GL_BACKENDS):
        return ("no offscreen OpenGL for rendering: install the Debian package libegl1 (EGL) "
                "or libosmesa6 (OSMesa)")
    if importlib.util.find_spec("OpenGL") is None:
        return "offscreen rendering needs the Python package pyopengl: pip install pyopengl"
    detail = "; ".join(f"{k}: {v}" for k, v in errors.items() if v)
    hint = f" (install the Debian package {' or '.join(missing)})" if missing else ""
    return f"offscreen OpenGL failed with EGL and OSMesa{hint}: {detail}"


def choose_gl_backend() -> str:
    """Pick and activate a working offscreen backend (egl, then osmesa; a
    MUJOCO_GL of egl or osmesa set by the user is tried alone)."""
    global _backend
    if _backend is not None:
        _activate(_backend)
        return _backend
    names = [b[0] for b in GL_BACKENDS]
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user in names:
        names = [user]
    errors: dict[str, str] = {}
    for name in names:
        ok, err = _probe(name)
        if ok:
            _backend = name
            _activate(name)
            return name
        errors[name] = err
    raise RenderError(gl_unavailable_message(errors))


# ------------------------------------------------------------ render model
def _fmt(values: Any) -> str:
    return " ".join(f"{x:.9g}" for x in np.ravel(values))


def render_xml(creature: Creature, width: int, height: int) -> str:
    """A render-only copy of the creature's MJCF: same bodies and joints (so
    its qpos replays as is), plus film and tail meshes, sky, ground and sun."""
    import mujoco

    root = ET.fromstring(creature.xml)
    bodies = {b.get("name"): b for b in root.iter("body")}
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="sky", type="skybox", builtin="gradient",
                  rgb1="0.30 0.52 0.86", rgb2="0.93 0.95 0.98", width="512", height="3072")
    # low-contrast squares without edge lines: a distant checker otherwise shows moire
    ET.SubElement(asset, "texture", name="ground", type="2d", builtin="checker",
                  rgb1="0.45 0.59 0.36", rgb2="0.39 0.53 0.31", width="512", height="512")
    reps = GROUND_HALF / GROUND_SQUARE  # one texture holds 2x2 squares
    ET.SubElement(asset, "material", name="ground", texture="ground",
                  texrepeat=_fmt([reps, reps]), reflectance="0")
    ET.SubElement(asset, "material", name="film", rgba=_fmt(FILM_RGBA), specular="0.2",
                  shininess="0.3")
    ET.SubElement(asset, "material", name="tail", rgba=_fmt(TAIL_RGBA), specular="0.2",
                  shininess="0.3")

    def add_mesh(body: str, name: str, tri: np.ndarray, group: int, material: str) -> None:
        ET.SubElement(asset, "mesh", name=name, vertex=_fmt(prism(tri, FILM_THICKNESS)),
                      inertia="shell")
        ET.SubElement(bodies[body], "geom", name=name, type="mesh", mesh=name,
                      group=str(group), material=material, mass="0", contype="0",
                      conaffinity="0")

    for k, film in enumerate(film_meshes(creature)):
        body = mujoco.mj_id2name(creature.model, mujoco.mjtObj.mjOBJ_BODY, film.body)
        add_mesh(body, f"film{k}", film.vertices[film.faces[0]], FILM_GROUP, "film")
    for k, tri in enumerate(tail_triangles(creature)):
        add_mesh("fuselage", f"tail{k}", tri, TAIL_GROUP, "tail")

    world = root.find("worldbody")
    assert world is not None
    ET.SubElement(world, "light", name="sun", directional="true", pos="0 0 1",
                  dir="-0.35 0.25 -1", diffuse="0.65 0.65 0.62", specular="0.15 0.15 0.15",
                  castshadow="false")
    world.insert(0, ET.Element("geom", name="ground", type="plane", material="ground",
                               size=_fmt([GROUND_HALF, GROUND_HALF, 5000]),
                               contype="0", conaffinity="0", group=str(GROUND_GROUP)))
    ET.SubElement(root, "statistic", extent=f"{EXTENT:g}", center="0 0 0")
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", offwidth=str(width), offheight=str(height), fovy="45")
    ET.SubElement(visual, "map", znear=f"{0.02 / EXTENT:g}", zfar=f"{ZFAR / EXTENT:g}",
                  haze="0.4", fogstart=f"{FOG[0] / EXTENT:g}", fogend=f"{FOG[1] / EXTENT:g}")
    ET.SubElement(visual, "quality", offsamples="8")
    ET.SubElement(visual, "headlight", ambient="0.38 0.38 0.38", diffuse="0.45 0.45 0.45",
                  specular="0.05 0.05 0.05")
    ET.SubElement(visual, "rgba", haze=_fmt(HORIZON_RGBA), fog=_fmt(HORIZON_RGBA))
    return ET.tostring(root, encoding="unicode")


# ----------------------------------------------------------------- overlay
@dataclass(frozen=True)
class View:
    """A free camera: looks at `lookat` from `distance` m; angles in degrees
    (azimuth about z from +x, elevation negative looking down)."""

    lookat: np.ndarray
    azimuth: float
    elevation: float
    distance: float


@dataclass
class Overlay:
    """Extra drawing for a flight: a path polyline (N, 3) world points and
    per-frame target points (stage 2's brain follows them)."""

    path: np.ndarray | None = None
    target: np.ndarray | None = None  # (3,) for the current frame


def _add_geom(scene: Any) -> Any | None:
    if scene.ngeom >= scene.maxgeom:
        return None
    g = scene.geoms[scene.ngeom]
    scene.ngeom += 1
    return g


def add_polyline(scene: Any, points: np.ndarray, rgba: tuple[float, ...],
                 width: float = 3.0) -> None:
    """Line segments through `points` (N, 3); `width` in pixels."""
    import mujoco

    pts = np.asarray(points, dtype=np.float64)
    color = np.asarray(rgba, dtype=np.float32)
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        if not np.all(np.isfinite(a)) or not np.all(np.isfinite(b)) or np.allclose(a, b):
            continue
        g = _add_geom(scene)
        if g is None:
            return
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                            np.eye(3).ravel(), color)
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)


def add_marker(scene: Any, pos: np.ndarray, radius: float, rgba: tuple[float, ...]) -> None:
    import mujoco

    g = _add_geom(scene)
    if g is not None:
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, radius),
                            np.asarray(pos, dtype=np.float64), np.eye(3).ravel(),
                            np.asarray(rgba, dtype=np.float32))


def add_arrow(scene: Any, start: np.ndarray, end: np.ndarray, radius: float,
              rgba: tuple[float, ...]) -> None:
    import mujoco

    if np.linalg.norm(np.asarray(end) - np.asarray(start)) < 1e-9:
        return
    g = _add_geom(scene)
    if g is not None:
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3),
                            np.eye(3).ravel(), np.asarray(rgba, dtype=np.float32))
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, radius,
                             np.asarray(start, dtype=np.float64),
                             np.asarray(end, dtype=np.float64))


def add_triangle(scene: Any, v0: np.ndarray, v1: np.ndarray, v2: np.ndarray,
                 rgba: tuple[float, ...]) -> None:
    """One world-frame triangle. MuJoCo's triangle geom spans (0,0,0),
    (size0,0,0), (0,size1,0) of its frame, so a sheared frame maps it onto any
    triangle; it is drawn from both sides."""
    import mujoco

    a, b = np.asarray(v1, float) - v0, np.asarray(v2, float) - v0
    n = np.cross(a, b)
    la, nn = float(np.linalg.norm(a)), float(np.linalg.norm(n))
    if la < 1e-12 or nn < 1e-12:
        return
    e1, e3 = a / la, n / nn
    e2 = np.cross(e3, e1)
    b1, b2 = float(b @ e1), float(b @ e2)  # b2 = |a x b| / |a| > 0
    mat = np.column_stack([e1, (b1 / b2) * e1 + e2, e3])
    g = _add_geom(scene)
    if g is not None:
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_TRIANGLE, np.array([la, b2, 0.0]),
                            np.asarray(v0, dtype=np.float64), mat.ravel(),
                            np.asarray(rgba, dtype=np.float32))


def draw_overlay(scene: Any, overlay: Overlay | None, marker_radius: float,
                 origin: np.ndarray | None = None) -> None:
    """Draw a path polyline and a target marker (the brain/path overlay); with
    `origin` (the creature) also a line to the target, and a marker that grows
    with its distance so a target tens of metres ahead stays visible."""
    if overlay is None:
        return
    if overlay.path is not None and len(overlay.path) > 1:
        add_polyline(scene, overlay.path, PATH_RGBA, width=4.0)
    if overlay.target is not None:
        radius = marker_radius
        if origin is not None:
            radius = max(radius, 0.02 * float(np.linalg.norm(overlay.target - origin)))
            add_polyline(scene, np.array([origin, overlay.target]), TARGET_RGBA, width=1.5)
        add_marker(scene, overlay.target, radius, TARGET_RGBA)


# ---------------------------------------------------------------- renderer
class FlightRenderer:
    """Draws recorded poses of one creature (qpos of its own model)."""

    def __init__(self, creature: Creature, width: int, height: int,
                 films: bool = True, tail: bool = True, moving_tail: bool = False) -> None:
        """`moving_tail`: the tail's pose changes in flight (a brain drives it),
        so it is drawn each frame from a TailPose instead of the neutral mesh."""
        choose_gl_backend()
        import mujoco

        self.creature = creature
        self.width, self.height = width, height
        self.model = mujoco.MjModel.from_xml_string(render_xml(creature, width, height))
        if self.model.nq != creature.model.nq or self.model.nbody != creature.model.nbody:
            raise RuntimeError("render model does not match the creature model")
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, height, width, max_geom=20000)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[FILM_GROUP] = int(films)
        self.option.geomgroup[TAIL_GROUP] = int(tail and not moving_tail)
        self.draw_tail = tail and moving_tail
        self.strip_option = mujoco.MjvOption()
        self.strip_option.geomgroup[:] = self.option.geomgroup
        self.strip_option.geomgroup[GROUND_GROUP] = 0
        self.perturb = mujoco.MjvPerturb()
        self.radius = self._bounding_radius()

    def _bounding_radius(self) -> float:
        """Radius (m) of the creature about its fuselage at rest, films included."""
        import mujoco

        d = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, d)
        m = self.model
        r = 0.0
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == 0:
                continue
            r = max(r, float(np.linalg.norm(d.geom_xpos[g])) + float(m.geom_rbound[g]))
        return max(r, 0.5)

    def pose(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
        import mujoco

        self.data.qpos[:] = qpos
        self.data.qvel[:] = 0.0 if qvel is None else qvel
        mujoco.mj_forward(self.model, self.data)

    def _camera(self, view: View) -> Any:
        import mujoco

        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = view.lookat
        cam.azimuth, cam.elevation, cam.distance = view.azimuth, view.elevation, view.distance
        return cam

    def add_tail(self, scene: Any, pose: np.ndarray | None) -> None:
        """The tail at `pose` (bend, twist, spread; None: the genome's) as
        triangles on the fuselage at the current pose."""
        if not self.draw_tail:
            return
        tail = self.creature.genome.tail
        bend, twist, spread = (tail.bend, 0.0, tail.spread) if pose is None else pose
        b = self.creature.fuselage_body
        rot, pos = self.data.xmat[b].reshape(3, 3), self.data.xpos[b]
        for tri in tail_triangles(self.creature, bend=bend, twist=twist, spread=spread):
            w = tri @ rot.T + pos
            add_triangle(self.renderer.scene if scene is None else scene, w[0], w[1], w[2],
                         TAIL_RGBA)

    def frame(self, qpos: np.ndarray, view: View, qvel: np.ndarray | None = None,
              overlay: Overlay | None = None, trail: np.ndarray | None = None,
              forces: list[tuple[np.ndarray, np.ndarray]] | None = None,
              tail_pose: np.ndarray | None = None) -> np.ndarray:
        """One RGB image (height, width, 3) of the creature at `qpos`."""
        import mujoco

        self.pose(qpos, qvel)
        self.renderer.update_scene(self.data, camera=self._camera(view),
                                   scene_option=self.option)
        scene = self.renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = 1
        self.add_tail(scene, tail_pose)
        if trail is not None and len(trail) > 1:
            add_polyline(scene, trail, TRAIL_RGBA, width=2.0)
        draw_overlay(scene, overlay, marker_radius=0.15 * self.radius,
                     origin=self.data.xpos[self.creature.fuselage_body].copy())
        for start, end in forces or []:
            add_arrow(scene, start, end, 0.012 * self.radius, LIFT_RGBA)
        return self.renderer.render().copy()

    def fit_view(self, qpos: np.ndarray, view: View, fill: float = 0.9) -> View:
        """`view`'s direction with lookat and distance chosen so that every
        pose of `qpos` (P, nq) fills `fill` of the picture, centred."""
        pts = []
        for q in qpos:
            self.pose(q)
            keep = self.model.geom_bodyid != 0
            centers = self.data.geom_xpos[keep]
            r = self.model.geom_rbound[keep][:, None]
            pts.append(np.vstack([centers + r * s for s in np.vstack([np.eye(3), -np.eye(3)])]))
        pts = np.vstack(pts)
        az, el = math.radians(view.azimuth), math.radians(view.elevation)
        fwd = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        tan_v = math.tan(math.radians(self.model.vis.global_.fovy) / 2)
        tan_h = tan_v * self.width / self.height
        lookat, dist = np.asarray(view.lookat, dtype=float).copy(), view.distance
        for _ in range(20):
            rel = pts - (lookat - dist * fwd)
            z = np.maximum(rel @ fwd, 1e-6)
            u, v = (rel @ right) / (z * tan_h), (rel @ up) / (z * tan_v)
            du, dv = (u.max() + u.min()) / 2, (v.max() + v.min()) / 2
            lookat = lookat + right * du * dist * tan_h + up * dv * dist * tan_v
            half = max((u.max() - u.min()) / 2, (v.max() - v.min()) / 2)
            dist *= half / fill
        return View(lookat=lookat, azimuth=view.azimuth, elevation=view.elevation,
                    distance=dist)

    def strip(self, qpos: np.ndarray, view: View, lines: np.ndarray | None = None,
              tail_poses: np.ndarray | None = None) -> np.ndarray:
        """All poses `qpos` (P, nq) in one scene (a sequential image)."""
        import mujoco

        self.pose(qpos[0])
        self.renderer.update_scene(self.data, camera=self._camera(view),
                                   scene_option=self.strip_option)
        scene = self.renderer.scene
        self.add_tail(scene, None if tail_poses is None else tail_poses[0])
        for k, q in enumerate(qpos[1:], start=1):
            self.pose(q)
            mujoco.mjv_addGeoms(self.model, self.data, self.strip_option, self.perturb,
                                mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
            self.add_tail(scene, None if tail_poses is None else tail_poses[k])
        if lines is not None:
            add_polyline(scene, lines, STRIP_LINE_RGBA, width=2.0)
        return self.renderer.render().copy()

    def patch_forces(self, aero: Any,
                     tail_pose: np.ndarray | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """World (center, force) of every film and tail patch at the current
        pose and velocity (eqs. 2-3 through _core.patch_force); the tail at
        `tail_pose` (bend, twist, spread; None: the genome's)."""
        from .. import _core

        c = self.creature
        d = self.data
        tail = c.genome.tail
        bend, twist, spread = (tail.bend, 0.0, tail.spread) if tail_pose is None else tail_pose
        forward = d.xmat[c.fuselage_body].reshape(3, 3)[:, 0].copy()
        out = []
        for patches in (c.core.film_patches,
                        c.core.tail_patches(float(bend), float(twist), float(spread))):
            for center, normal, area, body in zip(patches["center"], patches["normal"],
                                                  patches["area"], patches["body"],
                                                  strict=True):
                b = int(body)
                rot = d.xmat[b].reshape(3, 3)
                p = d.xpos[b] + rot @ center
                n = rot @ normal
                origin = d.subtree_com[self.model.body_rootid[b]]
                v = d.cvel[b, 3:] + np.cross(d.cvel[b, :3], p - origin)
                f, _ = _core.patch_force(aero, float(area), np.ascontiguousarray(n),
                                         np.ascontiguousarray(forward), np.ascontiguousarray(v))
                out.append((p, np.array(f)))
        return out

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> FlightRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- a flight
def frame_extras(flight: Flight, t: float) -> tuple[Overlay | None, np.ndarray | None]:
    """The path/target overlay and the tail pose to draw at time t (a brain's
    flight; None and None without one)."""
    if flight.path is None:
        return None, None
    k = flight.row(t)
    return Overlay(path=flight.path_world, target=flight.path_target[k]), flight.tail[k]


def interpolate(flight: Flight, t: float) -> tuple[np.ndarray, np.ndarray]:
    """qpos, qvel at time t: linear between recorded rows, the free joint's
    quaternion normalised (rows are 0.05 s apart, small rotations)."""
    times = flight.time
    i = flight.row(t)
    j = min(i + 1, len(times) - 1)
    w = 0.0 if j == i else float(np.clip((t - times[i]) / (times[j] - times[i]), 0.0, 1.0))
    qa, qb = flight.qpos[i], flight.qpos[j]
    qb = qb.copy()
    if np.dot(qa[3:7], qb[3:7]) < 0:
        qb[3:7] *= -1
    q = (1 - w) * qa + w * qb
    q[3:7] /= np.linalg.norm(q[3:7])
    v = (1 - w) * flight.qvel[i] + w * flight.qvel[j]
    return q, v


def chase_views(flight: Flight, times: np.ndarray, distance: float, elevation: float = -20.0,
                side: float = 25.0, tau: float = 1.0) -> list[View]:
    """A camera behind-above the creature, turning with its smoothed heading
    (time constant `tau` s) so flapping does not shake the picture."""
    views = []
    heading: float | None = None
    prev_t = None
    for t in times:
        q, v = interpolate(flight, float(t))
        if math.hypot(v[0], v[1]) > 0.5:
            h = math.atan2(v[1], v[0])
        else:
            rot = np.zeros(9)
            import mujoco

            mujoco.mju_quat2Mat(rot, q[3:7])
            h = math.atan2(rot[3], rot[0])  # body x axis heading
        if heading is None:
            heading = h
        else:
            dt = float(t) - (prev_t if prev_t is not None else float(t))
            a = 1.0 - math.exp(-max(dt, 0.0) / tau)
            heading += a * math.remainder(h - heading, 2 * math.pi)
        prev_t = float(t)
        views.append(View(lookat=q[:3].copy(), azimuth=math.degrees(heading) + side,
                          elevation=elevation, distance=distance))
    return views


def strip_layout(flight: Flight, every: int,
                 radius: float) -> tuple[np.ndarray, View, np.ndarray]:
    """Poses every `every` recorded steps, placed side by side along the
    start heading (spacing ~ the creature's size) with their altitude changes
    scaled like the horizontal spacing: returns the poses' qpos (P, nq), an
    oblique side view direction (fit it with FlightRenderer.fit_view) and the
    display positions (P, 3)."""
    idx = np.arange(0, len(flight.time), max(1, every))
    qpos = flight.qpos[idx].copy()
    pos = qpos[:, :3].copy()
    d = pos[-1] - pos[0]
    heading = math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > 1e-6 else 0.0
    ex = np.array([math.cos(heading), math.sin(heading), 0.0])
    spacing = 1.5 * radius
    n = len(idx)
    steps = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1) if n > 1 else np.zeros(1)
    scale = spacing / max(float(np.mean(steps)), 1e-9)
    dz = (pos[:, 2] - pos[0, 2]) * scale
    limit = 0.35 * max(n - 1, 1) * spacing  # keep the strip wide rather than tall
    if np.ptp(dz) > limit:
        dz *= limit / np.ptp(dz)
    shown = pos[0] + np.arange(n)[:, None] * spacing * ex + dz[:, None] * np.array([0, 0, 1.0])
    qpos[:, :3] = shown
    view = View(lookat=shown.mean(axis=0), azimuth=math.degrees(heading) + 75.0,
                elevation=-22.0, distance=10 * radius)
    return qpos, view, shown


# ---------------------------------------------------------------- writing
def write_video(path: Path, frames: Any, fps: float) -> int:
    """Write an iterable of frames as mp4 (H.264) or gif; returns the count."""
    import imageio.v2 as imageio

    suffix = path.suffix.lower()
    n = 0
    with atomic_path(path, keep_suffix=True) as tmp:  # ffmpeg picks the container by suffix
        if suffix == ".mp4":
            writer = imageio.get_writer(tmp, fps=fps, codec="libx264", quality=8,
                                        macro_block_size=1, pixelformat="yuv420p",
                                        ffmpeg_log_level="error", format="FFMPEG")
        else:
            writer = imageio.get_writer(tmp, mode="I", duration=1000.0 / fps, loop=0,
                                        format="GIF")
        try:
            for img in frames:
                writer.append_data(img)
                n += 1
        finally:
            writer.close()
    return n


def _progress(total: int, label: str) -> Any:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    return Progress(TextColumn(label), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                    TimeRemainingColumn(), console=console, transient=True,
                    disable=not console.is_terminal)


def _force_scale(fr: FlightRenderer, cfg: Config) -> float:
    """Arrow length per newton: a patch carrying its share of the weight is
    drawn 0.6 creature radii long."""
    c = fr.creature
    npatch = len(c.core.film_patches["area"]) + 2
    return 0.6 * fr.radius * npatch / max(c.mass * cfg.sim.gravity, 1e-9)


def _draw(fr: FlightRenderer, flight: Flight, t: float, view: View,
          aero: Any = None, force_scale: float = 0.0) -> np.ndarray:
    """The frame at time t: pose, trail, stage-2 path/target/tail, and force
    arrows when `aero` is given."""
    q, v = interpolate(flight, t)
    overlay, tail_pose = frame_extras(flight, t)
    fr.pose(q, v)
    arrows = None
    if aero is not None:
        arrows = [(p, p + _clamp(f * force_scale, 1.2 * fr.radius))
                  for p, f in fr.patch_forces(aero, tail_pose)]
    return fr.frame(q, view, qvel=v, overlay=overlay, trail=_trail(flight, t), forces=arrows,
                    tail_pose=tail_pose)


def render_video(creature: Creature, cfg: Config, flight: Flight, path: Path, width: int,
                 height: int, fps: float, forces: bool = False, films: bool = True) -> int:
    """Frames of `flight` at `fps` from the chase camera into `path`."""
    from ..sim.episode import aero_params

    times = np.arange(0.0, float(flight.time[-1]) + 1e-9, 1.0 / fps)
    with FlightRenderer(creature, width, height, films=films,
                        moving_tail=flight.outputs is not None) as fr:
        views = chase_views(flight, times, distance=2.6 * fr.radius)
        aero = aero_params(cfg, True) if forces else None
        scale = _force_scale(fr, cfg)

        def frames():
            with _progress(len(times), f"rendering {path.name}") as bar:
                task = bar.add_task("render", total=len(times))
                for t, view in zip(times, views, strict=True):
                    yield _draw(fr, flight, float(t), view, aero, scale)
                    bar.advance(task)

        return write_video(path, frames(), fps)


def _clamp(v: np.ndarray, length: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= length else v * (length / n)


def _trail(flight: Flight, t: float, seconds: float = 3.0) -> np.ndarray:
    keep = (flight.time <= t) & (flight.time >= t - seconds)
    pts = flight.qpos[keep, :3]
    q, _ = interpolate(flight, t)
    return np.vstack([pts, q[None, :3]])


def render_still(creature: Creature, cfg: Config, flight: Flight, path: Path, width: int,
                 height: int, at: float | None, every: int = STRIP_EVERY,
                 films: bool = True, forces: bool = False) -> np.ndarray:
    """A PNG: the chase frame at time `at`, or (None) the sequential strip."""
    import imageio.v2 as imageio

    from ..sim.episode import aero_params

    with FlightRenderer(creature, width, height, films=films,
                        moving_tail=flight.outputs is not None) as fr:
        if at is None:
            qpos, view, shown = strip_layout(flight, every, fr.radius)
            view = fr.fit_view(qpos, view)
            poses = None if flight.outputs is None else flight.tail[::max(1, every)]
            img = fr.strip(qpos, view, lines=shown, tail_poses=poses)
        else:
            t = float(np.clip(at, 0.0, flight.time[-1]))
            # the chase camera's heading is smoothed over the flight so far
            times = np.arange(0.0, t + 1e-9, 0.05) if t > 0 else np.array([0.0])
            view = chase_views(flight, times, distance=2.6 * fr.radius)[-1]
            img = _draw(fr, flight, t, view, aero_params(cfg, True) if forces else None,
                        _force_scale(fr, cfg))
    with atomic_open(path, "wb") as f:
        imageio.imwrite(f, img, format="PNG")
    return img


# --------------------------------------------------------------------- CLI
