"""`patagia render`: the OpenGL backend choice, the render model's films and
tail, frames (size, content, motion), the path/target overlay, force arrows,
and the mp4 / gif / png files the command writes."""

from __future__ import annotations

import math

import imageio.v2 as imageio
import numpy as np
import pytest

from patagia import _core
from patagia.cli.main import main
from patagia.model.config import Config
from patagia.model.genome import Genome
from patagia.sim.develop import develop
from patagia.sim.episode import aero_params, core_brain, core_path
from patagia.sim.flight import fly_one
from patagia.viz import render
from patagia.viz.meshes import prism

W, H = 160, 120


def _genome() -> Genome:
    """A symmetric bat-like creature: an arm, then three fingers fanning from
    the wrist (lpercent 0) with broad films between them, and a tail."""
    d = math.pi / 180
    segs = []
    for length, lpercent, psi, th, ps in ((0.6, 1, 70, [0.5, -0.5], [0.0, 0.0]),
                                          (0.8, 1, 30, [0.15, -0.15], [0.1, -0.1]),
                                          (0.75, 0, 30, [0.1, -0.1], [0.1, -0.1]),
                                          (0.6, 0, 30, [0.1, -0.1], [0.0, 0.0])):
        segs.append({"length": length, "lpercent": lpercent, "psi": psi * d, "theta": 0.0,
                     "psi_controller": ps, "theta_controller": th})
    return Genome.from_dict({
        "format": "patagia.genome", "version": 1, "body": {"radius": 0.12, "length": 0.9},
        "wing_root": {"connections": "mirror"}, "cycle": 0.5, "control_points": 2,
        "tail": {"radius": 0.5, "bend": 0.1, "spread": 100 * d}, "segments": segs})


@pytest.fixture(scope="module")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="module")
def creature(cfg):
    return develop(_genome(), cfg)


@pytest.fixture(scope="module")
def genome_file(tmp_path_factory):
    f = tmp_path_factory.mktemp("genome") / "g.json"
    f.write_text(_genome().to_json())
    return f


@pytest.fixture(scope="module")
def flight(creature, cfg):
    return fly_one(creature, cfg, steps=40)  # 2 s


@pytest.fixture(scope="module")
def fr(creature):
    r = render.FlightRenderer(creature, W, H)
    yield r
    r.close()


def _chase(fr, flight, t: float) -> render.View:
    return render.chase_views(flight, np.array([t]), distance=2.6 * fr.radius)[0]


def _hidden_creature(fr, base=None):
    """A copy of the renderer's option (or `base`) that hides every creature geom."""
    import mujoco

    opt = mujoco.MjvOption()
    opt.geomgroup[:] = (base or fr.option).geomgroup
    for g in (0, 1, render.FILM_GROUP, render.TAIL_GROUP):
        opt.geomgroup[g] = 0
    return opt


def _mask(fr, img: np.ndarray, qpos, view) -> np.ndarray:
    """Pixels where the creature is: the frame against the same frame without it."""
    keep = fr.option
    fr.option = _hidden_creature(fr)
    try:
        empty = fr.frame(qpos, view)
    finally:
        fr.option = keep
    return np.abs(img.astype(int) - empty.astype(int)).max(axis=2) > 25


# ------------------------------------------------------------------ backend
@pytest.mark.gl
def test_gl_backend_is_egl_or_osmesa_and_exported():
    name = render.choose_gl_backend()
    assert name in ("egl", "osmesa")
    import os

    assert os.environ["MUJOCO_GL"] == name


def test_no_backend_names_the_debian_packages_and_exits_2(monkeypatch, genome_file, tmp_path,
                                                          capsys):
    monkeypatch.setattr(render, "_backend", None)
    monkeypatch.setattr(render, "_probe", lambda name: (False, "cannot open display"))
    monkeypatch.setattr(render.ctypes.util, "find_library", lambda name: None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    assert main(["render", str(genome_file), "-o", str(tmp_path / "v.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "libegl1" in err[0] and "libosmesa6" in err[0]
    assert not (tmp_path / "v.mp4").exists()


# ------------------------------------------------------------- render model
@pytest.mark.gl
def test_film_meshes_lie_on_the_films_in_their_child_frames(fr, creature):
    """The render model's film prisms, placed by MuJoCo, straddle each film."""
    import mujoco

    m = fr.model
    assert len(creature.films) > 0
    for k, film in enumerate(creature.films):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"film{k}")
        assert m.geom_bodyid[g] == film.body and m.geom_group[g] == render.FILM_GROUP
        mesh = m.geom_dataid[g]
        vert = m.mesh_vert[m.mesh_vertadr[mesh]:m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.geom_quat[g])
        placed = vert @ rot.reshape(3, 3).T + m.geom_pos[g]
        expected = prism(np.asarray(film.vertices), render.FILM_THICKNESS)
        d = np.linalg.norm(placed[:, None, :] - expected[None, :, :], axis=2)
        assert d.min(axis=1).max() < 1e-6 and d.min(axis=0).max() < 1e-6


# ------------------------------------------------------------------- frames
@pytest.mark.gl
def test_frames_have_the_requested_size_and_show_a_large_creature(fr, flight):
    q, v = render.interpolate(flight, 0.5)
    view = _chase(fr, flight, 0.5)
    img = fr.frame(q, view, qvel=v)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    assert img.std() > 10  # not blank: sky, ground and creature
    mask = _mask(fr, img, q, view)
    rows, cols = np.nonzero(mask)
    # clearly visible, not a speck: the wings span much of the picture
    assert 0.012 < mask.mean() < 0.8
    assert cols.max() - cols.min() > 0.3 * W and rows.max() - rows.min() > 0.1 * H
    assert abs(cols.mean() - W / 2) < W / 4 and abs(rows.mean() - H / 2) < H / 4


@pytest.mark.gl
def test_the_creature_moves_across_a_fixed_camera_and_flaps(fr, flight):
    q0, _ = render.interpolate(flight, 0.0)
    q1, _ = render.interpolate(flight, 0.1)
    side = render.View(lookat=q0[:3] + np.array([2.5, 0, 0]), azimuth=90.0, elevation=0.0,
                       distance=6 * fr.radius)
    m0 = _mask(fr, fr.frame(q0, side), q0, side)
    m1 = _mask(fr, fr.frame(q1, side), q1, side)
    assert m0.any() and m1.any()
    # seen from the right, +x (forward) is to the right of the picture
    assert np.nonzero(m1)[1].mean() - np.nonzero(m0)[1].mean() > 10
    # chase camera: the creature stays in view, its silhouette changes as it flaps
    ta, tb = 1.0, 1.0 + _genome().cycle / 2
    qa, _ = render.interpolate(flight, ta)
    qb, _ = render.interpolate(flight, tb)
    va, vb = _chase(fr, flight, ta), _chase(fr, flight, tb)
    ma, mb = _mask(fr, fr.frame(qa, va), qa, va), _mask(fr, fr.frame(qb, vb), qb, vb)
    assert ma.mean() > 0.01 and mb.mean() > 0.01
    assert (ma & mb).sum() / (ma | mb).sum() < 0.9


@pytest.mark.gl
def test_films_and_tail_are_drawn(creature, flight):
    q = flight.qpos[0]  # at rest, wings spread
    frames = {}
    for films, tail in ((True, True), (False, True), (True, False)):
        with render.FlightRenderer(creature, W, H, films=films, tail=tail) as r:
            above = render.View(q[:3], 0.0, -60.0, 2.2 * r.radius)  # from behind, above
            frames[films, tail] = r.frame(q, above).astype(int)
    full = frames[True, True]
    assert (np.abs(full - frames[False, True]).max(axis=2) > 25).mean() > 0.015  # films
    assert (np.abs(full - frames[True, False]).max(axis=2) > 25).mean() > 0.008  # tail
    orange = (full[..., 0] > full[..., 2] + 60) & (full[..., 0] > 120)
    assert orange.mean() > 0.02  # the films' and tail's colour is on screen


@pytest.mark.gl
def test_overlay_draws_a_path_polyline_and_a_target_marker(fr, flight):
    q, _ = render.interpolate(flight, 0.5)
    view = _chase(fr, flight, 0.5)
    ahead = q[:3] + np.array([0.0, 0.0, 0.0])
    path = ahead + np.array([[2.0 * k, 1.0 * math.sin(k), -0.2 * k] for k in range(12)])
    target = q[:3] + np.array([3.0, 0.0, 0.0])
    plain = fr.frame(q, view).astype(int)
    drawn = fr.frame(q, view, overlay=render.Overlay(path=path, target=target)).astype(int)
    changed = np.abs(drawn - plain).max(axis=2) > 25
    assert changed.mean() > 0.005
    red = (drawn[..., 0] > 150) & (drawn[..., 1] < 80) & (drawn[..., 2] < 80)
    assert red.sum() > 5
    blue = (drawn[..., 2] > 150) & (drawn[..., 0] < 100)
    assert (blue & changed).sum() > 5


@pytest.mark.gl
def test_patch_forces_add_up_to_the_core_aero_wrench(fr, creature, flight, cfg):
    """Per-patch forces drawn as arrows sum to _core.aero_wrench (fuselage drag off)."""
    aero = aero_params(cfg, True)
    aero.body_cd = 0.0
    tail = creature.genome.tail
    for t in (0.3, 1.2):
        q, v = render.interpolate(flight, t)
        fr.pose(q, v)
        total = sum(f for _, f in fr.patch_forces(aero))
        wrench = _core.aero_wrench(creature.core, np.ascontiguousarray(q),
                                   np.ascontiguousarray(v), aero, tail.bend, 0.0, tail.spread)
        np.testing.assert_allclose(total, wrench[:, :3].sum(axis=0),
                                   atol=1e-9 * max(1.0, np.abs(total).max()))
        assert np.linalg.norm(total) > 1.0
    q, v = render.interpolate(flight, 0.5)
    view = _chase(fr, flight, 0.5)
    fr.pose(q, v)
    arrows = [(p, p + f * 0.05) for p, f in fr.patch_forces(aero_params(cfg, True))]
    with_arrows = fr.frame(q, view, qvel=v, forces=arrows).astype(int)
    plain = fr.frame(q, view, qvel=v).astype(int)
    assert (np.abs(with_arrows - plain).max(axis=2) > 25).mean() > 0.002


def test_interpolation_hits_recorded_rows_and_keeps_unit_quaternions(flight):
    for k in (0, 7, len(flight.time) - 1):
        q, v = render.interpolate(flight, float(flight.time[k]))
        np.testing.assert_allclose(q, flight.qpos[k], atol=1e-12)
        np.testing.assert_allclose(v, flight.qvel[k], atol=1e-12)
    q, _ = render.interpolate(flight, 0.5 * (flight.time[3] + flight.time[4]))
    assert abs(np.linalg.norm(q[3:7]) - 1) < 1e-12
    np.testing.assert_allclose(q[:3], 0.5 * (flight.qpos[3, :3] + flight.qpos[4, :3]))


@pytest.mark.gl
def test_strip_lays_poses_out_along_the_picture(fr, flight):
    qpos, view, shown = render.strip_layout(flight, 10, fr.radius)
    assert len(qpos) == 5 and np.all(np.diff(shown[:, :2] @ [1.0, 0.0]) > 0)
    view = fr.fit_view(qpos, view)
    img = fr.strip(qpos, view)
    keep = fr.strip_option
    fr.strip_option = _hidden_creature(fr, keep)
    try:
        sky = fr.strip(qpos, view)  # the same view without the creature
    finally:
        fr.strip_option = keep
    mask = np.abs(img.astype(int) - sky.astype(int)).max(axis=2) > 25
    cols = np.nonzero(mask.any(axis=0))[0]
    assert cols.max() - cols.min() > 0.7 * W  # poses side by side across the picture
    assert mask.mean() > 0.015
    for k in range(5):  # every fifth of the strip holds some creature
        assert mask[:, k * W // 5:(k + 1) * W // 5].any()


# ---------------------------------------------------------------------- CLI
@pytest.mark.gl
def test_render_writes_mp4_gif_strip_and_frame_png(genome_file, tmp_path):
    g = str(genome_file)
    mp4, gif = tmp_path / "f.mp4", tmp_path / "f.gif"
    assert main(["render", g, "--seconds", "0.5", "--width", "96", "--height", "64",
                 "-o", str(mp4)]) == 0
    frames = imageio.mimread(mp4, memtest=False)
    assert len(frames) == 16 and frames[0].shape == (64, 96, 3)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 25
    assert main(["render", g, "--seconds", "0.3", "--fps", "10", "--width", "80",
                 "--height", "60", "--forces", "-o", str(gif)]) == 0
    frames = imageio.mimread(gif)
    assert len(frames) == 4 and frames[0].shape[:2] == (60, 80)
    strip = tmp_path / "s.png"
    assert main(["render", g, "--seconds", "3", "--strip", "--width", "320", "--height", "120",
                 "-o", str(strip)]) == 0
    img = imageio.imread(strip)
    assert img.shape[:2] == (120, 320) and img.std() > 5
    still = tmp_path / "f.png"
    assert main(["render", g, "--seconds", "1", "--frame", "0.5", "--width", "100",
                 "--height", "80", "-o", str(still)]) == 0
    assert imageio.imread(still).shape[:2] == (80, 100)
    assert not list(tmp_path.glob("*.tmp*"))


@pytest.mark.parametrize("extra, out", [
    ([], "v.avi"),
    (["--strip"], "v.mp4"),
    (["--frame", "1"], "v.gif"),
    (["--width", "101", "--height", "80"], "v.mp4"),
    (["--seconds", "-1"], "v.mp4"),
    (["--fps", "0"], "v.mp4"),
])
def test_bad_render_arguments_exit_2_with_one_line(genome_file, tmp_path, capsys, extra, out):
    assert main(["render", str(genome_file), *extra, "-o", str(tmp_path / out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("patagia: ")
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------ stage 2
@pytest.fixture(scope="module")
def brain_file(tmp_path_factory, cfg):
    from patagia.model.brain import Brain, Layout

    genome = _genome()
    layout = Layout.for_genome(genome, cfg.stage2.hidden_ratio)
    w = np.random.default_rng(0).normal(0.0, 0.5, layout.n_weights)
    f = tmp_path_factory.mktemp("brain") / "brain.json"
    Brain(genome=genome, layout=layout, weights=w).save(f)
    return f


@pytest.mark.gl
def test_a_triangle_geom_covers_exactly_its_triangle(fr):
    """add_triangle's sheared frame puts MuJoCo's triangle on the given vertices."""
    fr.pose(np.r_[0, 0, 50.0, 1, 0, 0, 0, np.zeros(fr.model.nq - 7)])
    top = render.View(lookat=np.array([0.0, 0.0, 0.0]), azimuth=90.0, elevation=-90.0,
                      distance=10.0)
    v = np.array([[-2.0, -1.5, 0.01], [2.5, -1.0, 0.01], [0.5, 2.0, 0.01]])
    fr.renderer.update_scene(fr.data, camera=fr._camera(top), scene_option=fr.option)
    render.add_triangle(fr.renderer.scene, v[0], v[1], v[2], (1.0, 0.0, 1.0, 1.0))
    img = fr.renderer.render().astype(int)
    magenta = (img[..., 0] > 120) & (img[..., 2] > 120) & (img[..., 1] < 80)
    # project the vertices: from straight above with azimuth 90, +x is right, +y is up
    scale = H / (2 * 10.0 * math.tan(math.radians(fr.model.vis.global_.fovy) / 2))
    px = np.column_stack([W / 2 + v[:, 0] * scale, H / 2 - v[:, 1] * scale])
    yy, xx = np.mgrid[0:H, 0:W] + 0.5
    inside = np.ones((H, W), bool)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        edge = px[b] - px[a]
        third = px[3 - a - b] - px[a]
        side = np.sign(edge[0] * third[1] - edge[1] * third[0])
        inside &= side * (edge[0] * (yy - px[a][1]) - edge[1] * (xx - px[a][0])) > 0
    assert magenta.sum() > 0.05 * W * H
    assert (magenta ^ inside).sum() < 0.08 * inside.sum()


@pytest.mark.gl
def test_the_moving_tail_drawn_at_rest_matches_the_tail_mesh(creature, flight):
    q, _ = render.interpolate(flight, 0.2)
    imgs = {}
    for moving, tail in ((False, True), (True, True), (False, False)):
        with render.FlightRenderer(creature, W, H, tail=tail, moving_tail=moving) as r:
            above = render.View(q[:3], 0.0, -60.0, 2.2 * r.radius)
            imgs[moving, tail] = r.frame(q, above).astype(int)
    tail_px = np.abs(imgs[False, True] - imgs[False, False]).max(axis=2) > 25
    moved = np.abs(imgs[True, True] - imgs[False, True]).max(axis=2) > 25
    assert tail_px.mean() > 0.008
    assert moved.sum() < 0.25 * tail_px.sum()  # the triangles cover the mesh's pixels


def test_a_brain_flight_draws_the_recorded_tail_pose(creature, cfg, brain_file):
    """The tail drawn at each row is the pose the C++ loop flew with there."""
    from patagia.model.paths import builtin
    from patagia.runs import load_brain
    from patagia.sim.episode import episode_settings, fly

    brain = load_brain(str(brain_file), cfg)
    path = builtin("left", cfg.stage2.path_glide_ratio)
    flight = fly_one(creature, cfg, 30, brain=brain, path=path)
    s = episode_settings(cfg, steps=30, record=True)
    s.check_time, s.abort_on_heading_failure = 30 * cfg.sim.control_dt, False
    rec = fly([creature], s, 1, [core_brain(brain.layout, brain.weights)],
              [core_path(path, cfg)])[0].recording
    np.testing.assert_array_equal(flight.tail, rec["tail_pose"])
    tail = creature.genome.tail
    np.testing.assert_allclose(flight.tail[0], [tail.bend, 0.0, tail.spread])  # before any output
    assert np.ptp(flight.tail[:, 0]) > 0 and np.ptp(flight.tail[:, 1]) > 0  # the brain moves it
    r = cfg.genome
    assert np.all((flight.tail[:, 0] >= r.tail_bend[0]) & (flight.tail[:, 0] <= r.tail_bend[1]))
    assert np.all((flight.tail[:, 2] >= r.tail_spread[0])
                  & (flight.tail[:, 2] <= r.tail_spread[1]))
    _, pose = render.frame_extras(flight, 0.5)
    np.testing.assert_array_equal(pose, flight.tail[flight.row(0.5)])


def test_tail_frame_is_a_right_handed_frame_with_the_core_tail_normal(creature):
    from patagia.sim.develop import tail_frame

    for bend, twist in ((0.0, 0.0), (0.3, 0.0), (-0.4, 0.5), (0.2, -1.0)):
        f = tail_frame(bend, twist)
        np.testing.assert_allclose(f.T @ f, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(np.cross(f[:, 0], f[:, 1]), f[:, 2], atol=1e-12)
        np.testing.assert_allclose(f[:, 0], [-math.cos(bend), 0.0, -math.sin(bend)],
                                   atol=1e-12)
        np.testing.assert_allclose(f[:, 2], creature.core.tail_patches(bend, twist, 1.0)
                                   ["normal"][0], atol=1e-12)
    # untwisted at zero bend: the fan lies in the x-y plane, midline back, side to -y
    np.testing.assert_allclose(tail_frame(0.0, 0.0), [[-1, 0, 0], [0, -1, 0], [0, 0, 1]],
                               atol=1e-12)


@pytest.mark.gl
def test_render_with_a_brain_draws_its_path_and_target(genome_file, brain_file, tmp_path):
    png = tmp_path / "b.png"
    assert main(["render", str(genome_file), "--brain", str(brain_file), "--path", "straight",
                 "--seconds", "1.5", "--frame", "1.0", "--width", "320", "--height", "240",
                 "-o", str(png)]) == 0
    img = imageio.imread(png).astype(int)
    blue = (img[..., 2] > 150) & (img[..., 0] < 100) & (img[..., 1] < 150)
    red = (img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 80)
    assert blue.sum() > 20 and red.sum() > 3
    mp4 = tmp_path / "b.mp4"
    assert main(["render", str(genome_file), "--brain", str(brain_file), "--path", "left",
                 "--seconds", "0.4", "--width", "96", "--height", "64", "-o", str(mp4)]) == 0
    assert len(imageio.mimread(mp4, memtest=False)) == 13


@pytest.mark.gl
def test_render_brain_without_path_exits_2(genome_file, brain_file, tmp_path, capsys):
    assert main(["render", str(genome_file), "--brain", str(brain_file),
                 "-o", str(tmp_path / "x.png")]) == 2
    assert "--path" in capsys.readouterr().err


@pytest.mark.gl
def test_render_of_a_stage1_run_folder_flies_its_best_with_its_config(tmp_path, capsys):
    run = tmp_path / "evo"
    assert main(["evolve", "--out", str(run), "--quiet", "--set", "ga.population=4",
                 "--set", "ga.generations=1", "--set", "fitness.steps=20",
                 "--set", "sim.altitude=3"]) == 0
    capsys.readouterr()
    out = tmp_path / "best.png"
    assert main(["render", str(run), "--seconds", "5", "--frame", "0.2", "--width", "96",
                 "--height", "64", "-o", str(out)]) == 0
    assert imageio.imread(out).shape[:2] == (64, 96)
    # the run's config.toml (a start 3 m up) is used, not the 1000 m default
    assert "ground" in capsys.readouterr().out
