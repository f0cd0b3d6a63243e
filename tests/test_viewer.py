"""`patagia view`: the precomputed flight and scene geometry against MuJoCo
and the C++ core, run folders, CLI errors, and the real viewer driven in
Debian's headless chromium (software WebGL) with playwright."""

from __future__ import annotations

import io
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time

import mujoco
import numpy as np
import pytest

from patagia import cli
from patagia.cli import view as view_command
from patagia.model.brain import Brain, Layout
from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.model.paths import builtin
from patagia.sim.develop import develop
from patagia.sim.flight import fly_one
from patagia.viz import viewer

# software WebGL in headless chromium: ANGLE on SwiftShader (Vulkan)
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
SEED = 4  # a random genome whose films are large from the viewer's camera


@pytest.fixture(scope="module")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="module")
def creature(cfg):
    return develop(random_genome(np.random.default_rng(SEED), cfg.genome), cfg)


@pytest.fixture(scope="module")
def flight(creature, cfg):
    return fly_one(creature, cfg, steps=40)


@pytest.fixture(scope="module")
def poses(creature, flight):
    return viewer.body_poses(creature, flight)


# ------------------------------------------------------------ flight, geometry
def test_frames_are_mujoco_kinematics_of_the_recorded_qpos(creature, flight, poses):
    rec = flight.result.recording
    assert flight.rows == len(rec["time"]) == len(poses.pos) == 41
    data = mujoco.MjData(creature.model)
    for k in (0, 17, 40):
        data.qpos[:] = rec["qpos"][k]
        mujoco.mj_kinematics(creature.model, data)
        np.testing.assert_allclose(poses.pos[k], data.xpos, atol=1e-12)
        np.testing.assert_allclose(poses.quat[k], data.xquat, atol=1e-12)
        np.testing.assert_allclose(poses.com[k], data.xipos[1], atol=1e-12)
    # the flight moves: +x at about the start speed
    assert poses.com[-1, 0] - poses.com[0, 0] == pytest.approx(50.0 * 2.0, rel=0.2)
    # without a brain the tail holds the genome's pose all along
    t = creature.genome.tail
    np.testing.assert_array_equal(flight.tail, np.tile([t.bend, 0.0, t.spread], (41, 1)))


def test_nested_body_frames_recompose_the_world_poses(creature, poses):
    model = creature.model
    parent = model.body_parentid
    lpos, lquat = viewer.local_poses(parent, poses.pos, poses.quat)
    # hinges at the body origins: a wing body never moves in its parent's frame
    np.testing.assert_allclose(lpos[:, 2:], np.broadcast_to(model.body_pos[2:], lpos[:, 2:].shape),
                               atol=1e-12)
    for k in (3, 40):
        for b in range(2, model.nbody):
            p = parent[b]
            rp = np.zeros(9)
            mujoco.mju_quat2Mat(rp, poses.quat[k, p])
            rp = rp.reshape(3, 3)
            np.testing.assert_allclose(poses.pos[k, p] + rp @ lpos[k, b],
                                       poses.pos[k, b], atol=1e-12)
            q = np.zeros(4)
            mujoco.mju_mulQuat(q, poses.quat[k, p], lquat[k, b])
            assert abs(abs(q @ poses.quat[k, b]) - 1.0) < 1e-12


def test_brain_flight_carries_path_target_and_tail_pose(creature, cfg):
    g = creature.genome
    layout = Layout.for_genome(g, cfg.stage2.hidden_ratio)
    w = np.random.default_rng(1).normal(0.0, 0.3, layout.n_weights)
    brain = Brain(g, layout, w)
    path = builtin("left", cfg.stage2.path_glide_ratio)
    f = fly_one(creature, cfg, 30, brain, path)
    rec = f.result.recording
    np.testing.assert_array_equal(f.path_target, rec["path_target"])
    np.testing.assert_allclose(f.path_world, path.world(cfg.sim.altitude))
    # the tail pose follows the brain's tail outputs within the genome ranges
    r = cfg.genome
    assert np.all((f.tail[:, 0] >= r.tail_bend[0]) & (f.tail[:, 0] <= r.tail_bend[1]))
    assert np.all((f.tail[:, 2] >= r.tail_spread[0]) & (f.tail[:, 2] <= r.tail_spread[1]))
    o = rec["outputs"][5, 2 * creature.model.nu:]
    assert f.tail[5, 1] == pytest.approx(o[1] * max(map(abs, r.tail_twist)))
    assert np.ptp(f.tail[:, 0]) > 0  # it moves
    # what is shown is the pose the C++ loop recorded, row by row
    np.testing.assert_array_equal(f.tail, rec["tail_pose"])


def test_scene_handles_follow_the_shown_frame(creature, cfg):
    """The server-side scene state (what the browser is sent) at a frame."""
    import viser

    g = creature.genome
    layout = Layout.for_genome(g, cfg.stage2.hidden_ratio)
    brain = Brain(g, layout, np.random.default_rng(2).normal(0.0, 0.5, layout.n_weights))
    path = builtin("right", cfg.stage2.path_glide_ratio)
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        v = viewer.Viewer(server, cfg, 40, brain, path, None, playing=False)
        v.load(g)
        f, com = v.flight, v.poses.com
        assert v.time.max == pytest.approx(f.time[-1])
        spreads = set()
        for k in (0, 12, 25, 40):
            v.time.value = round(k * cfg.sim.control_dt, 9)  # as the slider does
            assert v.shown == k
            np.testing.assert_allclose(v.world.position, -com[k], atol=1e-9)
            for b, h in v.body_frames.items():
                np.testing.assert_allclose(h.wxyz, v.local_quat[k, b], atol=1e-6)
            np.testing.assert_allclose(v.target.position, f.path_target[k], atol=1e-9)
            assert sum(h.visible for h in v.trail_chunks) == k // viewer.TRAIL_CHUNK
            assert f"t = {f.time[k]:.2f} s" in v.status.content
            spreads.add(float(np.ptp(v.tail_mesh.vertices[:, 1])))
        assert len(spreads) > 1  # the brain's tail output reshapes the fan
        # playback: a tick of 0.5 s wall time at speed 2 moves 1 s on
        v.time.value = 0.0
        v.set_playing(True)
        v.speed.value = 2.0
        v.tick(0.5)
        assert v.shown == 20 and v.play.label == "Pause"
        v.follow.value = False  # the world stops following: it stays put
        held = v.world.position.copy()
        v.time.value = 1.5
        np.testing.assert_allclose(v.world.position, held)
    finally:
        server.stop()


def test_run_folder_offers_each_generation_and_the_last_population(tmp_path, cfg):
    from patagia.stages.stage1 import evolve

    small = Config()
    small.apply_overrides(["ga.population=4", "ga.generations=2", "fitness.steps=10"])
    evolve(small, tmp_path / "run", seed=0)
    choices = viewer.run_choices(tmp_path / "run", small)
    assert choices.generation_labels() == ["final best", "generation 0", "generation 1"]
    assert choices.checkpoint_generation == 1
    assert choices.individual_labels("generation 0") == ["best"]
    labels = choices.individual_labels("generation 1")
    assert len(labels) == 4 and labels[0].startswith("#1 ")
    assert choices.fitness == sorted(choices.fitness, reverse=True)
    best = choices.genome("final best", "best", small)
    assert choices.genome("generation 1", labels[0], small).to_dict() == best.to_dict()
    assert choices.genome("generation 1", labels[3], small).to_dict() == \
        choices.population[3].to_dict()


def test_stage2_run_folder_flies_its_brain_on_its_training_path(tmp_path, cfg, monkeypatch):
    """`patagia view RUN` of a stage-2 run: its best brain on the path it trained on
    (for --paths random:K its best generation's path, as `patagia plot` flies it)."""
    from patagia import runs

    served = []
    monkeypatch.setattr(view_command, "serve", lambda *a, **k: served.append(a))
    g = tmp_path / "g.json"
    g.write_text(random_genome(np.random.default_rng(SEED), cfg.genome).to_json())
    small = ["--set", "stage2.population=4", "--set", "stage2.generations=2",
             "--set", "stage2.steps=20"]
    for name, paths in (("one", ["--path", "zigzag"]), ("many", ["--paths", "random:2"])):
        run = tmp_path / name
        assert cli.main(["train", "--creature", str(g), *paths, "--out", str(run), "--quiet",
                         *small]) == 0
        assert cli.main(["view", str(run)]) == 0
        genome, run_cfg, steps, _, _, brain, path, choices = served[-1]
        assert genome.to_dict() == brain.genome.to_dict()
        np.testing.assert_array_equal(brain.weights, runs.load_brain(str(run), cfg).weights)
        np.testing.assert_array_equal(path.waypoints,
                                      runs.trained_path(run, run_cfg).waypoints)
        assert steps == 20 and choices is None
    # at the slope the run trained on (train sets it from the creature's trim)
    slope = Config.load(tmp_path / "one" / "config.toml").stage2.path_glide_ratio
    zigzag = builtin("zigzag", slope)
    np.testing.assert_array_equal(served[0][6].waypoints, zigzag.waypoints)
    assert served[1][6].name.startswith("random:2, generation ")


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, cfg):
    assert cli.main(["view", str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "missing.json" in err
    g = tmp_path / "g.json"
    g.write_text(random_genome(np.random.default_rng(0), cfg.genome).to_json())
    assert cli.main(["view", str(g), "--path", "left"]) == 2
    assert "--brain and --path go together" in capsys.readouterr().err
    assert cli.main(["view", str(g), "--seconds", "-1"]) == 2
    assert cli.main(["view", str(g), "--port", "70000"]) == 2


# -------------------------------------------------------------- binding
def test_an_address_it_cannot_bind_is_one_line_and_exit_2_at_once(tmp_path, capsys, cfg):
    """192.0.2.1 (TEST-NET-1) is never an address of this machine: the bind fails
    (EADDRNOTAVAIL; a bind sends nothing), where viser's own start would try 1000
    ports and then wait forever."""
    g = tmp_path / "g.json"
    g.write_text(random_genome(np.random.default_rng(0), cfg.genome).to_json())
    t0 = time.monotonic()
    assert cli.main(["view", str(g), "--host", "192.0.2.1", "--port", "8097"]) == 2
    assert time.monotonic() - t0 < 20
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("patagia: cannot serve on 192.0.2.1:8097")


def test_a_port_in_use_is_left_to_viser_and_an_address_of_this_machine_passes():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        viewer.check_bind("127.0.0.1", taken.getsockname()[1])  # viser takes the next port
    viewer.check_bind("127.0.0.1", _free_port())
    with pytest.raises(viewer.ViewerSetupError, match="cannot serve on 192.0.2.1:80"):
        viewer.check_bind("192.0.2.1", 80)


# ---------------------------------------------------------------- the browser
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pixels(png: bytes) -> np.ndarray:
    import imageio.v3 as iio

    return iio.imread(io.BytesIO(png))[..., :3].astype(np.float64)


def _hue_pixels(img: np.ndarray, lo: float, hi: float) -> int:
    """Saturated, lit pixels with hue in [lo, hi) degrees."""
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(img / 255.0)
    hue = hsv[..., 0] * 360.0
    return int(np.sum((hsv[..., 1] > 0.5) & (hsv[..., 2] > 0.35) & (hue >= lo) & (hue < hi)))


def _film_pixels(img: np.ndarray) -> int:
    """The films' amber (FILM_RGB, hue 31 deg; blended with the sky up to 45)."""
    return _hue_pixels(img, 28.0, 45.0)


def _tail_pixels(img: np.ndarray) -> int:
    """The tail's red-orange (TAIL_RGB, hue 20 deg)."""
    return _hue_pixels(img, 15.0, 26.0)


class _Lines:
    """A subprocess's stdout, line by line, without blocking the test."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.q: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, args=(proc.stdout,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self.q.put(line)

    def wait_for(self, text: str, timeout: float) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.q.get(timeout=0.2)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"no {text!r} within {timeout} s; output: {''.join(self.seen)}")

    def rest(self) -> str:
        """All output so far, once the process has ended."""
        time.sleep(0.5)  # the reader thread's last lines
        while not self.q.empty():
            self.seen.append(self.q.get())
        return "".join(self.seen)


def _ctrl_c_stops(proc: subprocess.Popen, out: _Lines) -> None:
    proc.send_signal(signal.SIGINT)  # Ctrl-C
    code = proc.wait(timeout=30)
    out.wait_for("stopped", timeout=5)
    assert code == 0, out.rest()


def _reap(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    if proc.stdout:
        proc.stdout.close()


@pytest.mark.timeout(240)
def test_viewer_draws_the_creature_and_its_controls_move_it(tmp_path, cfg, chromium):
    from playwright.sync_api import sync_playwright

    genome = tmp_path / "genome.json"
    genome.write_text(random_genome(np.random.default_rng(SEED), cfg.genome).to_json())
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "patagia.cli", "view", str(genome), "--port", str(port),
         "--seconds", "5", "--paused"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        out = _Lines(proc)
        line = out.wait_for("http://", timeout=90)
        url = line[line.index("http://"):].split()[0]
        assert url == f"http://127.0.0.1:{port}"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 900, "height": 560})
            page.set_default_timeout(60_000)
            page.goto(url)
            status = page.get_by_text("t = ").first
            status.wait_for()
            renderer = page.evaluate(
                "() => { const g = document.createElement('canvas').getContext('webgl2');"
                " const d = g && g.getExtension('WEBGL_debug_renderer_info');"
                " return g ? (d ? g.getParameter(d.UNMASKED_RENDERER_WEBGL) : 'webgl2') : ''; }")
            assert renderer, "no WebGL context in headless chromium"
            page.locator("#webgl-software-rendering button").first.click()  # the notice
            canvas = page.locator("canvas").first

            def shot(name: str) -> np.ndarray:
                time.sleep(1.5)  # let the software renderer draw the new state
                png = canvas.screenshot()
                (tmp_path / name).write_bytes(png)
                return _pixels(png)

            start = shot("t0.png")
            assert "t = 0.00 s" in status.inner_text()
            # the canvas draws: sky, grid and creature, films included
            assert start.std() > 20.0
            assert _film_pixels(start) > 150
            assert _tail_pixels(start) > 150
            # the controls: play/pause, a time slider (and playback speed)
            play = page.get_by_role("button", name="Play")
            assert play.is_visible()
            sliders = page.get_by_role("slider")
            assert sliders.count() == 2
            time_slider = sliders.nth(0)
            assert float(time_slider.get_attribute("aria-valuemax")) == pytest.approx(5.0)
            # play advances time; pause holds it
            play.click()
            page.wait_for_function(
                "() => !document.body.innerText.includes('t = 0.00 s')", timeout=60_000)
            page.get_by_role("button", name="Pause").click(force=True)
            page.get_by_role("button", name="Play").wait_for()
            time.sleep(1.0)
            held = status.inner_text()
            time.sleep(1.0)
            assert status.inner_text() == held
            # the slider moves the creature: back to the start, then to the end
            time_slider.focus()
            page.keyboard.press("Home")
            page.wait_for_function(
                "() => document.body.innerText.includes('t = 0.00 s')", timeout=60_000)
            again = shot("t0_again.png")
            page.keyboard.press("End")
            page.wait_for_function(
                "() => document.body.innerText.includes('t = 5.00 s')", timeout=60_000)
            assert float(time_slider.get_attribute("aria-valuenow")) == pytest.approx(5.0)
            end = shot("t5.png")
            browser.close()
        # same state, same picture; another state, another pose (camera follows)
        assert np.abs(again - start).mean() < 2.0
        assert np.abs(end - start).mean() > 3.0
        assert np.abs(end - start).max(axis=-1).__gt__(60).sum() > 500
        _ctrl_c_stops(proc, out)
    finally:
        _reap(proc)



@pytest.mark.timeout(120)
@pytest.mark.parametrize("inherited", [signal.SIG_DFL, signal.SIG_IGN])
def test_ctrl_c_stops_the_viewer_even_when_started_with_sigint_ignored(tmp_path, cfg, inherited):
    """A background job of a non-interactive shell starts with SIGINT ignored, so
    Python never raises KeyboardInterrupt: the viewer must handle SIGINT itself."""
    genome = tmp_path / "genome.json"
    genome.write_text(random_genome(np.random.default_rng(SEED), cfg.genome).to_json())
    proc = subprocess.Popen(
        [sys.executable, "-m", "patagia.cli", "view", str(genome), "--port", str(_free_port()),
         "--seconds", "1", "--paused"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        preexec_fn=lambda: signal.signal(signal.SIGINT, inherited))
    try:
        out = _Lines(proc)
        out.wait_for("Ctrl-C to stop", timeout=90)
        _ctrl_c_stops(proc, out)
    finally:
        _reap(proc)


@pytest.mark.parametrize("stopped, code", [(True, 0), (False, 1)])
def test_a_thread_left_running_does_not_hold_the_process_after_a_stop(stopped, code):
    """viser's pool threads are not daemons, and Python's exit waits for them: the
    watchdog a stop starts ends the process anyway, with 0 only when the viewer
    had stopped, and the stacks of what still ran on stderr."""
    script = (
        "import threading\n"
        "from patagia.viz.viewer import _end_process_after\n"
        "threading.Thread(target=threading.Event().wait, name='stuck').start()\n"
        "stopped = threading.Event()\n"
        f"{'stopped.set()' if stopped else 'pass'}\n"
        "threading.Thread(target=_end_process_after, args=(0.5, stopped), daemon=True).start()\n"
        "print('main done', flush=True)\n")
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60)
    assert time.monotonic() - t0 < 30
    assert run.returncode == code
    assert "main done" in run.stdout
    assert "still running 0.5 s after the stop" in run.stderr
    assert "Thread" in run.stderr and "wait" in run.stderr  # the stuck thread's stack
