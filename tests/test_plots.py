"""`patagia plot`: the curves behind each figure, and every figure written for a
genome and for a stage-1 run folder (hand-made and real)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

from patagia import _core, runs
from patagia.cli.main import main
from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.sim.develop import develop
from patagia.sim.episode import aero_params
from patagia.sim.flight import fly_one
from patagia.viz import plots

HISTORY = """generation,best,mean,median,aloft,culled,blowups,seconds
0,312.9,283.7,287.3,2,1,0,0.87
1,328.3,296.2,304.4,3,1,1,0.59
2,328.3,307.8,310.1,5,0,0,0.62
3,341.0,315.0,318.2,6,0,0,0.64
"""


@pytest.fixture(scope="module")
def genome_file(tmp_path_factory):
    cfg = Config()
    f = tmp_path_factory.mktemp("genome") / "g.json"
    f.write_text(random_genome(np.random.default_rng(5), cfg.genome, segments=5).to_json())
    return f


def _is_picture(path) -> None:
    img = imageio.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
    assert img[..., :3].std() > 10  # drawn, not blank


def test_coefficient_curves_cover_the_circle_and_match_the_core():
    cfg = Config()
    alpha, cl, cd = plots.coefficient_curves(cfg, n=361)
    assert alpha[0] > -math.pi and alpha[-1] == pytest.approx(math.pi)
    assert np.all(np.diff(alpha) > 0)
    aero = aero_params(cfg, True)
    for k in (0, 90, 180, 359):
        assert (cl[k], cd[k]) == pytest.approx(_core.coefficients(aero, float(alpha[k])))
    # attached flow near zero: cl ~ cl0 + slope * alpha; drag positive everywhere
    k0 = int(np.argmin(np.abs(alpha)))
    assert cl[k0] == pytest.approx(cfg.aero.cl0 + cfg.aero.cl_slope * alpha[k0], abs=1e-3)
    assert np.all(cd > 0)


def test_controller_signals_repeat_every_cycle_within_each_joints_amplitude():
    cfg = Config()
    creature = develop(random_genome(np.random.default_rng(2), cfg.genome, segments=4), cfg)
    t, sig = plots.controller_signals(creature, cycles=2.0, n=401)
    assert t[-1] == pytest.approx(2 * creature.genome.cycle)
    assert set(sig) == set(creature.joint_names)
    for a, name in enumerate(creature.joint_names):
        s = sig[name]
        np.testing.assert_allclose(s[:201], s[200:], atol=1e-9)  # period D = 200 samples
        assert np.abs(s).max() <= creature.amplitudes[a] + 1e-12
        seg, dof = name.rsplit("_", 1)
        pts = getattr(creature.genome.segments[int(seg[1:])], f"{dof}_controller")
        assert s[0] == pytest.approx(creature.amplitudes[a] * pts[0])  # eq. 1: U(0) = p0


def test_plot_writes_every_figure_for_a_genome(genome_file, tmp_path):
    out = tmp_path / "figs"
    assert main(["plot", str(genome_file), "-o", str(out), "--seconds", "2"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(f"{n}.png" for n in plots.FIGURES)
    for p in out.iterdir():
        _is_picture(p)


def test_plot_svg_and_default_folder_next_to_the_genome(genome_file):
    assert main(["plot", str(genome_file), "--svg", "--seconds", "1"]) == 0
    out = genome_file.with_name(genome_file.stem + "-plots")
    for n in plots.FIGURES:
        text = (out / f"{n}.svg").read_text()
        assert text.lstrip().startswith("<?xml") and "<svg" in text
    shutil.rmtree(out)


def test_plot_writes_the_fitness_history_of_a_hand_made_run_folder(genome_file, tmp_path):
    run = tmp_path / "run"
    (run / "generations").mkdir(parents=True)
    shutil.copy(genome_file, run / "generations" / "gen_0003.json")  # a run in progress
    (run / "history.csv").write_text(HISTORY)
    assert main(["plot", str(run), "--seconds", "1"]) == 0
    out = run / "plots"
    assert sorted(p.name for p in out.iterdir()) == \
        sorted(f"{n}.png" for n in plots.FIGURES + plots.RUN_FIGURES)
    _is_picture(out / "fitness.png")
    h = runs.read_history(run / "history.csv")
    np.testing.assert_allclose(h["best"], [312.9, 328.3, 328.3, 341.0])
    np.testing.assert_allclose(h["aloft"], [2, 3, 5, 6])


def test_fitness_figure_draws_fractions_of_the_population():
    h = {"generation": np.arange(4.0), "best": np.array([1.0, 2, 3, 4]),
         "mean": np.array([0.5, 1, 2, 3]), "aloft": np.array([1.0, 2, 3, 4])}
    fig = plots.fitness_figure(h, population=4)
    lines = {ln.get_label(): ln for ax in fig.axes for ln in ax.get_lines()}
    np.testing.assert_allclose(lines["aloft"].get_ydata(), [0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(lines["best"].get_ydata(), h["best"])


@pytest.mark.parametrize("text, word", [
    ("generation,mean\n0,1.0\n", "best"),
    ("generation,best,mean\n", "no generations"),
    ("generation,best,mean\n0,x,1\n", "non-number"),
])
def test_a_broken_history_is_one_line_and_exit_2(genome_file, tmp_path, capsys, text, word):
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(genome_file, run / "best.json")
    (run / "history.csv").write_text(text)
    assert main(["plot", str(run), "--seconds", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0]


def test_plot_of_a_missing_source_exits_2(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nope.json")]) == 2
    assert "nope.json" in capsys.readouterr().err


def test_plot_reads_a_real_stage1_run_folder(tmp_path):
    run = tmp_path / "evo"
    assert main(["evolve", "--out", str(run), "--quiet", "--set", "ga.population=4",
                 "--set", "ga.generations=2", "--set", "fitness.steps=20"]) == 0
    assert main(["plot", str(run)]) == 0
    out = run / "plots"
    for n in plots.FIGURES + plots.RUN_FIGURES:
        _is_picture(out / f"{n}.png")
    h = runs.read_history(run / "history.csv")
    assert list(h["generation"]) == [0.0, 1.0]


def test_plot_of_several_runs_compares_their_histories(tmp_path, genome_file, capsys):
    folders = []
    for seed in (1, 2):
        run = tmp_path / f"seed{seed}"
        assert main(["evolve", "--out", str(run), "--quiet", "--seed", str(seed), "--set",
                     "ga.population=4", "--set", "ga.generations=2", "--set",
                     "fitness.steps=20"]) == 0
        folders.append(str(run))
    out = tmp_path / "cmp"
    assert main(["plot", *folders, "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["compare.png"]
    _is_picture(out / "compare.png")
    # one line a run in each panel, the aloft count as a fraction of the population
    h = [runs.read_history(Path(r) / "history.csv") for r in folders]
    fig = plots.compare_figure([("a", h[0], 4), ("b", h[1], 4)], "stage1")
    top, bottom = fig.axes
    assert [ln.get_label() for ln in top.get_lines()] == ["a", "b"]
    np.testing.assert_allclose(top.get_lines()[1].get_ydata(), h[1]["best"])
    np.testing.assert_allclose(bottom.get_lines()[0].get_ydata(), h[0]["aloft"] / 4)
    # stage 2: lower is better, and a penalised best (eq. 13) does not set the scale
    h2 = [{"generation": np.arange(3.0), "best": np.array(b), "best_completion": c}
          for b, c in (([2e6, -30.0, -40.0], np.array([0.1, 0.5, 0.6])),
                       ([-10.0, -20.0, -50.0], np.array([0.2, 0.3, 0.9])))]
    fig = plots.compare_figure([("a", h2[0], 6), ("b", h2[1], 6)], "stage2", 1e6)
    top, bottom = fig.axes
    assert -60 < top.get_ylim()[0] < -50 and top.get_ylim()[1] < 10
    assert "lower" in top.get_ylabel() and "off scale" in top.get_title()
    np.testing.assert_allclose(bottom.get_lines()[1].get_ydata(), [0.2, 0.3, 0.9])
    capsys.readouterr()
    for args, word in ((folders, "-o"), (folders + [str(genome_file)], "not a run folder"),
                       (folders + ["--seconds", "1"], "--seconds")):
        assert main(["plot", *args] + ([] if word == "-o" else ["-o", str(out)])) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and word in err, err


# ------------------------------------------------------------------ stage 2
TRAIN = ["--quiet", "--workers", "1", "--set", "stage2.population=6",
         "--set", "stage2.generations=2", "--set", "stage2.steps=80"]
STAGE2_NAMES = sorted(f"{n}.png" for n in
                      plots.FIGURES + plots.BRAIN_FIGURES + plots.STAGE2_RUN_FIGURES)


@pytest.fixture(scope="module")
def stage2_genome(tmp_path_factory):
    cfg = Config()
    f = tmp_path_factory.mktemp("s2genome") / "g4.json"
    f.write_text(random_genome(np.random.default_rng(3), cfg.genome, segments=4).to_json())
    return f


@pytest.fixture(scope="module")
def stage2_run(tmp_path_factory, stage2_genome):
    """A real, tiny `patagia train` run on the left turn."""
    run = tmp_path_factory.mktemp("s2") / "run"
    # the paper's search: a network whose every weight moves, so every output is drawn
    assert main(["train", "--creature", str(stage2_genome), "--path", "left", "--out",
                 str(run), "--preset", "paper", *TRAIN]) == 0
    return run


def _flown(run, path_name: str = "left", steps: int = 80, jiggle: bool = False):
    """The run's brain flown on `path_name`; `jiggle`: its weights moved by
    small random amounts, so that every output moves (a two-generation run may
    keep the zero network as its best)."""
    import dataclasses

    from patagia.model.paths import builtin
    from patagia.runs import load_brain

    cfg = Config.load(run / "config.toml")
    brain = load_brain(str(run), cfg)
    if jiggle:
        w = brain.weights + np.random.default_rng(0).normal(0.0, 0.05, brain.weights.shape)
        brain = dataclasses.replace(brain, weights=w)
    creature = develop(brain.genome, cfg)
    path = builtin(path_name, cfg.stage2.path_glide_ratio)
    return cfg, creature, path, fly_one(creature, cfg, steps, brain, path)


def test_plot_writes_every_figure_for_a_real_stage2_run_folder(stage2_run, capsys):
    assert main(["plot", str(stage2_run)]) == 0
    out = stage2_run / "plots"
    assert sorted(p.name for p in out.iterdir()) == STAGE2_NAMES
    for p in out.iterdir():
        _is_picture(p)
    assert capsys.readouterr().out.count("wrote ") == len(STAGE2_NAMES)


def test_plot_with_brain_and_path_for_a_genome(stage2_run, stage2_genome, tmp_path):
    # a brain file on another path: the creature's and the flight's figures
    out = tmp_path / "file"
    assert main(["plot", str(stage2_genome), "--brain", str(stage2_run / "best.json"),
                 "--path", "right", "--seconds", "2", "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == \
        sorted(f"{n}.png" for n in plots.FIGURES + plots.BRAIN_FIGURES)
    for p in out.iterdir():
        _is_picture(p)
    # a stage-2 run folder as the brain: its training path and history too
    out = tmp_path / "run"
    assert main(["plot", str(stage2_genome), "--brain", str(stage2_run), "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == STAGE2_NAMES


def test_plot_with_brain_for_a_stage1_run_folder(tmp_path):
    evo, trained = tmp_path / "evo", tmp_path / "s2"
    assert main(["evolve", "--out", str(evo), "--quiet", "--set", "ga.population=4",
                 "--set", "ga.generations=1", "--set", "fitness.steps=20"]) == 0
    assert main(["train", "--creature", str(evo), "--path", "straight", "--out", str(trained),
                 *TRAIN]) == 0
    assert main(["plot", str(evo), "--brain", str(trained), "--path", "left"]) == 0
    names = sorted(p.name for p in (evo / "plots").iterdir())
    assert names == sorted(f"{n}.png" for n in plots.FIGURES + plots.RUN_FIGURES
                           + plots.BRAIN_FIGURES + plots.STAGE2_RUN_FIGURES)
    _is_picture(evo / "plots" / "outputs.png")


@pytest.mark.parametrize("extra, word", [
    (["--path", "left"], "--brain"),
    (["--brain", "BRAIN"], "--path"),
    (["--brain", "BRAIN", "--path", "nowhere"], "nowhere"),
])
def test_plot_brain_flags_that_do_not_fit_are_one_line_and_exit_2(
        stage2_run, genome_file, stage2_genome, tmp_path, capsys, extra, word):
    extra = [str(stage2_run / "best.json") if x == "BRAIN" else x for x in extra]
    assert main(["plot", str(stage2_genome), "-o", str(tmp_path / "o"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0]


def test_plot_refuses_a_brain_of_another_creature(stage2_run, genome_file, tmp_path, capsys):
    assert main(["plot", str(genome_file), "--brain", str(stage2_run), "--path", "left",
                 "-o", str(tmp_path / "o")]) == 2
    assert "another creature" in capsys.readouterr().err


def test_outputs_figure_draws_the_recorded_outputs_targets_and_tail_pose(stage2_run):
    cfg, creature, _, flight = _flown(stage2_run, jiggle=True)
    rec = flight.result.recording
    fig = plots.outputs_figure(creature, flight)
    ax_s, ax_p, ax_q, ax_t = fig.axes[:4]
    assert [creature.joint_names[a] for a in plots.output_dofs(creature)] == [
        "L0_theta", "R0_theta", "L0_psi", "R0_psi"]
    dofs = plots.output_dofs(creature, rec["target"], rec["outputs"])
    assert len(rec["time"]) == 81  # 4 s: shorter than the window, all of it is shown
    for k, a in enumerate(dofs):
        np.testing.assert_allclose(ax_s.get_lines()[k].get_ydata(), rec["outputs"][:, 2 * a])
        np.testing.assert_allclose(ax_p.get_lines()[k].get_ydata(),
                                   rec["outputs"][:, 2 * a + 1])
        np.testing.assert_allclose(ax_q.get_lines()[k].get_ydata(),
                                   np.degrees(rec["target"][:, a]))
    for k in range(3):
        np.testing.assert_allclose(ax_t.get_lines()[k].get_ydata(),
                                   np.degrees(rec["tail_pose"][:, k]))
    # the network moves the tail: the recorded pose leaves the genome's neutral one
    tail = creature.genome.tail
    np.testing.assert_allclose(rec["tail_pose"][0], [tail.bend, 0.0, tail.spread])
    assert np.ptp(rec["tail_pose"][:, 1]) > 0
    assert np.any(rec["outputs"][1:, 2 * dofs[0]] != 0)


def test_outputs_figure_shows_the_segment_that_moves(stage2_run):
    """A glider steering with its tip spars (segment 1) is shown by them."""
    _, creature, _, _ = _flown(stage2_run)
    names = creature.joint_names
    targets = np.zeros((50, len(names)))
    assert plots.output_dofs(creature, targets) == plots.output_dofs(creature)  # none moves
    targets[10:, names.index("L1_theta")] = 0.04
    targets[10:, names.index("R1_theta")] = -0.04
    assert [names[a] for a in plots.output_dofs(creature, targets)] == [
        "L1_theta", "R1_theta", "L1_psi", "R1_psi"]


def test_outputs_figure_shows_the_segment_the_network_moves(stage2_run):
    """A flapper's largest stroke is its own gait: where the network's wing
    outputs move, that segment is shown instead; with no output moving, the
    targets decide."""
    _, creature, _, flight = _flown(stage2_run)
    names = creature.joint_names
    targets = np.zeros((50, len(names)))
    targets[:, names.index("L1_psi")] = np.sin(np.arange(50))  # the gait's stroke
    outputs = np.zeros((50, flight.outputs.shape[1]))
    assert [names[a] for a in plots.output_dofs(creature, targets, outputs)][0] == "L1_theta"
    outputs[20:, 2 * names.index("R0_psi") + 1] = 0.3  # a phase output of the root
    assert [names[a] for a in plots.output_dofs(creature, targets, outputs)] == [
        "L0_theta", "R0_theta", "L0_psi", "R0_psi"]


def test_output_window_is_where_the_shown_outputs_change():
    time = np.arange(0.0, 30.01, 0.05)
    outputs = np.zeros((len(time), 6))
    outputs[1:, 0] = 0.1                       # the first output: no change
    wiggle = (time >= 20) & (time < 23)
    outputs[wiggle, 0] = np.sin(time[wiggle] * 9)
    t0, t1 = plots.output_window(time, outputs, [0], width=5.0)
    assert t1 - t0 == pytest.approx(5.0)
    assert t0 <= 20.0 and t1 >= 23.0 - 0.05
    assert plots.output_window(time[:40], outputs[:40], [0], width=5.0) == (0.0, time[39])


def test_flight_figure_draws_the_path_and_the_recorded_target(stage2_run):
    cfg, _, path, flight = _flown(stage2_run, "right", steps=60)
    rec = flight.result.recording
    np.testing.assert_array_equal(flight.path_target, rec["path_target"])
    np.testing.assert_array_equal(flight.position, rec["qpos"][:, :3])
    np.testing.assert_allclose(flight.path_world, path.world(cfg.sim.altitude))
    fig = plots.flight_figure(flight)
    top = fig.axes[0]
    drawn = {ln.get_label(): ln for ln in top.get_lines()}
    xy = np.column_stack([drawn["path"].get_xdata(), drawn["path"].get_ydata()])
    xy = xy[np.isfinite(xy).all(axis=1)]
    # the path as far as the box around the flight: on the path's first leg (y = 0)
    assert len(xy) > 10 and np.abs(xy[:, 1]).max() < 1e-9
    assert xy[:, 0].max() <= max(flight.position[:, 0].max(),
                                 flight.path_target[:, 0].max()) * 1.2
    assert "path 'right'" in fig._suptitle.get_text()


HISTORY2 = {"generation": np.arange(5.0),
            "best": np.array([-500.0, -520, -530, -530, -560]),
            "median": np.array([1e6 - 400, -480, -500, -510, -530]),
            "mean": np.array([7e5, 1.6e5, -490, 3.3e5, -520]),
            "survivors": np.array([2.0, 5, 6, 4, 6]),
            "heading_failures": np.array([3.0, 1, 0, 1, 0]),
            "blowups": np.array([1.0, 0, 0, 1, 0]),
            "check_time": np.array([1.0, 2.5, 4, 4, 4]),
            "best_completion": np.array([0.05, 0.06, 0.08, 0.08, 0.1])}


def test_path_fitness_figure_scales_to_the_survivors_and_marks_penalties():
    lo, hi = plots.path_fitness_range(HISTORY2, 1e5)
    assert lo < -560 and -480 < hi < -400  # set by the best and unpenalised medians
    fig = plots.path_fitness_figure(HISTORY2, population=6, episode=4.0)
    ax, ax_c, ax_g = fig.axes[:3]
    assert ax.get_ylim() == pytest.approx((lo, hi))
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    np.testing.assert_allclose(lines["best"].get_ydata(), HISTORY2["best"])
    mean = lines["mean (penalties included)"].get_ydata()
    assert np.isnan(mean[[0, 1, 3]]).all() and mean[2] == -490
    # triangles on the top edge: the mean at generations 0, 1, 3, the median at 0
    tri = [ln for ln in ax.get_lines() if ln.get_marker() == "^" and len(ln.get_xdata())]
    assert sorted(tuple(ln.get_xdata()) for ln in tri) == [(0.0,), (0.0, 1.0, 3.0)]
    # groups stacked per generation, adding up to the population
    tops = np.zeros(5)
    for bar in ax_g.patches:
        tops[int(round(bar.get_x() + bar.get_width() / 2))] += bar.get_height()
    np.testing.assert_allclose(tops, 6.0)
    np.testing.assert_allclose(ax_c.get_lines()[0].get_ydata(), HISTORY2["check_time"])


def test_stage2_run_trained_on_random_paths_flies_its_best_generations_path(
        stage2_genome, tmp_path):
    from patagia.model.paths import generation_paths

    run = tmp_path / "rnd"
    assert main(["train", "--creature", str(stage2_genome), "--paths", "random:2",
                 "--out", str(run), *TRAIN]) == 0
    cfg = Config.load(run / "config.toml")
    best = runs.read_history(run / "history.csv")["best"]
    g = len(best) - 1 - int(np.argmin(best[::-1]))
    path = runs.trained_path(run, cfg)
    np.testing.assert_array_equal(path.waypoints,
                                  generation_paths("random:2", cfg, 0, g)[0].waypoints)
    assert main(["plot", str(run), "--seconds", "1"]) == 0
    assert sorted(p.name for p in (run / "plots").iterdir()) == STAGE2_NAMES


def test_path_fitness_figure_of_a_run_whose_every_best_is_penalised():
    h = {"generation": np.arange(3.0), "best": np.array([1e6 - 50, 1e6 - 80, 2e6 - 10]),
         "mean": np.array([1.5e6, 1.6e6, 2e6]), "median": np.array([1.4e6, 1.5e6, 2e6])}
    assert plots.path_fitness_range(h, 1e5) is None
    fig = plots.path_fitness_figure(h)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), h["best"])
    lo, hi = ax.get_ylim()
    assert lo <= h["best"].min() and hi >= h["mean"].max()
