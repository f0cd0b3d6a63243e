"""Paths (DESIGN.md §2.6): the C++ closest point and target point on hand-made
paths, path files (JSON, CSV) and their refusals, the built-in library and the
seeded random paths."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from patagia import _core
from patagia.model.paths import (
    BUILTIN_NAMES,
    FlightPath,
    PathError,
    builtin,
    load_path,
    random_path,
    resolve,
)


def core_path(points, lookahead: int = 3, target_time: float = 1.0,
              target_min: float = 5.0) -> _core.Path:
    return _core.Path(np.ascontiguousarray(points, dtype=np.float64), lookahead, target_time,
                      target_min)


def closest(path: _core.Path, pos, segment: int = 0):
    seg, arc, dist, point = path.closest_point(np.array(pos, dtype=np.float64), segment)
    return seg, arc, dist, np.array(point)


def target(path: _core.Path, pos, segment: int, speed: float) -> np.ndarray:
    return np.array(path.target_point(np.array(pos, dtype=np.float64), segment, speed))


STRAIGHT = [[0, 0, 0], [100, 0, 0]]
CORNER = [[0, 0, 0], [100, 0, 0], [100, 100, 0]]
# a loop that comes back 0.5 m above its first segment (segment 6 runs over segment 0)
LOOP = [[0, 0, 0], [100, 0, 0], [100, 50, 0], [100, 100, 0], [0, 100, 0], [0, 50, 0],
        [0, 0, 0.5], [100, 0, 0.5]]


# ----------------------------------------------------------- closest point
def test_closest_point_on_a_segment_and_beyond_its_ends():
    p = core_path(STRAIGHT)
    assert p.length == 100.0
    seg, arc, dist, pt = closest(p, [30, 4, 3])
    assert (seg, arc, dist) == (0, 30.0, 5.0)
    np.testing.assert_array_equal(pt, [30, 0, 0])
    assert closest(p, [-10, 0, 0])[1:3] == (0.0, 10.0)    # before the start: the start
    assert closest(p, [120, 0, 0])[1:3] == (100.0, 20.0)  # past the end: the end


def test_closest_point_at_a_corner():
    p = core_path(CORNER)
    assert p.length == 200.0
    seg, arc, dist, pt = closest(p, [110, 50, 0])
    assert (seg, arc, dist) == (1, 150.0, 10.0)
    np.testing.assert_array_equal(pt, [100, 50, 0])
    # equally close to both segments (inside the corner): ties keep the earlier one
    seg, arc, dist, _ = closest(p, [90, 10, 0])
    assert (seg, arc, dist) == (0, 90.0, 10.0)
    # outside the corner both segments clamp to the corner point itself
    seg, arc, dist, pt = closest(p, [110, -10, 0])
    assert (seg, arc) == (0, 100.0) and dist == pytest.approx(math.sqrt(200))
    np.testing.assert_array_equal(pt, [100, 0, 0])
    # searched from segment 1, segment 0 is behind and not looked at
    seg, arc, dist, _ = closest(p, [50, 1, 0], segment=1)
    assert (seg, arc, dist) == (1, 101.0, 50.0)


def test_windowed_search_does_not_jump_ahead_on_a_loop():
    p = core_path(LOOP, lookahead=3)
    pos = [50, 0, 0.4]  # 0.4 m from segment 0, 0.1 m from segment 6 (the loop's return)
    seg, arc, dist, _ = closest(p, pos, segment=0)
    assert seg == 0 and arc == 50.0 and dist == pytest.approx(0.4)
    # once the flight has come round the loop, the window finds the return pass
    seg, arc, dist, _ = closest(p, pos, segment=5)
    assert seg == 6 and dist == pytest.approx(0.1)
    arc6 = 100 + 50 + 50 + 100 + 50 + math.hypot(50, 0.5)
    assert arc == pytest.approx(arc6 + 50)
    # a global search (window over the whole path) would have jumped ahead: the
    # window is what keeps the flight on its own lap
    wide = core_path(LOOP, lookahead=100)
    assert closest(wide, pos, segment=0)[0] == 6


def test_window_reaches_lookahead_segments_ahead_and_no_further():
    p = core_path(LOOP, lookahead=3)
    assert closest(p, [100, 70, 0], segment=0)[:3] == (2, 170.0, 0.0)  # 2 ahead: found
    assert closest(p, [50, 100, 0], segment=0)[:3] == (3, 250.0, 0.0)  # 3 ahead: found
    seg, _, dist, _ = closest(p, [0, 75, 0], segment=0)               # 4 ahead: not seen
    assert seg <= 3 and dist > 0.0
    assert closest(p, [0, 75, 0], segment=1)[:3] == (4, 325.0, 0.0)
    # a segment index past the end is clamped to the last segment
    end = 350 + math.hypot(50, 0.5) + 100
    assert closest(p, [100, 0, 0.5], segment=99)[:2] == (6, pytest.approx(end, abs=1e-12))


# ------------------------------------------------------------ target point
def test_target_distance_is_max_of_minimum_and_speed_times_tau():
    p = core_path([[0, 0, 0], [1000, 0, 0]])
    pos = [10, 3, 0]
    np.testing.assert_allclose(target(p, pos, 0, 0.0), [15, 0, 0])   # L_min = 5 m
    np.testing.assert_allclose(target(p, pos, 0, 3.0), [15, 0, 0])   # 3 m/s · 1 s < 5 m
    np.testing.assert_allclose(target(p, pos, 0, 20.0), [30, 0, 0])  # 20 m/s · 1 s
    p2 = core_path([[0, 0, 0], [1000, 0, 0]], target_time=2.0, target_min=0.0)
    np.testing.assert_allclose(target(p2, pos, 0, 20.0), [50, 0, 0])
    np.testing.assert_allclose(target(p2, pos, 0, 0.0), [10, 0, 0])  # the closest point


def test_target_follows_the_path_round_a_corner_and_clamps_at_the_end():
    p = core_path(CORNER)
    np.testing.assert_allclose(target(p, [98, 0, 0], 0, 10.0), [100, 8, 0])
    np.testing.assert_allclose(target(p, [100, 190, 0], 1, 50.0), [100, 100, 0])
    np.testing.assert_allclose(target(p, [100, 300, 0], 1, 0.0), [100, 100, 0])
    # Path.at: arc length to point, clamped to [0, length]
    assert p.at(-5.0) == (0.0, 0.0, 0.0)
    assert p.at(0.0) == (0.0, 0.0, 0.0)
    assert p.at(100.0) == (100.0, 0.0, 0.0)
    assert p.at(150.0) == (100.0, 50.0, 0.0)
    assert p.at(1e9) == (100.0, 100.0, 0.0)


def test_core_path_refuses_too_few_points():
    with pytest.raises(ValueError):
        _core.Path(np.zeros((1, 3)), 3, 1.0, 5.0)
    with pytest.raises(ValueError):
        _core.Path(np.zeros((4, 2)), 3, 1.0, 5.0)


def test_python_path_core_lifts_to_the_start_altitude():
    path = FlightPath("p", CORNER)
    assert path.length == 200.0
    from patagia.model.config import Config
    from patagia.sim.episode import core_path as flight_core_path

    cfg = Config()
    cfg.stage2.lookahead, cfg.stage2.target_time, cfg.stage2.target_min = 2, 1.5, 7.0
    c = flight_core_path(path, cfg)
    assert c.at(0.0) == (0.0, 0.0, 1000.0)
    assert c.at(1e9) == (100.0, 100.0, 1000.0)
    np.testing.assert_allclose(c.target_point(np.array([0.0, 0, 1000]), 0, 0.0),
                               [7, 0, 1000])


# ------------------------------------------------------------------ files
def test_json_and_csv_round_trip_exactly(tmp_path):
    rng = np.random.default_rng(4)
    w = np.cumsum(rng.normal(0.0, 10.0, (12, 3)), axis=0)
    w[0] = 0.0
    p = FlightPath("wiggle", w)
    p.save(tmp_path / "w.json")
    p.save(tmp_path / "w.csv")
    back = load_path(tmp_path / "w.json")
    assert back.name == "wiggle" and np.array_equal(back.waypoints, w)
    csv = load_path(tmp_path / "w.csv")
    assert csv.name == "w" and np.array_equal(csv.waypoints, w)
    assert (tmp_path / "w.csv").read_text().splitlines()[0] == "x,y,z"
    assert json.loads((tmp_path / "w.json").read_text())["format"] == "patagia.path"
    # resolve takes files too, and CSV with spaces and blank lines
    (tmp_path / "hand.csv").write_text(" x , y , z \n0,0,0\n\n10, 0, -1\n20,5,-2\n")
    np.testing.assert_array_equal(resolve(str(tmp_path / "hand.csv")).waypoints,
                                  [[0, 0, 0], [10, 0, -1], [20, 5, -2]])


def _json(points, **extra) -> str:
    return json.dumps({"format": "patagia.path", "version": 1, "name": "x",
                       "waypoints": points, **extra})


BAD_FILES = [
    ("bad.json", "{not json", "not valid JSON"),
    ("tag.json", json.dumps({"format": "patagia.genome", "version": 1,
                             "waypoints": [[0, 0, 0], [1, 0, 0]]}), "format 'patagia.path'"),
    ("list.json", "[[0, 0, 0], [1, 0, 0]]", "expected a JSON object"),
    ("ver.json", _json([[0, 0, 0], [1, 0, 0]], version=7), "version must be 1"),
    ("few.json", _json([[0, 0, 0]]), "at least 2 waypoints, got 1"),
    ("none.json", _json([]), "at least 2 waypoints, got 0"),
    ("nan.json", '{"format": "patagia.path", "version": 1, '
                 '"waypoints": [[0, 0, 0], [NaN, 0, 0]]}', "finite"),
    ("inf.json", '{"format": "patagia.path", "version": 1, '
                 '"waypoints": [[0, 0, 0], [1, Infinity, 0]]}', "finite"),
    ("same.json", _json([[0, 0, 0], [5, 0, 0], [5, 0, 0]]), "waypoints 1 and 2 coincide"),
    ("pair.json", _json([[0, 0, 0], [5, 0]]), r"\[x, y, z\] numbers"),
    ("str.json", _json([[0, 0, 0], ["5", 0, 0]]), r"\[x, y, z\] numbers"),
    ("bool.json", _json([[0, 0, 0], [True, 0, 0]]), r"\[x, y, z\] numbers"),
    ("head.csv", "a,b,c\n0,0,0\n1,0,0\n", "header x,y,z"),
    ("nohead.csv", "0,0,0\n1,0,0\n", "header x,y,z"),
    ("empty.csv", "", "header x,y,z"),
    ("only.csv", "x,y,z\n", "at least 2 waypoints, got 0"),
    ("cells.csv", "x,y,z\n0,0,0\n1,0\n", "line 3 is not three numbers"),
    ("word.csv", "x,y,z\n0,0,0\n1,zero,0\n", "line 3 is not three numbers"),
    ("nan.csv", "x,y,z\n0,0,0\nnan,0,0\n", "finite"),
    ("same.csv", "x,y,z\n0,0,0\n0,0,0\n", "waypoints 0 and 1 coincide"),
]


@pytest.mark.parametrize("name,text,message", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_path_files_are_refused_in_one_line(tmp_path, name, text, message):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(PathError, match=message) as e:
        load_path(f)
    assert "\n" not in str(e.value)
    with pytest.raises(PathError, match=message):
        resolve(str(f))


def test_missing_and_unreadable_path_files(tmp_path):
    with pytest.raises(PathError, match="unknown path .*no such file"):
        resolve(str(tmp_path / "missing.json"))
    with pytest.raises(PathError, match="cannot read path"):
        load_path(tmp_path / "missing.json")
    (tmp_path / "latin.csv").write_bytes(b"x,y,z\n\xff\xfe,0,0\n")
    with pytest.raises(PathError, match="not UTF-8"):
        load_path(tmp_path / "latin.csv")
    with pytest.raises(PathError, match="unknown path 'spiral'"):
        resolve("spiral")
    with pytest.raises(PathError, match="unknown path"):
        builtin("spiral")


@pytest.fixture(scope="module")
def genome_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("genome")
    done = subprocess.run([sys.executable, "-m", "patagia.cli", "genome", "random", "--seed", "1",
                           "--segments", "4"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    (d / "g.json").write_text(done.stdout)
    return d / "g.json"


@pytest.mark.parametrize("name,text,message", [
    ("few.json", _json([[0, 0, 0]]), "at least 2 waypoints"),
    ("head.csv", "a,b,c\n0,0,0\n1,0,0\n", "header x,y,z"),
    ("missing.json", None, "no such file"),
])
def test_cli_train_refuses_a_bad_path_with_exit_2(tmp_path, genome_file, name, text, message):
    f = tmp_path / name
    if text is not None:
        f.write_text(text)
    done = subprocess.run([sys.executable, "-m", "patagia.cli", "train", "--creature",
                           str(genome_file), "--path", str(f), "--out", str(tmp_path / "run"),
                           "--quiet"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("patagia: ") and message in lines[0]
    assert not (tmp_path / "run").exists()  # refused before touching the run folder


def test_cli_train_refuses_a_bad_paths_spec(tmp_path, genome_file):
    for extra in (["--paths", "random:0"], ["--paths", "random:x"], [],
                  ["--path", "straight", "--paths", "random:2"]):
        done = subprocess.run([sys.executable, "-m", "patagia.cli", "train", "--creature",
                               str(genome_file), "--out", str(tmp_path / "run"), "--quiet",
                               *extra], capture_output=True, text=True, timeout=60)
        assert done.returncode == 2, (extra, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------- library
@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_every_builtin_resolves_and_starts_at_the_origin_heading_forward(name):
    p = resolve(name)
    assert p.name == name
    w = p.waypoints
    assert np.array_equal(w[0], [0.0, 0.0, 0.0])
    first = w[1] - w[0]
    assert first[0] > 100.0 and first[1] == 0.0  # +x, no sideways component
    # tilted down one metre per glide_ratio metres flown horizontally
    assert first[2] == pytest.approx(-first[0] / 6.0)
    assert p.length > 2000.0
    lvl = builtin(name, glide_ratio=0.0).waypoints
    assert np.array_equal(lvl[:, :2], w[:, :2])
    horiz = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(lvl[:, :2], axis=0), axis=1))])
    np.testing.assert_allclose(w[:, 2], lvl[:, 2] - horiz / 6.0, atol=1e-9)
    from patagia.model.config import Config
    from patagia.sim.episode import core_path as flight_core_path

    c = flight_core_path(p, Config())
    assert c.length == pytest.approx(p.length)


def test_builtin_shapes():
    def heading(name: str) -> np.ndarray:
        w = builtin(name, glide_ratio=0.0).waypoints
        d = w[-1] - w[-2]
        return d / np.linalg.norm(d)

    np.testing.assert_allclose(heading("straight"), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(heading("left"), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(heading("right"), [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(heading("s-curve"), [1, 0, 0], atol=1e-12)
    assert np.all(builtin("straight", glide_ratio=0.0).waypoints[:, 2] == 0.0)
    # figure-eight: each 360° loop comes back over its own start
    w = builtin("figure-eight", glide_ratio=0.0).waypoints
    loops = np.flatnonzero(np.linalg.norm(w[:, :2] - [200.0, 0.0], axis=1) < 1e-6)
    assert len(loops) == 3
    # helix: climbs 200 m over its two turns (before the glide tilt)
    h = builtin("helix", glide_ratio=0.0).waypoints
    assert h[-1, 2] == pytest.approx(200.0)


def test_random_paths_are_seeded_and_difficulty_changes_them():
    def rp(seed: int, difficulty: float) -> FlightPath:
        return random_path(np.random.default_rng(seed), difficulty)

    a, b = rp(7, 0.5), rp(7, 0.5)
    assert np.array_equal(a.waypoints, b.waypoints)
    assert not np.array_equal(rp(8, 0.5).waypoints, a.waypoints)  # shapes may differ too
    hard, easy = rp(7, 1.0), rp(7, 0.0)
    assert not np.array_equal(hard.waypoints, a.waypoints)
    for p in (a, hard, easy):
        w = p.waypoints
        assert np.array_equal(w[0], [0, 0, 0]) and (w[1] - w[0])[1] == 0.0
        assert (w[1] - w[0])[0] == 300.0
        assert p.length >= 2500.0

    def max_turn(p: FlightPath) -> float:
        d = np.diff(p.waypoints[:, :2], axis=0)
        h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        return float(np.abs(h).max())

    assert max_turn(easy) < math.radians(10)  # nearly straight
    assert max_turn(hard) > max_turn(easy)
    # climbs scale with difficulty too (level paths before the glide tilt)
    flat = random_path(np.random.default_rng(7), 0.0, glide_ratio=0.0)
    assert np.allclose(flat.waypoints[:, 2], 0.0)
    # a turn and the leg after it climb at one slope, never steeper than a
    # leg's largest climb over the shortest leg (no step in a short arc)
    for seed in range(40):
        for difficulty in (0.5, 1.0):
            w = random_path(np.random.default_rng([10000, seed]), difficulty,
                            glide_ratio=0.0).waypoints
            d = np.diff(w, axis=0)
            slope = np.abs(d[:, 2]) / np.linalg.norm(d[:, :2], axis=1)
            assert slope.max() <= 60.0 * difficulty / 200.0 + 1e-12
            assert slope.max() > 0.0  # it does climb
    with pytest.raises(PathError, match="difficulty"):
        rp(1, 1.5)
    with pytest.raises(PathError, match="difficulty"):
        rp(1, float("nan"))


def test_ideal_pursuit_of_the_target_cuts_a_circle_by_the_closed_form():
    """experiments/pursuit_floor.py flies the C++ target rule with an ideal follower;
    on a long circle it settles at R cos(L / R), L = |v| tau, inside the path."""
    from support.experiments import load

    pf = load("pursuit_floor")
    radius, speed, tau, dt = 300.0, 30.0, 3.0, 0.01
    steady = pf.steady_part(pf.pursue(pf.circle(radius, turns=3.0), speed, tau, dt=dt), tau, dt)
    assert steady.std() < 0.01
    assert steady.mean() == pytest.approx(pf.steady_offset(radius, speed * tau), rel=0.01)
    assert steady.mean() == pytest.approx(13.4, abs=0.1)
    # a lookahead twice as long cuts about four times as deep (L^2 / 2R when L << R)
    steady2 = pf.steady_part(pf.pursue(pf.circle(radius, turns=3.0), speed, 2 * tau, dt=dt),
                             2 * tau, dt)
    assert steady2.mean() / steady.mean() == pytest.approx(
        pf.steady_offset(radius, 2 * speed * tau) / pf.steady_offset(radius, speed * tau),
        rel=0.02)
