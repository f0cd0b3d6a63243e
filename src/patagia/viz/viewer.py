"""`patagia view`: a web viewer of one flight, built on viser. The flight is
flown once in the C++ loop with recording on; MuJoCo's kinematics then turn
each recorded qpos into body poses, and the browser scene (capsules, films,
tail, trail, path and target) is animated by moving frames, never by
rebuilding meshes. A stage-1 run folder adds a choice of generation and
individual, to watch evolution progress.

viser is imported only inside `serve` (an optional dependency)."""

from __future__ import annotations

import errno
import math
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InputError
from ..model.config import Config
from ..model.genome import Genome
from ..runs import RunDir, RunDirError, generation_numbers, last_population
from .meshes import capsule_mesh, film_meshes, tail_fan

if TYPE_CHECKING:
    from ..model.brain import Brain
    from ..model.paths import FlightPath
    from ..sim.develop import Creature
    from ..sim.flight import Flight

FUSELAGE_RGB = (150, 118, 88)
WING_RGB = (70, 72, 84)
FILM_RGB = (245, 158, 66)
TAIL_RGB = (214, 104, 48)
TRAIL_RGB = (40, 110, 200)
TRAIL_AHEAD_RGB = (185, 195, 210)
PATH_RGB = (30, 70, 230)
TARGET_RGB = (230, 30, 30)
FILM_OPACITY = 0.9
TAIL_SLICES = 12         # triangles of the tail fan
TRAIL_CHUNK = 10         # frames per trail handle (shown once flown)
GRID_CELL = 5.0          # m: cell of the reference grid under the creature
GRID_SECTION = 50.0      # m: its bold lines; the grid moves in steps of this
GRID_SIZE = 600.0        # m
SKY_TOP, SKY_HORIZON = (118, 164, 222), (226, 236, 246)
CAMERA_DIRECTION = np.array([-1.0, 0.6, 0.42])  # from the creature: behind, left, above
CAMERA_DISTANCE = 1.7    # creature spans
TICK = 1.0 / 25.0        # s: the main loop's period
STOP_GRACE = 15.0        # s: from Ctrl-C / SIGTERM to the process's end, at most
SPEEDS = (0.1, 4.0)      # playback speed range (x real time)


class ViewerSetupError(InputError):
    """The viewer cannot start as asked: viser missing, an address it cannot bind."""


# ------------------------------------------------------------ body poses
@dataclass(frozen=True)
class BodyPoses:
    """Every body's world pose at each row of a flight (MuJoCo's kinematics
    of the recorded qpos): what the scene's frames are moved to."""

    pos: np.ndarray   # (T, nbody, 3) world position of each body frame
    quat: np.ndarray  # (T, nbody, 4) world orientation, wxyz
    com: np.ndarray   # (T, 3) fuselage centre (xipos), the camera's anchor


def body_poses(creature: Creature, flight: Flight) -> BodyPoses:
    """mujoco.mj_kinematics of each recorded qpos of `flight` (a sound one)."""
    import mujoco

    model = creature.model
    data = mujoco.MjData(model)
    n = flight.rows
    pos = np.zeros((n, model.nbody, 3))
    quat = np.zeros((n, model.nbody, 4))
    com = np.zeros((n, 3))
    for k in range(n):
        data.qpos[:] = flight.qpos[k]
        mujoco.mj_kinematics(model, data)
        pos[k] = data.xpos
        quat[k] = data.xquat
        com[k] = data.xipos[creature.fuselage_body]
    return BodyPoses(pos=pos, quat=quat, com=com)


# ---------------------------------------------------------------- geometry
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of wxyz quaternions (broadcasting)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def local_poses(parent: np.ndarray, pos: np.ndarray,
                quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World body poses (..., nbody, 3/4) -> poses in each body's parent frame
    (the world's for root bodies). Hinge joints sit at the body origins, so a
    wing body's position in its parent never changes: only its orientation
    has to be sent per frame."""
    conj = quat * np.array([1.0, -1.0, -1.0, -1.0])
    qp = conj[..., parent, :]
    rel = pos - pos[..., parent, :]
    # rotate rel by the parent's inverse: v + 2w(u x v) + 2u x (u x v), u = -vec
    u, w = qp[..., 1:], qp[..., :1]
    t = 2.0 * np.cross(u, rel)
    lpos = rel + w * t + np.cross(u, t)
    lquat = quat_multiply(qp, quat)
    root = parent == 0
    lpos[..., root, :] = pos[..., root, :]
    lquat[..., root, :] = quat[..., root, :]
    return lpos, lquat


def mat2quat(rot: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=np.float64).reshape(9))
    return q


def creature_span(poses: BodyPoses, creature: Creature) -> float:
    """Largest extent of the creature at its first frame (m), for camera framing."""
    pts = poses.pos[0, 1:]
    ends = [pts]
    for f in film_meshes(creature):
        rot = _quat_matrix(poses.quat[0, f.body])
        ends.append(poses.pos[0, f.body] + f.vertices @ rot.T)
    allp = np.vstack(ends)
    return float(max(np.ptp(allp, axis=0).max(), creature.genome.body_length, 0.1))


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    import mujoco

    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return m.reshape(3, 3)


def sky_image(height: int = 128) -> np.ndarray:
    """A vertical sky gradient, (height, 2, 3) uint8."""
    a = np.linspace(0.0, 1.0, height)[:, None] ** 0.8
    rgb = (1 - a) * np.array(SKY_TOP) + a * np.array(SKY_HORIZON)
    return np.repeat(rgb[:, None, :], 2, axis=1).astype(np.uint8)


# -------------------------------------------------------------- run folders
@dataclass
class RunChoices:
    """What a stage-1 run folder offers: each generation's best and the
    checkpointed (last finished) generation's whole population, ranked."""

    folder: Path
    generations: list[int]
    has_best: bool
    checkpoint_generation: int | None
    population: list[Genome]   # best first
    fitness: list[float]

    def generation_labels(self) -> list[str]:
        return (["final best"] if self.has_best else []) + \
            [f"generation {n}" for n in self.generations]

    def individual_labels(self, generation_label: str) -> list[str]:
        """Individuals of that generation (the whole population only for the checkpoint's)."""
        if self.population and generation_label == f"generation {self.checkpoint_generation}":
            return [f"#{k + 1} (fitness {f:.4g})" for k, f in enumerate(self.fitness)]
        return ["best"]

    def genome(self, generation_label: str, individual_label: str, cfg: Config) -> Genome:
        if generation_label == "final best":
            return Genome.load(self.folder / "best.json", cfg.genome)
        number = int(generation_label.split()[-1])
        labels = self.individual_labels(generation_label)
        if len(labels) > 1 and individual_label in labels:
            return self.population[labels.index(individual_label)]
        return Genome.load(RunDir(self.folder).generation_path(number), cfg.genome)


def run_choices(folder: Path, cfg: Config) -> RunChoices:
    """What the stage-1 run folder `folder` offers (RunDirError: nothing to show)."""
    population: list[Genome] = []
    fitness: list[float] = []
    number = None
    try:
        last = last_population(folder, cfg)
        population, fitness, number = last.genomes, last.fitness, last.generation
    except RunDirError:
        pass  # a folder without a usable checkpoint still shows its generations
    choices = RunChoices(folder, generation_numbers(folder), (folder / "best.json").exists(),
                         number, population, fitness)
    if not choices.generation_labels():
        raise RunDirError(f"run folder {folder} has no best.json and no finished generation")
    return choices


# ------------------------------------------------------------------ scene
class Viewer:
    """The viser scene and GUI of one flight at a time, and its playback."""

    def __init__(self, server: Any, cfg: Config, steps: int, brain: Brain | None,
                 path: FlightPath | None, choices: RunChoices | None,
                 playing: bool = True) -> None:
        self.server = server
        self.cfg = cfg
        self.steps = steps
        self.brain = brain
        self.path = path
        self.choices = choices
        self.lock = threading.RLock()
        self.playing = playing
        self.clock = 0.0   # playback time (s)
        self.shown = -1    # frame on screen
        self.follow_offset = np.zeros(3)
        self.flight: Flight | None = None   # the shown flight (its sound part)
        self.poses: BodyPoses | None = None
        self.creature: Creature | None = None
        self.handles: list[Any] = []
        self.body_frames: dict[int, Any] = {}
        self.tail_frame: Any = None
        self.tail_mesh: Any = None
        self.tail_spread = 0.0
        self.trail_chunks: list[Any] = []
        self.target: Any = None
        self._build_gui()

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        self.play = gui.add_button("Pause" if self.playing else "Play",
                                   hint="play / pause the flight")
        self.time = gui.add_slider("time (s)", min=0.0, max=1.0, step=self.cfg.sim.control_dt,
                                   initial_value=0.0)
        self.speed = gui.add_slider("speed (x)", min=SPEEDS[0], max=SPEEDS[1], step=0.05,
                                    initial_value=1.0)
        self.loop = gui.add_checkbox("loop", initial_value=True)
        self.follow = gui.add_checkbox("camera follow", initial_value=True,
                                       hint="keep the creature at the centre of the view")
        self.status = gui.add_markdown("")
        self.generation = self.individual = None
        self._switching = False
        if self.choices is not None:
            with gui.add_folder("Run"):
                labels = self.choices.generation_labels()
                self.generation = gui.add_dropdown("generation", labels,
                                                   initial_value=labels[0])
                self.individual = gui.add_dropdown(
                    "individual", self.choices.individual_labels(labels[0]))
                self.run_info = gui.add_markdown("")

            @self.generation.on_update
            def _(_event: Any) -> None:
                self._switching = True  # new options reset the individual: load once
                try:
                    self.individual.options = self.choices.individual_labels(
                        self.generation.value)
                finally:
                    self._switching = False
                self._load_choice()

            @self.individual.on_update
            def _(_event: Any) -> None:
                if not self._switching:
                    self._load_choice()

        @self.play.on_click
        def _(_event: Any) -> None:
            self.set_playing(not self.playing)

        @self.time.on_update
        def _(event: Any) -> None:
            with self.lock:
                if event.client is not None:  # the user moved it: playback follows
                    self.clock = float(self.time.value)
                self.show(self._frame_at(float(self.time.value)))

        @self.follow.on_update
        def _(_event: Any) -> None:
            with self.lock:
                self.shown = -1
                self.show(self._frame_at(float(self.time.value)))

    def set_playing(self, playing: bool) -> None:
        with self.lock:
            self.playing = playing
            self.play.label = "Pause" if playing else "Play"

    def _frame_at(self, t: float) -> int:
        if self.flight is None:
            return 0
        return int(np.clip(round(t / self.cfg.sim.control_dt), 0, self.flight.rows - 1))

    def _load_choice(self) -> None:
        from ..model.genome import GenomeError
        from ..sim.flight import FlightError

        try:
            genome = self.choices.genome(self.generation.value, self.individual.value,
                                         self.cfg)
            self.load(genome)
        except (GenomeError, FlightError, OSError) as e:  # a file spoilt since the start
            self.run_info.content = f"cannot show this choice: {e}"

    # ---------------------------------------------------------------- scene
    def load(self, genome: Genome) -> None:
        """Fly `genome` and replace the creature in the scene."""
        from ..sim.develop import develop
        from ..sim.flight import fly_one

        creature = develop(genome, self.cfg)
        # a blow-up can leave non-finite rows at the end: show the sound part
        flight = fly_one(creature, self.cfg, self.steps, self.brain, self.path).sound()
        poses = body_poses(creature, flight)
        with self.lock, self.server.atomic():
            for h in self.handles:
                h.remove()
            self.handles, self.trail_chunks = [], []
            self.creature, self.flight, self.poses = creature, flight, poses
            self._add_scene(creature, flight, poses)
            self.time.max = max(round(float(flight.time[-1]), 6), self.cfg.sim.control_dt)
            self.clock = 0.0
            self.shown = -1
            self.time.value = 0.0
            self.show(0)
        r = flight.result
        if self.choices is not None:
            self.run_info.content = (f"fitness {r.fitness:.4g} · aloft {r.time_aloft:.3g} s "
                                     f"({r.end_reason})")

    def _add(self, handle: Any) -> Any:
        self.handles.append(handle)
        return handle

    def _add_scene(self, creature: Creature, flight: Flight, poses: BodyPoses) -> None:
        import mujoco

        scene = self.server.scene
        model = creature.model
        span = creature_span(poses, creature)
        self.span = span
        self.world = self._add(scene.add_frame("/world", show_axes=False))
        # one frame per body, nested like MuJoCo's tree; the meshes hang on them
        parent = model.body_parentid.copy()
        self.local_pos, self.local_quat = local_poses(parent, poses.pos, poses.quat)
        self.sent_pos = np.full((model.nbody, 3), np.nan)
        names = {0: "/world"}
        for b in range(1, model.nbody):  # parents come before their children
            names[b] = f"{names[int(parent[b])]}/b{b}"
            self.body_frames[b] = self._add(scene.add_frame(names[b], show_axes=False))
        self.body_names = names
        fus = creature.fuselage_body
        for gid in range(model.ngeom):
            if model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_CAPSULE:
                continue
            b = int(model.geom_bodyid[gid])
            verts, faces = capsule_mesh(float(model.geom_size[gid, 0]),
                                        float(model.geom_size[gid, 1]))
            self._add(scene.add_mesh_simple(
                f"{names[b]}/geom{gid}", verts, faces,
                color=FUSELAGE_RGB if b == fus else WING_RGB,
                position=model.geom_pos[gid].copy(), wxyz=model.geom_quat[gid].copy(),
                cast_shadow=False, receive_shadow=False))
        for k, film in enumerate(film_meshes(creature)):
            self._add(scene.add_mesh_simple(
                f"{names[film.body]}/film{k}", film.vertices, film.faces, color=FILM_RGB,
                opacity=FILM_OPACITY, side="double", flat_shading=True, cast_shadow=False,
                receive_shadow=False))
        g = creature.genome
        self.tail_frame = self.tail_mesh = None
        if g.tail.radius > 0:
            self.tail_frame = self._add(scene.add_frame(
                f"{names[fus]}/tail", show_axes=False, position=creature.tail_vertex.copy()))
            self.tail_spread = float(flight.tail[0, 2])
            verts, faces = tail_fan(g.tail.radius, self.tail_spread, TAIL_SLICES)
            self.tail_mesh = self._add(scene.add_mesh_simple(
                f"{names[fus]}/tail/fan", verts, faces, color=TAIL_RGB, side="double",
                flat_shading=True, cast_shadow=False, receive_shadow=False))
        # trail: the whole flight faint, the part flown so far bright (chunks shown in turn)
        com = poses.com
        segs = np.stack([com[:-1], com[1:]], axis=1) if len(com) > 1 else np.zeros((0, 2, 3))
        if len(segs):
            self._add(scene.add_line_segments("/world/trail_all", segs, TRAIL_AHEAD_RGB,
                                              thickness=1.5, thickness_units="screen"))
            for c in range(0, len(segs), TRAIL_CHUNK):
                self.trail_chunks.append(self._add(scene.add_line_segments(
                    f"/world/trail/{c:05d}", segs[c:c + TRAIL_CHUNK], TRAIL_RGB,
                    thickness=3.0, thickness_units="screen", visible=False)))
        if flight.path is not None:
            w = flight.path_world
            self._add(scene.add_line_segments(
                "/world/path", np.stack([w[:-1], w[1:]], axis=1), PATH_RGB, thickness=2.5,
                thickness_units="screen"))
        self.target = None
        if flight.path_target is not None:
            self.target = self._add(scene.add_icosphere(
                "/world/target", radius=max(0.3 * span, 0.3), color=TARGET_RGB,
                cast_shadow=False, receive_shadow=False))
        self.grid = self._add(scene.add_grid(
            "/world/grid", width=GRID_SIZE, height=GRID_SIZE, cell_size=GRID_CELL,
            section_size=GRID_SECTION, cell_color=(150, 160, 175), section_color=(95, 105, 125),
            section_thickness=1.5, fade_distance=GRID_SIZE / 3, fade_from="camera",
            shadow_opacity=0.0))
        self._frame_camera(span)

    def _frame_camera(self, span: float) -> None:
        """Behind, beside and above the creature (at the origin while following)."""
        cam = self.server.initial_camera
        eye = CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION) * CAMERA_DISTANCE * span
        cam.position = tuple(eye)
        cam.look_at = (0.0, 0.0, 0.0)
        cam.up = (0.0, 0.0, 1.0)
        cam.near = max(0.01 * span, 0.005)
        cam.far = 20000.0
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.position = tuple(eye)
                client.camera.look_at = (0.0, 0.0, 0.0)

    def show(self, frame: int) -> None:
        """Put the scene at `frame`: move body frames, trail and target."""
        from ..sim.develop import tail_frame

        f, poses = self.flight, self.poses
        if f is None or poses is None or frame == self.shown:
            return
        com = poses.com
        with self.lock, self.server.atomic():
            if self.follow.value:
                self.follow_offset = com[frame].copy()
            self.world.position = -self.follow_offset
            for b, h in self.body_frames.items():
                p = self.local_pos[frame, b]
                if not np.allclose(p, self.sent_pos[b], rtol=0.0, atol=1e-9):
                    h.position = p
                    self.sent_pos[b] = p
                h.wxyz = self.local_quat[frame, b]
            if self.tail_frame is not None:
                bend, twist, spread = f.tail[frame]
                self.tail_frame.wxyz = mat2quat(tail_frame(bend, twist))
                if abs(spread - self.tail_spread) > math.radians(1.0):
                    # only the spread changes the fan's shape (a brain's tail output)
                    self.tail_spread = float(spread)
                    self.tail_mesh.vertices = tail_fan(
                        self.creature.genome.tail.radius, self.tail_spread,
                        TAIL_SLICES)[0].astype(np.float32)
            lit = frame // TRAIL_CHUNK
            for c, h in enumerate(self.trail_chunks):
                visible = c < lit
                if h.visible != visible:
                    h.visible = visible
            if self.target is not None:
                self.target.position = f.path_target[frame]
            # a reference plane some spans below, its lines fixed in the world
            c = com[frame]
            self.grid.position = (round(c[0] / GRID_SECTION) * GRID_SECTION,
                                  round(c[1] / GRID_SECTION) * GRID_SECTION, c[2] - 3 * self.span)
            self.shown = frame
        t, p = f.time[frame], com[frame]
        text = (f"**t = {t:.2f} s** · altitude {p[2]:.1f} m · forward {p[0]:.1f} m · "
                f"speed {np.linalg.norm(f.qvel[frame, :3]):.1f} m/s")
        if f.path_target is not None:
            text += f" · to target {np.linalg.norm(f.path_target[frame] - p):.1f} m"
        if frame == f.rows - 1:
            text += f" · end: {f.result.end_reason}"
        self.status.content = text

    # ------------------------------------------------------------- playback
    def tick(self, wall_dt: float) -> None:
        """Advance playback by `wall_dt` seconds of wall time."""
        with self.lock:
            if not self.playing or self.flight is None:
                return
            end = float(self.flight.time[-1])
            self.clock += wall_dt * float(self.speed.value)
            if self.clock > end:
                if self.loop.value:
                    self.clock = 0.0
                else:
                    self.clock = end
                    self.set_playing(False)
            dt = self.cfg.sim.control_dt
            self.time.value = round(round(self.clock / dt) * dt, 9)


def serve(genome: Genome, cfg: Config, steps: int, host: str, port: int,
          brain: Brain | None = None, path: FlightPath | None = None,
          choices: RunChoices | None = None, playing: bool = True,
          announce: Callable[[str], None] = print) -> None:
    """Run the viewer until Ctrl-C (SIGINT) or SIGTERM."""
    try:
        import viser
    except ImportError:
        raise ViewerSetupError("patagia view needs viser: pip install viser") from None
    stop, stopped = threading.Event(), threading.Event()
    # SIGINT (Ctrl-C) and SIGTERM both stop the loop, from before the server
    # starts. SIGINT is handled here, not left to Python's KeyboardInterrupt,
    # which never comes when the viewer was started with SIGINT ignored (a
    # background job of a non-interactive shell). The first one also starts a
    # watchdog that ends the process if it outlives the stop by STOP_GRACE.

    def request_stop(*_: Any) -> None:
        if not stop.is_set():
            stop.set()
            threading.Thread(target=_end_process_after, args=(STOP_GRACE, stopped),
                             daemon=True, name="patagia-stop-watchdog").start()

    check_bind(host, port)  # viser would try 1000 ports and then wait forever
    previous = {sig: signal.signal(sig, request_stop)
                for sig in (signal.SIGINT, signal.SIGTERM)} \
        if threading.current_thread() is threading.main_thread() else {}
    try:
        server = viser.ViserServer(host=host, port=port, label="patagia", verbose=False)
    except OSError as e:
        _restore(previous)
        raise ViewerSetupError(f"cannot serve on {host}:{port}: {e.strerror or e}") from None
    try:
        server.scene.set_up_direction("+z")
        server.scene.set_background_image(sky_image(), format="png")
        server.scene.configure_default_lights(cast_shadow=False)  # software WebGL too
        server.scene.configure_environment_map(None)  # its reflections wash colours out
        server.scene.add_light_hemisphere("/sky_light", sky_color=SKY_TOP,
                                          ground_color=(120, 112, 100), intensity=1.2)
        viewer = Viewer(server, cfg, steps, brain, path, choices, playing)
        viewer.load(genome)
        shown_host = "localhost" if host in ("0.0.0.0", "::") else host
        if ":" in shown_host:
            shown_host = f"[{shown_host}]"
        announce(f"patagia view: open http://{shown_host}:{server.get_port()} "
                 "(Ctrl-C to stop)")
        last = time.perf_counter()
        while not stop.is_set():
            stop.wait(TICK)
            now = time.perf_counter()
            viewer.tick(now - last)
            last = now
    finally:
        server.stop()
        _restore(previous)
    announce("patagia view: stopped")
    stopped.set()


def check_bind(host: str, port: int) -> None:
    """Refuse (ViewerSetupError) an address the viewer cannot serve on: bind a
    plain socket to each of (host, port)'s addresses and give it back (a bind
    sends nothing). A port in use is left to viser, which serves on the next
    free one; any other failure (an address not of this machine, no right to
    the port, a host that does not resolve) would make viser's start try 1000
    ports and then hang, waiting for a server that never comes."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
    except (OSError, UnicodeError) as e:
        raise ViewerSetupError(f"cannot serve on {host}:{port}: {e}") from None
    for family, kind, proto, _, address in infos:
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server
            try:
                s.bind(address)
            except OSError as e:
                if e.errno != errno.EADDRINUSE:
                    raise ViewerSetupError(f"cannot serve on {host}:{port}: "
                                           f"{e.strerror or e}") from None


def _end_process_after(seconds: float, stopped: threading.Event) -> None:
    """End the process `seconds` after a stop was asked for, if it still runs:
    exit code 0 when the viewer had `stopped`, 1 when it had not.

    viser runs callbacks on a pool whose threads are not daemons, and Python's
    exit waits for them; one caught in a callback when the server's event loop
    stopped held a CI run's viewer past 30 s after Ctrl-C. A stop the user asked
    for ends the process regardless: the viewer has nothing to save. The stuck
    threads' stacks go to stderr, for a bug report."""
    import faulthandler
    import os

    time.sleep(seconds)
    print(f"patagia view: still running {seconds:g} s after the stop; ending it "
          "(thread stacks follow)", file=sys.stderr, flush=True)
    faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
    sys.stdout.flush()
    os._exit(0 if stopped.is_set() else 1)


def _restore(handlers: dict) -> None:
    for sig, handler in handlers.items():
        signal.signal(sig, handler)


# -------------------------------------------------------------------- CLI
