"""The pipeline the plain commands run (issue 19): presets, the trim a stage-1
run records and stage 2 reads, the structured start, the curriculum, and a
stage-2 run folder (or its brain file alone) that flies as it was trained."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support.killing import kill_midway

from patagia.model.brain import Brain, Layout
from patagia.model.config import PRESETS, Config, ConfigError, preset
from patagia.model.curriculum import Phase, phase_at, phases
from patagia.model.genome import Genome, random_genome
from patagia.model.structured import N_PARAMS, law_weights, start_params
from patagia.model.trim import LEAD_DISTANCE, Trim, TrimError, stage2_settings

ROOT = Path(__file__).resolve().parent.parent
EX = ROOT / "examples"
CLI = [sys.executable, "-m", "patagia.cli"]


def _run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


# ------------------------------------------------------------------ presets
# The paper's settings, Table 1 and the Results section (DESIGN.md where the
# paper is silent): `--preset paper` is Config() itself, for every command.
PAPER = {
    "ga.population": 200, "ga.generations": 100, "ga.elite": 0.2, "ga.copy": 0.3,
    "ga.crossover": 0.3, "ga.graft": 0.3, "ga.random": 0.1, "ga.tournament": 0.9,
    "fitness.steps": 500, "fitness.ka": 20.0, "fitness.kb": 1.0, "fitness.kc": 2.0,
    "fitness.cull_fraction": 0.25, "fitness.cull_ratio": 0.2,
    "sim.control_dt": 0.05, "sim.speed": 50.0, "sim.altitude": 1000.0, "sim.roll_rate": 0.0,
    "stage1.energy": False,
    "stage2.population": 200, "stage2.generations": 300, "stage2.optimizer": "ga",
    "stage2.hidden_ratio": 1.0, "stage2.k1": 1.0, "stage2.k2": 3.0, "stage2.k3": 2.0,
    "stage2.penalty_heading": 1e6, "stage2.penalty_blowup": 2e6, "stage2.check_alpha": 0.25,
    "stage2.objective": "paper", "stage2.gyro": "rate", "stage2.target_time": 1.0,
    "stage2.path_glide_ratio": 6.0, "stage2.init": "zero", "stage2.search": "full",
    "stage2.curriculum": False, "stage2.from_trim": False, "stage2.tail_motion_weight": 0.0,
    "stage2.validation_paths": 0,
}


def _value(cfg: Config, key: str):
    section, _, name = key.partition(".")
    return getattr(getattr(cfg, section), name)


@pytest.mark.parametrize("command", ["evolve", "train", "simulate"])
def test_preset_paper_sets_exactly_the_papers_settings(command):
    cfg = preset("paper", command)
    assert cfg.to_dict() == Config().to_dict()
    assert {k: _value(cfg, k) for k in PAPER} == PAPER


def test_the_default_preset_changes_only_its_documented_keys():
    for command in ("evolve", "train"):
        cfg, table = preset("patagia", command), PRESETS["patagia"][command]
        changed = {f"{s}.{k}" for s, sec in cfg.to_dict().items() for k, v in sec.items()
                   if Config().to_dict()[s][k] != v}
        assert changed == set(table), command
        assert all(_value(cfg, k) == v for k, v in table.items())
    assert preset("patagia", "simulate").to_dict() == Config().to_dict()
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("fast", "evolve")


def test_evolve_writes_its_preset_into_the_run_and_paper_writes_table_1(tmp_path):
    for name, expected in (("patagia", preset("patagia", "evolve")), ("paper", Config())):
        out = tmp_path / name
        done = _run("evolve", "--out", str(out), "--preset", name, "--quiet",
                    "--set", "ga.population=4", "--set", "ga.generations=1",
                    "--set", "fitness.steps=20")
        assert done.returncode == 0, done.stderr
        expected.set("ga.population", 4)
        expected.set("ga.generations", 1)
        expected.set("fitness.steps", 20)
        assert Config.load(out / "config.toml").to_dict() == expected.to_dict()


# --------------------------------------------------------------------- trim
def test_trim_settings_follow_their_rules():
    trim = Trim(speed=26.64, glide_ratio=6.2, sink_rate=4.2, spirally_stable=True,
                time_aloft=100.0, seconds=100.0, start_speed=27.0, roll_rate=0.5,
                max_bank=10.0, heading_change=15.0)
    s = stage2_settings(trim, 3000.0, 0.05)
    assert s["sim.speed"] == 26.6 and s["sim.roll_rate"] == 0.0
    assert s["stage2.path_glide_ratio"] == round(0.8 * 6.2, 1)  # a little steeper than its glide
    assert s["stage2.target_time"] == round(LEAD_DISTANCE / 26.6, 2)
    assert s["stage2.steps"] == int(np.ceil(1.3 * 3000.0 / 26.6 / 0.05))
    fast = stage2_settings(dataclasses.replace(trim, speed=80.0), 3000.0, 0.05)
    assert fast["stage2.target_time"] == 2.0  # the lead time's floor
    assert Trim.from_dict(trim.to_dict()) == trim
    for bad in ({**trim.to_dict(), "speed": float("nan")}, {**trim.to_dict(), "speed": -1},
                {**trim.to_dict(), "spirally_stable": 1}, [1, 2]):
        with pytest.raises(TrimError):
            Trim.from_dict(bad)


def test_the_trim_of_the_slow_example_is_its_glide():
    from patagia.sim.trim import measure_trim

    g = Genome.load(EX / "energy_slow_seed1.json")
    trim = measure_trim(g, preset("patagia", "evolve"))
    # examples/README.md: it glides straight at 26.5 m/s, sinking 4.1 m/s (L/D 6.5)
    assert trim.aloft and trim.spirally_stable
    assert 25.5 < trim.speed < 27.5 and 3.8 < trim.sink_rate < 4.6
    assert 5.8 < trim.glide_ratio < 6.8
    # a creature that rolls off and circles is not spirally stable
    rolls = measure_trim(Genome.load(EX / "energy_seed3.json"), preset("patagia", "evolve"))
    assert not rolls.spirally_stable


@pytest.fixture(scope="module")
def stage1_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("s1") / "run"
    done = _run("evolve", "--out", str(out), "--seed", "2", "--quiet", "--workers", "2",
                "--set", "ga.population=6", "--set", "ga.generations=2",
                "--set", "fitness.steps=60")
    assert done.returncode == 0, done.stderr
    return out


TINY = ["--set", "stage2.population=4", "--set", "stage2.generations=2", "--quiet",
        "--workers", "2"]


def test_a_stage1_run_records_the_trim_and_train_reads_it_and_a_set_wins(stage1_run,
                                                                        tmp_path):
    from patagia.runs import read_trim
    from patagia.sim.trim import measure_trim

    trim = read_trim(stage1_run)
    assert trim is not None
    best = Genome.load(stage1_run / "best.json")
    assert trim == measure_trim(best, Config.load(stage1_run / "config.toml"))
    out = tmp_path / "s2"
    done = _run("train", "--creature", str(stage1_run), "--path", "left", "--out", str(out),
                "--set", "stage2.target_time=2.5", *TINY)
    assert done.returncode == 0, done.stderr
    meta = json.loads((out / "train.json").read_text())
    assert meta["trim_from"] == str(stage1_run / "trim.json")
    assert Trim.from_dict(meta["trim"]) == trim
    cfg = Config.load(out / "config.toml")
    length = max(_path_length(p) for p in ("left",))
    derived = stage2_settings(trim, length, cfg.sim.control_dt)
    assert cfg.sim.speed == derived["sim.speed"]
    assert cfg.stage2.path_glide_ratio == derived["stage2.path_glide_ratio"]
    assert cfg.stage2.steps == derived["stage2.steps"]
    assert cfg.stage2.target_time == 2.5  # the --set, not the trim's
    assert "stage2.target_time" not in meta["from_trim"]


def _path_length(name: str) -> float:
    from patagia.model.paths import builtin

    return builtin(name, 6.0).length


def test_train_measures_the_trim_of_a_genome_file(tmp_path):
    out = tmp_path / "s2"
    done = _run("train", "--creature", str(EX / "energy_slow_seed1.json"), "--path", "left",
                "--out", str(out), "--set", "stage2.generations=1", *TINY[2:])
    assert done.returncode == 0, done.stderr
    meta = json.loads((out / "train.json").read_text())
    assert meta["trim_from"] == "measured"
    assert 25.5 < Config.load(out / "config.toml").sim.speed < 27.5


# ------------------------------------------------------- structured start
def test_the_structured_start_is_the_documented_network():
    g = Genome.load(EX / "energy_slow_seed1.json")
    layout = Layout.for_genome(g, 1.0)  # the paper's H = n_in
    w1, w2 = layout.split(law_weights(start_params(), g, layout))
    off, names = layout.offsets, g.joint_names
    mem_y, mem_x = 2 * names.index("L0_psi") + 1, 2 * names.index("R0_psi") + 1
    mem_t = 2 * names.index("L0_theta") + 1
    expected1 = np.zeros_like(w1)
    expected1[3, off["in_gyro"] + 1] = expected1[4, off["in_gyro"]] = 2.0
    expected2 = np.zeros_like(w2)
    expected2[mem_y, 3] = expected2[mem_x, 4] = 2.0
    assert np.array_equal(w1, expected1) and np.array_equal(w2, expected2)
    # each parameter sets its documented weights and no other
    tail, prev, target, gyro = off["out_tail"], off["in_previous"], off["in_target"], \
        off["in_gyro"]
    where = {  # parameter -> (layer, row, column) of the weights it moves
        "a": [(1, 0, target + 1)], "b": [(1, 0, gyro + 1)], "e": [(1, 0, prev + tail + 1)],
        "o1": [(2, tail + 1, 0)], "c": [(1, 1, target + 2)], "d": [(1, 1, gyro)],
        "f": [(1, 1, gyro + 2)], "o2": [(2, tail, 1)], "k": [(1, 2, target + 1)],
        "o3": [(2, tail + 1, 2)], "q": [(1, 0, gyro + 1), (1, 0, prev + mem_y)],
        "q2": [(1, 1, gyro), (1, 1, prev + mem_x)],
        # the bearing rate: its memory unit (hidden 5 -> the L0_theta phase) and the roll unit
        "r": [(1, 0, target + 1), (1, 0, prev + mem_t), (1, 5, target + 1), (2, mem_t, 5)]}
    from patagia.model.structured import PARAM_NAMES

    for i, name in enumerate(PARAM_NAMES):
        p = start_params()
        p[i] = 1.0
        d1, d2 = (a - b for a, b in zip(layout.split(law_weights(p, g, layout)), (w1, w2),
                                        strict=True))
        moved = sorted([(1, *ix) for ix in np.argwhere(d1)] + [(2, *ix) for ix in np.argwhere(d2)])
        assert moved == sorted(where[name]), name
    assert len(PARAM_NAMES) == N_PARAMS


def test_the_structured_law_flies_the_shipped_slow_course_brain_exactly():
    """The law moved from the recipe script into the product: the parameters of
    the slow creature's course brain (found by experiments/stage2_law.py before)
    give its weights in any network of at least 5 hidden units, and fly the same."""
    from patagia.model.paths import builtin
    from patagia.sim.develop import develop
    from patagia.sim.flight import fly_one

    law = np.array([-3.4465047, -0.57734271, -1.82060389, 1.36113928, 6.45228402, -2.59837236,
                    -0.11043583, -4.72054097, -2.43104645, 2.48631864, 2.01843524, 1.5125672])
    g = Genome.load(EX / "energy_slow_seed1.json")
    cfg = preset("patagia", "train")
    cfg.sim.speed, cfg.stage2.path_glide_ratio, cfg.stage2.target_time = 26.5, 5.0, 3.25
    small, paper = Layout.for_genome(g, 0.14), Layout.for_genome(g, 1.0)
    flown = []
    for layout in (small, paper):
        cfg.stage2.hidden_ratio = 0.14 if layout is small else 1.0
        brain = Brain(g, layout, law_weights(law, g, layout))
        flown.append(fly_one(develop(g, cfg), cfg, 400, brain, builtin("left", 5.0)).result)
    assert flown[0].mean_path_distance == flown[1].mean_path_distance
    assert flown[0].completion == flown[1].completion


def test_the_structured_law_needs_six_hidden_units():
    from patagia.model.brain import BrainError

    g = random_genome(np.random.default_rng(0), segments=4)
    with pytest.raises(BrainError, match="hidden units"):
        law_weights(start_params(), g, Layout(g.n_dofs, 5))
    law_weights(start_params(), g, Layout(g.n_dofs, 6))


def test_a_law_from_before_the_bearing_rate_is_the_law_at_r_zero():
    """Brains trained before the bearing rate keep 12 parameters: they give the
    same weights as the 13 with r = 0, bit for bit, and any other length is refused."""
    from patagia.model.brain import BrainError
    from patagia.model.structured import N_PARAMS_BEFORE_RATE, full_params

    g = Genome.load(EX / "energy_slow_seed1.json")
    layout = Layout.for_genome(g, 1.0)
    old = np.random.default_rng(3).normal(size=N_PARAMS_BEFORE_RATE)
    assert np.array_equal(law_weights(old, g, layout),
                          law_weights(np.append(old, 0.0), g, layout))
    assert np.array_equal(full_params(old), np.append(old, 0.0))
    with pytest.raises(BrainError, match="13 parameters"):
        law_weights(np.zeros(11), g, layout)
    # every shipped brain of the structured search gives its weights from its law,
    # those trained before the bearing rate (12 values) as well as after (13)
    sizes = set()
    for path in sorted(EX.glob("*_brain.json")):
        b = Brain.load(path)
        if b.law is not None:
            sizes.add(b.law.size)
            assert np.array_equal(law_weights(b.law, b.genome, b.layout), b.weights), path.name
    assert sizes == {N_PARAMS_BEFORE_RATE, N_PARAMS}


def test_the_bearing_memory_holds_the_bearing_one_step_ago():
    """Hidden unit 5 passes target y through two bipolar sigmoids into the left
    root θ phase output: read back next step it is BEARING_MEMORY × the bearing
    to within 1% over the bearings a flight sees (|y| ≤ 2, 100 m at the 0.02 scale)."""
    from patagia.model.structured import BEARING_MEMORY, PARAM_NAMES

    g = Genome.load(EX / "energy_slow_seed1.json")
    layout = Layout.for_genome(g, 1.0)
    p = start_params()
    p[PARAM_NAMES.index("r")] = 1.0
    w1, w2 = layout.split(law_weights(p, g, layout))
    off = layout.offsets
    mem_t = off["out_wing"] + 2 * g.joint_names.index("L0_theta") + 1

    def bipolar(x):
        return 2.0 / (1.0 + np.exp(-x)) - 1.0

    for y in np.linspace(-2.0, 2.0, 41):
        x = np.zeros(layout.n_in)
        x[off["in_target"] + 1] = y
        held = bipolar(w2 @ bipolar(w1 @ x))[mem_t]  # an output, read back as an input
        assert abs(held - BEARING_MEMORY * y) <= 0.01 * BEARING_MEMORY * abs(y) + 1e-15


def test_genome_joint_names_are_developments():
    from patagia.sim.develop import develop

    for seed in range(3):
        g = random_genome(np.random.default_rng(seed))
        assert develop(g).joint_names == g.joint_names


# --------------------------------------------------------------- curriculum
def test_the_curriculum_goes_from_one_turn_to_both_ways_to_the_given_paths():
    plan = phases("course", 150, True)
    assert plan == [Phase(("left",), 0, 1.0), Phase(("s-curve", "zigzag"), 30, 0.3),
                    Phase(("course",), 60, 0.2)]
    assert [phase_at(plan, g) for g in (0, 29, 30, 59, 60, 149)] == [0, 0, 1, 1, 2, 2]
    assert phases("random:2", 150, True)[-1].paths == ("random:2",)
    assert phases("left", 150, True) == [Phase(("left",), 0, 1.0)]  # easy: no curriculum
    assert phases("course", 150, False) == [Phase(("course",), 0, 1.0)]
    assert Phase.from_dict(plan[1].to_dict()) == plan[1]


# ------------------------------------------------- a run folder flies its brain
@pytest.fixture(scope="module")
def stage2_run(tmp_path_factory) -> Path:
    """A short default train (the curriculum's three phases) on the slow example."""
    out = tmp_path_factory.mktemp("s2") / "run"
    done = _run("train", "--creature", str(EX / "energy_slow_seed1.json"), "--path", "s-curve",
                "--out", str(out), "--seed", "1", "--quiet", "--workers", "2",
                "--set", "stage2.population=6", "--set", "stage2.generations=10")
    assert done.returncode == 0, done.stderr
    return out


def test_a_stage2_run_folder_alone_flies_its_brain_as_at_the_end_of_training(stage2_run,
                                                                           tmp_path):
    rows = [json.loads(json.dumps(r)) for r in _history(stage2_run)]
    meta = json.loads((stage2_run / "train.json").read_text())
    assert [p["paths"] for p in meta["phases"]] == [["left"], ["s-curve", "zigzag"],
                                                    ["s-curve"]]
    last = [r for r in rows if int(r["generation"]) >= meta["phases"][-1]["start"]]
    best = min(last, key=lambda r: float(r["best"]))
    brain_file = tmp_path / "brain.json"  # the brain alone, outside its run folder
    shutil.copy(stage2_run / "best.json", brain_file)
    for brain in (str(stage2_run), str(brain_file)):
        done = _run("simulate", str(EX / "energy_slow_seed1.json"), "--brain", brain,
                    "--path", "s-curve", "--json")
        assert done.returncode == 0, done.stderr
        got = json.loads(done.stdout)
        assert got["mean_path_distance"] == float(best["best_mean_distance"]), brain
        assert got["completion"] == float(best["best_completion"]), brain


def _history(run: Path) -> list[dict[str, str]]:
    import csv

    with open(run / "history.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_resume_across_a_curriculum_phase_equals_uninterrupted(stage2_run, tmp_path):
    """Killed at the end of the curriculum's first phase (its checkpoint holds
    that phase's search; the next generation starts the second), or later, the
    run resumes into the same phases and ends with the same brains."""
    out = tmp_path / "run"
    cmd = [*CLI, "train", "--creature", str(EX / "energy_slow_seed1.json"), "--path",
           "s-curve", "--out", str(out), "--seed", "1", "--quiet", "--workers", "1",
           "--set", "stage2.population=6", "--set", "stage2.generations=10"]
    second = json.loads((stage2_run / "train.json").read_text())["phases"][1]["start"]
    reached = kill_midway(cmd, out, after=second)
    assert second <= reached < 10
    done = _run("train", "--out", str(out), "--resume", "--quiet", "--workers", "2")
    assert done.returncode == 0, done.stderr
    strip = [{k: v for k, v in r.items() if k != "seconds"} for r in _history(out)]
    assert strip == [{k: v for k, v in r.items() if k != "seconds"}
                     for r in _history(stage2_run)]
    assert (out / "best.json").read_text() == (stage2_run / "best.json").read_text()


def test_a_short_default_train_improves_on_its_first_generation_and_the_zero_brain_held_out(
        tmp_path):
    """48 flights of the default search on the left turn: on the right turn, which
    it never flew, its best brain scores better (the distance objective) than
    generation 0's best and than the zero brain (the stage-1 gait)."""
    from patagia.model.paths import builtin
    from patagia.sim.evaluate import PathEvaluator
    from patagia.stages.stage2 import objective

    out = tmp_path / "run"
    done = _run("train", "--creature", str(EX / "energy_slow_seed1.json"), "--path", "left",
                "--out", str(out), "--seed", "1", "--quiet", "--workers", "2",
                "--set", "stage2.population=8", "--set", "stage2.generations=6")
    assert done.returncode == 0, done.stderr
    best = Brain.load(out / "best.json")
    first = Brain.load(out / "generations" / "gen_0000.json")
    cfg = Config.from_dict(best.config)
    held_out = builtin("right", cfg.stage2.path_glide_ratio)
    ev, _ = PathEvaluator(cfg, best.genome, 2).evaluate(
        [best.weights, first.weights, np.zeros(best.layout.n_weights)], [held_out],
        cfg.stage2.steps * cfg.sim.control_dt)
    score = objective(ev, cfg.stage2)
    assert score[0] < score[1] and score[0] < score[2], (score, ev)
