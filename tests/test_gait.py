"""`patagia gait`: the gait space (model/gait.py), the search's cost and its
run folder (stages/gait.py), as a user runs it."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from patagia import cli
from patagia.model import gait
from patagia.model.config import Config, preset
from patagia.model.genome import Genome, locked_wings
from patagia.stages import gait as stage

EX = Path(__file__).resolve().parents[1] / "examples"
BODY = EX / "glider.json"
SMALL = ["--set", "gait.population=4", "--set", "gait.steps=200", "--quiet"]  # 10 s flights


def _body(cfg: Config) -> dict:
    return Genome.load(BODY, cfg.genome).to_dict()


def test_a_four_point_gait_is_a_stroke_and_a_feather_in_quadrature():
    cfg = preset("patagia", "gait")
    x = np.zeros(gait.size(4))
    x[0] = 1.0                            # the longest cycle
    x[1:4] = [0.4, -0.2, 0.1]             # the root: stroke a, feather b, mean m
    x[-1] = -0.5                          # the tail bend, half its range
    d = gait.apply(_body(cfg), x, 4, cfg.genome.cycle)
    assert d["control_points"] == 4 and d["cycle"] == pytest.approx(cfg.genome.cycle[1])
    root = d["segments"][0]
    assert root["theta_controller"] == pytest.approx(
        [0.1 - 0.2, 0.1 + 0.4, 0.1 + 0.2, 0.1 - 0.4])  # m + a·sin + b·cos at 0, ¼, ½, ¾
    assert root["psi_controller"] == [0.0] * 4
    for s in d["segments"][1:]:  # the other segments still (their x are 0; past 4: held)
        assert s["theta_controller"] == [0.0] * 4
    assert d["tail"]["bend"] == pytest.approx(-0.5 * gait.BEND)
    Genome.from_dict(d, cfg.genome)  # a genome the ranges accept
    clipped = gait.apply(_body(cfg), np.full(gait.size(4), 5.0), 4, cfg.genome.cycle)
    assert max(max(s["theta_controller"]) for s in clipped["segments"]) == 1.0


def test_a_two_point_gait_moves_theta_and_psi_in_phase_or_antiphase():
    cfg = preset("patagia", "gait")
    x = np.zeros(gait.size(2))
    x[1:5] = [0.3, 0.1, -0.2, 0.05]
    d = gait.apply(_body(cfg), x, 2, cfg.genome.cycle)
    assert d["segments"][0]["theta_controller"] == pytest.approx([0.4, -0.2])
    assert d["segments"][0]["psi_controller"] == pytest.approx([-0.15, 0.25])
    with pytest.raises(ValueError, match="values"):
        gait.apply(_body(cfg), np.zeros(3), 2, cfg.genome.cycle)
    with pytest.raises(ValueError, match="control points"):
        gait.apply(_body(cfg), x, 3, cfg.genome.cycle)


def test_a_gait_moves_about_the_bodys_pose_and_holds_the_rest_there():
    """An evolved body's wings are folded by their controllers' means (ψ most):
    the gait keeps that planform, so x = 0 is the body with its wings locked."""
    cfg = preset("patagia", "gait")
    body = Genome.load(EX / "default_seed13_w15.json", cfg.genome)  # 8 segments, 4 points
    d = body.to_dict()
    poses = [(float(np.mean(s["theta_controller"])), float(np.mean(s["psi_controller"])))
             for s in d["segments"]]
    assert max(abs(p) for pose in poses for p in pose) > 0.5  # a pose far from mid-range
    still = gait.apply(d, np.zeros(gait.size(4)), 4, cfg.genome.cycle)
    locked = Genome.from_dict(still, cfg.genome)
    for key in ("theta_controller", "psi_controller"):
        assert np.concatenate([getattr(s, key) for s in locked.segments]) == pytest.approx(
            np.concatenate([getattr(s, key) for s in locked_wings(body).segments]))
    for points, size in ((4, gait.size(4)), (2, gait.size(2))):
        x = np.zeros(size)
        x[1:3] = [0.2, 0.1]
        moved = gait.apply(d, x, points, cfg.genome.cycle)["segments"]
        theta0, psi0 = poses[0]
        if points == 4:
            assert moved[0]["theta_controller"] == pytest.approx(
                np.clip(theta0 + 0.2 * gait.SIN + 0.1 * gait.COS, -1, 1))
            assert moved[0]["psi_controller"] == pytest.approx([psi0] * 4)
        else:
            assert moved[0]["theta_controller"] == pytest.approx(
                np.clip([theta0 + 0.1 + 0.2, theta0 + 0.1 - 0.2], -1, 1))
        for s, (theta, psi) in zip(moved[gait.SEGMENTS:], poses[gait.SEGMENTS:], strict=True):
            assert s["theta_controller"] == pytest.approx([theta] * points)
            assert s["psi_controller"] == pytest.approx([psi] * points)


def test_a_shaped_gait_moves_each_segments_length_and_sweep_within_range():
    cfg = preset("patagia", "gait")
    body = _body(cfg)
    n = len(body["segments"])
    ranges = {"length": cfg.genome.segment_length, "psi": cfg.genome.psi}
    gait_x = np.zeros(gait.size(4))
    gait_x[1:4] = [0.4, -0.2, 0.1]
    shape_x = np.zeros(gait.SHAPE * n)
    shape_x[0], shape_x[1] = -0.25, 0.1      # the root: shorter, swept further
    shape_x[2] = 1.0                         # the next: as long as the range allows
    d = gait.apply(body, np.concatenate([gait_x, shape_x]), 4, cfg.genome.cycle, ranges)
    lo, hi = cfg.genome.segment_length
    plo, phi = cfg.genome.psi
    root, body_root = d["segments"][0], body["segments"][0]
    assert root["length"] == pytest.approx(body_root["length"] - 0.25 * (hi - lo))
    assert root["psi"] == pytest.approx(min(phi, body_root["psi"] + 0.1 * (phi - plo)))
    assert d["segments"][1]["length"] == hi
    for s, b in zip(d["segments"][2:], body["segments"][2:], strict=True):
        assert (s["length"], s["psi"]) == (b["length"], b["psi"])  # their x are 0
    # the gait is the same as without the shape
    plain = gait.apply(body, gait_x, 4, cfg.genome.cycle)
    assert [s["theta_controller"] for s in d["segments"]] == \
        [s["theta_controller"] for s in plain["segments"]]
    Genome.from_dict(d, cfg.genome)
    x0 = gait.start(body, 4, shaped=True)
    assert x0.size == gait.size(4, n) and not x0[gait.size(4):].any()  # the body as it is
    with pytest.raises(ValueError, match="with its shape"):
        gait.apply(body, gait_x, 4, cfg.genome.cycle, ranges)


def test_a_shaped_search_resumes_to_its_uninterrupted_result(tmp_path):
    shaped = [*SMALL, "--set", "gait.shape=true", "--seed", "2"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main(["gait", str(BODY), "--out", str(a), "--set", "gait.generations=3",
                     *shaped]) == 0
    assert cli.main(["gait", str(BODY), "--out", str(b), "--set", "gait.generations=2",
                     *shaped]) == 0
    assert cli.main(["gait", "--out", str(b), "--resume", "--set", "gait.generations=3",
                     "--quiet"]) == 0
    assert _history(a) == _history(b)
    assert (a / "best.json").read_text() == (b / "best.json").read_text()
    start = json.loads((a / "gait.json").read_text())["start"]
    assert len(start) == gait.size(4, len(Genome.load(BODY).segments))


def test_a_body_bred_with_its_wings_held_takes_a_gait(tmp_path):
    """A glider bred with one control point (`genome.control_points = [1, 1]`:
    every joint held) is a body the search takes: its gait is replaced."""
    d = json.loads(BODY.read_text())
    d["control_points"] = 1
    for s in d["segments"]:
        s["theta_controller"], s["psi_controller"] = [0.1], [-0.2]
    held = tmp_path / "held.json"
    held.write_text(json.dumps(d))
    out = tmp_path / "run"
    assert cli.main(["gait", str(held), "--out", str(out), "--set", "gait.generations=1",
                     *SMALL]) == 0
    best = json.loads((out / "best.json").read_text())
    assert best["control_points"] == 4
    assert best["segments"][0]["psi_controller"] == pytest.approx([-0.2] * 4)  # its pose
    assert Genome.load(out / "best.json").control_points == 4  # valid under Table 1's ranges


def test_the_start_is_a_root_stroke_at_a_03_s_cycle_with_the_bodys_tail():
    cfg = preset("patagia", "gait")
    body = _body(cfg)
    d = gait.apply(body, gait.start(body, 4), 4, cfg.genome.cycle)
    assert d["cycle"] == pytest.approx(0.3)
    assert np.ptp(d["segments"][0]["theta_controller"]) == pytest.approx(1.0)
    assert d["tail"]["bend"] == pytest.approx(body["tail"]["bend"])


def test_the_cost_is_the_steady_sink_plus_its_penalties():
    cfg = preset("patagia", "gait")
    g = cfg.gait
    ok = {"end": "timeout", "steady_sink_rate": 2.0, "power_per_kg": g.power_budget,
          "strouhal": g.min_strouhal, "stroke_amplitude_deg": g.min_stroke}
    assert gait.cost(ok, g) == 2.0
    assert gait.cost(ok | {"power_per_kg": g.power_budget + 20}, g) == \
        pytest.approx(2.0 + 20 * gait.POWER_WEIGHT)
    assert gait.cost(ok | {"strouhal": None}, g) == \
        pytest.approx(2.0 + g.min_strouhal * gait.STROUHAL_WEIGHT)
    assert gait.cost(ok | {"stroke_amplitude_deg": g.min_stroke - 10}, g) == \
        pytest.approx(2.0 + 10 * gait.STROKE_WEIGHT)
    assert gait.cost(ok | {"end": "ground"}, g) == gait.FAILED
    assert gait.cost(None, g) == gait.FAILED


def _history(out: Path) -> list[dict[str, str]]:
    with open(out / "history.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """A 4-generation search flown straight through, on one thread."""
    out = tmp_path_factory.mktemp("gait") / "run"
    assert cli.main(["gait", str(BODY), "--out", str(out), "--seed", "5",
                     "--set", "gait.generations=4", *SMALL]) == 0
    return out


def test_a_search_writes_its_run_and_beats_or_keeps_its_start(reference, capsys):
    out = reference
    for name in ("meta.json", "config.toml", "gait.json", "history.csv", "checkpoint.json",
                 "best.json", "best.xml", "report.json"):
        assert (out / name).is_file(), name
    assert len(list((out / "generations").glob("gen_*.json"))) == 4
    cfg = Config.load(out / "config.toml")
    assert cfg.sim.controller == "fourier" and cfg.servo.elastic == 1.0  # the gait preset
    report = json.loads((out / "report.json").read_text())
    history = _history(out)
    assert report["cost"] <= min(float(r["best"]) for r in history)
    best = Genome.load(out / "best.json", cfg.genome)
    body = Genome.load(BODY, cfg.genome).to_dict()
    got = best.to_dict()
    assert [s["length"] for s in got["segments"]] == [s["length"] for s in body["segments"]]
    assert got["body"] == body["body"]
    # the best flies again as the report says
    flown = stage.fly_gait(best, cfg)
    assert flown == report["gait"]
    assert gait.cost(flown, cfg.gait) == report["cost"]


def test_a_search_resumed_with_more_generations_and_on_two_threads_ends_the_same(
        reference, tmp_path):
    out = tmp_path / "run"
    assert cli.main(["gait", str(BODY), "--out", str(out), "--seed", "5", "--workers", "2",
                     "--set", "gait.generations=2", *SMALL]) == 0
    assert cli.main(["gait", "--out", str(out), "--resume", "--set", "gait.generations=4",
                     "--quiet"]) == 0
    assert _history(out) == _history(reference)
    assert (out / "best.json").read_text() == (reference / "best.json").read_text()
    assert (out / "report.json").read_text() == (reference / "report.json").read_text()


def test_a_search_killed_mid_run_resumes_to_the_uninterrupted_result(reference, tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "patagia.cli", "gait", str(BODY), "--out", str(out),
           "--seed", "5", "--set", "gait.generations=4", *SMALL]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not (out / "checkpoint.json").exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(p.pid, signal.SIGKILL)
    assert p.wait() == -signal.SIGKILL  # killed in generation 1 or later, not finished
    assert not (out / "best.json").exists()
    done = subprocess.run([sys.executable, "-m", "patagia.cli", "gait", "--out", str(out),
                           "--resume", "--quiet"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert _history(out) == _history(reference)
    assert (out / "best.json").read_text() == (reference / "best.json").read_text()


@pytest.mark.parametrize("argv, says", [
    (["--out", "{out}"], "BODY is needed"),
    ([str(BODY), "--out", "{out}", "--set", "gait.points=3"], "gait.points = 3"),
    ([str(BODY), "--out", "{out}", "--set", "fitness.steps=3"], "does not use fitness.steps"),
    ([str(BODY), "--out", "{out}", "--set", "gait.generations=0"], "at least 1"),
    (["{out}/none.json", "--out", "{out}/run"], "no such genome file"),
    (["--out", "{out}/nothing", "--resume"], "no run folder"),
])
def test_bad_input_is_one_line_and_exit_2(argv, says, tmp_path, capsys):
    argv = [a.replace("{out}", str(tmp_path)) for a in argv]
    assert cli.main(["gait", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1, err


def test_a_resume_refuses_a_body_and_a_changed_key(reference, capsys):
    assert cli.main(["gait", str(BODY), "--out", str(reference), "--resume"]) == 2
    assert "BODY cannot be used with --resume" in capsys.readouterr().err
    assert cli.main(["gait", "--out", str(reference), "--resume",
                     "--set", "gait.sigma=1"]) == 2
    assert "only gait.generations can change" in capsys.readouterr().err


def test_the_paper_preset_searches_under_table_1(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["gait", str(BODY), "--out", str(out), "--preset", "paper",
                     "--set", "gait.generations=1", *SMALL]) == 0
    cfg = Config.load(out / "config.toml")
    assert cfg.sim.controller == "cosine" and cfg.servo.elastic == 0.0
    assert cfg.to_dict() | {"gait": {}} == Config().to_dict() | {"gait": {}}


def test_plot_draws_a_gait_search_and_compares_two(reference, tmp_path):
    from patagia.viz.plots import compare_runs

    assert cli.main(["plot", str(reference), "-o", str(tmp_path / "plots")]) == 0
    names = {p.name for p in (tmp_path / "plots").iterdir()}
    assert "gait.png" in names and "fitness.png" not in names  # a cost, not eq. 11
    assert compare_runs([str(reference), str(reference)], tmp_path / "cmp").is_file()
