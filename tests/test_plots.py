"""`patagia plot`: the curves behind each figure, and every figure written for a
genome and for a stage-1 run folder (hand-made and real)."""

from __future__ import annotations

import math
import shutil

import imageio.v2 as imageio
import numpy as np
import pytest

from patagia import _core, plots
from patagia.cli import main
from patagia.config import Config
from patagia.develop import develop
from patagia.episode import aero_params
from patagia.genome import random_genome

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
    h = plots.read_history(run / "history.csv")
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
    h = plots.read_history(run / "history.csv")
    assert list(h["generation"]) == [0.0, 1.0]
