"""Stage 1 end to end on tiny real runs (real MuJoCo, real files, a real
`kill -9`): elitism, cull threshold, run folder contents, resume equals the
uninterrupted run, thread-count independence, corrupted checkpoints."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from patagia import cli, runs
from patagia.model.config import Config, ConfigError, preset
from patagia.model.genome import Genome, random_genome
from patagia.sim.episode import Result
from patagia.sim.evaluate import Flight, LocalEvaluator
from patagia.stages.stage1 import HISTORY_COLUMNS, cull_threshold, energy_term, evolve

TINY = ["ga.population=12", "ga.generations=4", "fitness.steps=100"]


def tiny_config(extra: list[str] | None = None) -> Config:
    cfg = Config()
    cfg.apply_overrides(TINY + (extra or []))
    return cfg


def evolve_cmd(out: Path, seed: int, sets: list[str]) -> list[str]:
    """`patagia evolve` in a fresh process, 2 workers, no progress bar."""
    return [sys.executable, "-m", "patagia.cli", "evolve", "--out", str(out), "--seed",
            str(seed), "--workers", "2", "--quiet", *[a for kv in sets for a in ("--set", kv)]]


def history(run: Path) -> list[dict[str, str]]:
    """history.csv without the wall-clock column (the one thing allowed to differ)."""
    with open(run / "history.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


def run_files(run: Path) -> dict[str, str]:
    """Every genome the run wrote, by name."""
    out = {"best.json": (run / "best.json").read_text()}
    for f in sorted((run / "generations").glob("*.json")):
        out[f.name] = f.read_text()
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """A tiny uninterrupted run (2 workers)."""
    out = tmp_path_factory.mktemp("ref") / "run"
    evolve(tiny_config(), out, seed=3, workers=2)
    return out


# ------------------------------------------------------------------- the run
def test_tiny_evolve_writes_a_complete_run_folder(reference):
    names = {p.name for p in reference.iterdir()}
    assert {"meta.json", "config.toml", "history.csv", "checkpoint.json",
            "checkpoint.prev.json", "best.json", "best.xml", "generations"} <= names
    assert sorted(p.name for p in (reference / "generations").iterdir()) == \
        [f"gen_{k:04d}.json" for k in range(4)]
    assert json.loads((reference / "meta.json").read_text())["stage"] == "stage1"
    assert Config.load(reference / "config.toml").to_dict() == tiny_config().to_dict()
    with open(reference / "history.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == HISTORY_COLUMNS and [int(r["generation"]) for r in rows] == [0, 1, 2, 3]
    for r in rows:
        assert float(r["best"]) >= float(r["median"]) and float(r["best"]) >= float(r["mean"])
        assert 0 <= int(r["aloft"]) + int(r["culled"]) + int(r["blowups"]) <= 12
    # the MJCF loads in plain MuJoCo and best.json is the last generation's best
    import mujoco

    mujoco.MjModel.from_xml_string((reference / "best.xml").read_text())
    assert (reference / "best.json").read_text() == \
        (reference / "generations/gen_0003.json").read_text()


def test_elitism_never_loses_the_best_and_the_best_is_what_it_flew(reference):
    best = [float(r["best"]) for r in history(reference)]
    assert all(b >= a for a, b in zip(best, best[1:], strict=False))
    assert best[-1] >= best[0]
    last = json.loads((reference / "checkpoint.json").read_text())
    before = json.loads((reference / "checkpoint.prev.json").read_text())
    # the previous generation's two best head the last one unchanged, with their records
    order = sorted(range(12), key=lambda k: -before["fitness"][k])[:2]
    assert last["population"][:2] == [before["population"][k] for k in order]
    assert last["records"][:2] == [before["records"][k] for k in order]
    assert last["population"][0] == json.loads((reference / "generations/gen_0002.json")
                                               .read_text())
    # best.json is the last generation's best, and re-flying it gives its fitness exactly
    k = max(range(12), key=lambda i: last["fitness"][i])
    assert last["population"][k] == json.loads((reference / "best.json").read_text())
    assert last["records"][k]["end_reason"] != "culled"  # so the cull cannot change it
    flown = LocalEvaluator().evaluate(tiny_config(),
                                      [Flight(Genome.from_dict(last["population"][k]))])[0]
    assert flown.fitness == last["fitness"][k] == best[-1]


def test_same_seed_gives_the_same_run_with_one_or_two_workers(reference, tmp_path):
    evolve(tiny_config(), tmp_path / "one", seed=3, workers=1)
    assert history(tmp_path / "one") == history(reference)
    assert run_files(tmp_path / "one") == run_files(reference)


def test_same_seed_gives_the_same_run_whatever_the_cpus_numerical_kernels(
        tmp_path, other_kernels_env):
    """Development and fitness do not go through the BLAS or numpy's
    CPU-dispatched loops (docs/model.md, Reproducibility): when development used
    numpy's `@`, OpenBLAS's Prescott kernel gave this run other creatures."""
    runs = []
    for name, env in (("here", None), ("other", other_kernels_env)):
        out = tmp_path / name
        subprocess.run(evolve_cmd(out, 5, TINY + ["stage1.energy=true"]), check=True, env=env,
                       capture_output=True)
        runs.append(out)
    assert history(runs[0]) == history(runs[1])
    assert run_files(runs[0]) == run_files(runs[1])


def test_cull_threshold_is_a_fifth_of_the_previous_least_fitness_when_positive(tmp_path):
    cfg = tiny_config(["ga.generations=3"])
    assert cull_threshold(500.0, cfg) == pytest.approx(100.0)
    assert cull_threshold(-3.0, cfg) is None and cull_threshold(0.0, cfg) is None
    assert cull_threshold(None, cfg) is None

    class Spy(LocalEvaluator):
        thresholds: list = []

        def evaluate_parts(self, cfg, parts, **settings):
            self.thresholds.append(settings["cull_threshold"])
            return super().evaluate_parts(cfg, parts, **settings)

    spy = Spy(workers=2)
    evolve(cfg, tmp_path / "run", seed=5, evaluator=spy)
    ckpt = json.loads((tmp_path / "run/checkpoint.prev.json").read_text())  # generation 1
    assert spy.thresholds[0] is None  # generation 0 has nobody to compare with
    least1 = min(r["eq11"] for r in ckpt["records"])
    assert spy.thresholds[-1] == pytest.approx(0.2 * least1) if least1 > 0 else \
        spy.thresholds[-1] is None


def test_pipelined_evaluation_equals_evaluating_part_by_part(tmp_path):
    """evaluate_parts develops the next part while one flies: the same results
    as evaluate on each part, and evolve gives the same run as with an evaluator
    that has no pipeline (the Ray backend's case)."""
    cfg = tiny_config(["ga.generations=3"])
    rng = np.random.default_rng(3)
    flights = [Flight(random_genome(rng, cfg.genome)) for _ in range(7)]
    parts = [flights[:3], flights[3:4], flights[4:]]
    ev = LocalEvaluator(workers=2)
    piped = list(ev.evaluate_parts(cfg, parts))
    assert [len(p) for p in piped] == [3, 1, 3]
    for part, got in zip(parts, piped, strict=True):
        assert [r.metrics() for r in got] == [r.metrics() for r in ev.evaluate(cfg, part)]

    class Plain:
        def evaluate(self, cfg, flights, **settings):
            return ev.evaluate(cfg, flights, **settings)

    evolve(cfg, tmp_path / "piped", seed=4, evaluator=ev)
    evolve(cfg, tmp_path / "plain", seed=4, evaluator=Plain())
    assert history(tmp_path / "piped") == history(tmp_path / "plain")
    assert run_files(tmp_path / "piped") == run_files(tmp_path / "plain")


def test_a_genome_that_fails_to_develop_is_a_blowup_in_the_pipeline(monkeypatch):
    """A genome MuJoCo refuses becomes a blow-up result in its place, the rest of
    its part and the next parts are flown as usual."""
    import patagia.sim.develop

    cfg = tiny_config()
    rng = np.random.default_rng(8)
    genomes = [random_genome(rng, cfg.genome) for _ in range(5)]
    flights = [Flight(g) for g in genomes]
    ev = LocalEvaluator(workers=2)
    expected = [r.metrics() for r in ev.evaluate(cfg, flights)]
    real = patagia.sim.develop.develop

    def refuse_the_second(genome, config=None, energy=False):
        if genome is genomes[1]:
            raise ValueError("mj_makeData: not enough memory")
        return real(genome, config, energy)

    monkeypatch.setattr(patagia.sim.develop, "develop", refuse_the_second)
    got = [r for part in ev.evaluate_parts(cfg, [flights[:3], flights[3:]]) for r in part]
    assert got[1].end_reason == "blowup" and got[1].fitness == 0.0
    assert got[1].error == "development failed: ValueError: mj_makeData: not enough memory"
    assert [r.metrics() for k, r in enumerate(got) if k != 1] == \
        [m for k, m in enumerate(expected) if k != 1]


# -------------------------------------------------------------------- resume
def test_resume_after_kill_9_equals_the_uninterrupted_run(tmp_path):
    sets = ["ga.population=8", "ga.generations=6", "fitness.steps=100"]
    cfg = preset("patagia", "evolve")  # what the command line runs by default
    cfg.apply_overrides(sets)
    evolve(cfg, tmp_path / "ref", seed=11, workers=2)

    out = tmp_path / "killed"
    proc = subprocess.Popen(evolve_cmd(out, 11, sets), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    killed_at = None
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            gen = json.loads((out / "checkpoint.json").read_text())["generation"]
        except (OSError, ValueError, KeyError):
            gen = -1
        if gen >= 1:
            os.kill(proc.pid, signal.SIGKILL)
            killed_at = gen
            break
        time.sleep(0.01)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    assert killed_at is not None and not (out / "best.json").exists()
    # a run in progress already flies its last finished generation's best
    assert runs.load_creature_genome(str(out), cfg) is not None

    assert cli.main(["evolve", "--out", str(out), "--resume", "--workers", "1", "--quiet"]) == 0
    assert history(out) == history(tmp_path / "ref")
    assert run_files(out) == run_files(tmp_path / "ref")


def test_truncated_checkpoint_falls_back_to_the_previous_one(reference, tmp_path, capsys):
    out = tmp_path / "run"
    evolve(tiny_config(["ga.generations=3"]), out, seed=3, workers=2)
    ckpt = out / "checkpoint.json"
    text = ckpt.read_text()
    ckpt.write_text(text[: len(text) // 2])  # a crash mid-write on a filesystem without rename
    assert cli.main(["evolve", "--out", str(out), "--resume", "--quiet",
                     "--set", "ga.generations=4"]) == 0
    err = capsys.readouterr().err
    assert "truncated or corrupted" in err and "generation 1" in err
    assert history(out) == history(reference)
    assert run_files(out) == run_files(reference)


def test_a_corrupted_checkpoint_with_valid_json_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    evolve(tiny_config(["ga.generations=2"]), out, seed=1)
    for name in ("checkpoint.json", "checkpoint.prev.json"):
        doc = json.loads((out / name).read_text())
        doc["fitness"][0] += 1.0  # one flipped value: the checksum catches it
        (out / name).write_text(json.dumps(doc))
    assert cli.main(["evolve", "--out", str(out), "--resume", "--quiet",
                     "--set", "ga.generations=3"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "checksum mismatch" in err


# ------------------------------------------------------------------- the CLI
def test_existing_folder_is_refused_without_resume_or_overwrite(reference, tmp_path, capsys):
    before = (reference / "history.csv").read_text()
    assert cli.main(["evolve", "--out", str(reference), "--quiet"] +
                    [a for s in TINY for a in ("--set", s)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--resume" in err and "--overwrite" in err
    assert (reference / "history.csv").read_text() == before


def test_overwrite_replaces_only_run_files(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "history.csv").write_text("stale")
    args = ["evolve", "--out", str(out), "--overwrite", "--quiet"] + \
        [a for s in TINY + ["ga.generations=1"] for a in ("--set", s)]
    assert cli.main(args) == 0
    assert (out / "notes.txt").read_text() == "mine"
    assert len(history(out)) == 1


def test_resume_refuses_other_stages_and_changed_settings(reference, tmp_path, capsys):
    other = tmp_path / "stage2run"
    other.mkdir()
    (other / "meta.json").write_text(json.dumps({"format": "patagia.run", "version": 1,
                                                 "stage": "stage2", "seed": 0}))
    assert cli.main(["evolve", "--out", str(other), "--resume"]) == 2
    assert "stage2" in capsys.readouterr().err
    saved = Config.load(reference / "config.toml").ga
    population = saved.population
    assert cli.main(["evolve", "--out", str(reference), "--resume", "--set",
                     f"ga.population={population + 1}"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"patagia: --set 'ga.population={population + 1}': the run has ga.population = "
        f"{population}, and only ga.generations can change on --resume")
    assert cli.main(["evolve", "--out", str(reference), "--resume", "--set",
                     "ga.nonsense=1"]) == 2
    assert "unknown config key 'ga.nonsense'" in capsys.readouterr().err
    # the command line the run was started with, plus --resume: the run is complete
    again = tmp_path / "again"
    shutil.copytree(reference, again)
    assert cli.main(["evolve", "--out", str(again), "--resume", "--quiet", "--set",
                     f"ga.population={population}", "--set",
                     f"ga.generations={saved.generations}"]) == 0
    assert history(again) == history(reference)
    assert cli.main(["evolve", "--out", str(reference), "--resume", "--seed", "4"]) == 2
    assert "seed 3" in capsys.readouterr().err
    assert cli.main(["evolve", "--out", str(tmp_path / "none"), "--resume"]) == 2
    assert cli.main(["evolve", "--out", str(reference), "--resume", "--set",
                     "ga.generations=2"]) == 2  # fewer than it already has


# ------------------------------------------------------------------ --init
def _sets(items: list[str]) -> list[str]:
    return [a for s in items for a in ("--set", s)]


def test_init_starts_from_a_runs_population_fittest_first_flown_under_the_new_config(
        reference, tmp_path):
    before = json.loads((reference / "checkpoint.json").read_text())
    order = sorted(range(12), key=lambda k: -before["fitness"][k])
    new = TINY + ["ga.population=16", "ga.generations=2", "stage1.energy=true",
                  "stage1.settle=1.0"]
    out = tmp_path / "from_run"
    assert cli.main(["evolve", "--out", str(out), "--init", str(reference), "--seed", "5",
                     "--quiet"] + _sets(new)) == 0
    gen0 = json.loads((out / "checkpoint.prev.json").read_text())
    assert gen0["generation"] == 0
    assert gen0["population"][:12] == [before["population"][k] for k in order]
    assert json.loads((out / "init.json").read_text()) == gen0["population"][:12]
    for g in gen0["population"][12:]:  # the rest random, valid and new
        Genome.from_dict(g)
        assert g not in before["population"]
    # flown again under the energy term, which the source run did not have
    assert all(r["fitness"] < r["eq11"] for r in gen0["records"])
    assert all(r["fitness"] == r["eq11"] for r in before["records"])
    # the folder's init.json starts the same run again; a genome file starts one too
    again = tmp_path / "from_init_json"
    assert cli.main(["evolve", "--out", str(again), "--init", str(out / "init.json"),
                     "--seed", "5", "--quiet"] + _sets(new)) == 0
    assert history(again) == history(out) and run_files(again) == run_files(out)
    one = tmp_path / "from_genome"
    assert cli.main(["evolve", "--out", str(one), "--init", str(reference / "best.json"),
                     "--quiet"] + _sets(TINY + ["ga.generations=1"])) == 0
    first = json.loads((one / "checkpoint.json").read_text())["population"][0]
    assert first == json.loads((reference / "best.json").read_text())


def test_init_refuses_what_it_cannot_start_from(reference, tmp_path, capsys):
    junk = tmp_path / "junk.json"
    junk.write_text("[1, 2]")
    for init, word in ((tmp_path / "none", "no such"), (junk, "junk.json"),
                       (tmp_path, "meta.json")):
        assert cli.main(["evolve", "--out", str(tmp_path / "run"), "--init", str(init),
                         "--quiet"] + _sets(TINY)) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and word in err, err
    assert cli.main(["evolve", "--out", str(reference), "--resume", "--init",
                     str(reference)]) == 2
    assert "--init" in capsys.readouterr().err


# ------------------------------------------------------------ energy term
def _flight(z: np.ndarray, vx: np.ndarray, roll: np.ndarray | None = None,
            dt: float = 0.05) -> dict[str, np.ndarray]:
    n = len(z)
    qpos = np.zeros((n, 7))
    qpos[:, 2] = z
    r = np.zeros(n) if roll is None else roll
    qpos[:, 3], qpos[:, 4] = np.cos(r / 2), np.sin(r / 2)  # rotation about x
    qvel = np.zeros((n, 6))
    qvel[:, 0] = vx
    return {"time": np.arange(n) * dt, "qpos": qpos, "qvel": qvel}


def _result(power: float = 100.0, aloft: float = 30.0) -> Result:
    return Result(fitness=0.0, time_aloft=aloft, end_reason="timeout", distance_forward=0.0,
                  mean_speed=0.0, mean_sink_rate=0.0, mean_power_per_kg=power,
                  final_position=[0, 0, 0], steps=600)


def test_energy_term_rewards_holding_energy_height_not_trading_speed():
    cfg = Config()
    cfg.apply_overrides(["stage1.energy=true"])
    t = np.arange(601) * 0.05  # 30 s
    level = _flight(np.full(601, 1000.0), np.full(601, 50.0))
    assert energy_term(level, _result(), cfg) == pytest.approx(0.0, abs=1e-9)
    glide = _flight(1000.0 - 9.0 * t, np.full(601, 50.0))  # sinks 9 m/s; scored from 5 s
    assert energy_term(glide, _result(), cfg) == pytest.approx(-9.0 * 25.0)
    # climbing by slowing down: height gained = kinetic height lost, term 0
    v = np.linspace(50.0, 34.0, 601)
    zoom = _flight(1000.0 + (50.0**2 - v**2) / (2 * 9.81), v)
    assert energy_term(zoom, _result(), cfg) == pytest.approx(0.0, abs=1e-9)


def test_energy_term_penalises_power_above_budget_and_steep_attitude():
    cfg = Config()
    cfg.apply_overrides(["stage1.energy=true", "stage1.power_weight=2.0",
                         "stage1.attitude_weight=10.0"])
    level = _flight(np.full(601, 1000.0), np.full(601, 50.0))
    assert energy_term(level, _result(power=250.0, aloft=30.0), cfg) == \
        pytest.approx(-2.0 * 50.0 * 30.0)
    roll = np.zeros(601)
    roll[100:120] = math.radians(90)  # 20 control steps = 1 s at 90°, 30° past the limit
    rolled = _flight(np.full(601, 1000.0), np.full(601, 50.0), roll)
    assert energy_term(rolled, _result(), cfg) == pytest.approx(-10.0 * math.radians(30))


def test_energy_term_asks_for_a_flapping_stroke_with_min_stroke():
    """`stage1.min_stroke`: fitness lost per degree the larger wing-root θ
    joint's peak-to-peak, as flown from `settle` on, falls short of it; off by
    default."""
    cfg = Config()
    cfg.apply_overrides(["stage1.energy=true", "stage1.min_stroke=30", "stage1.stroke_weight=4"])
    t = np.arange(601) * 0.05
    flight = _flight(np.full(601, 1000.0), np.full(601, 50.0))
    joints = np.zeros((601, 4))  # one segment a wing: L0 θ, ψ, R0 θ, ψ
    flight["qpos"] = np.hstack([flight["qpos"], joints])
    assert energy_term(flight, _result(), cfg) == pytest.approx(-4.0 * 30.0)
    # 20° peak to peak on the right wing's θ from 5 s: 10° short
    flight["qpos"][:, 9] = np.radians(10.0) * np.cos(2 * np.pi * t / 0.4)
    assert energy_term(flight, _result(), cfg) == pytest.approx(-4.0 * 10.0)
    # a sweep (ψ) is not a flapping stroke, and a larger θ stroke before
    # `settle` does not count; 40° of θ after it is enough
    flight["qpos"][:, 8] = flight["qpos"][:, 10] = np.radians(30.0) * np.cos(2 * np.pi * t / 0.4)
    flight["qpos"][:40, 7] = np.radians(30.0) * np.cos(2 * np.pi * t[:40] / 0.4)
    assert energy_term(flight, _result(), cfg) == pytest.approx(-4.0 * 10.0)
    flight["qpos"][:, 7] = np.radians(20.0) * np.cos(2 * np.pi * t / 0.4)
    assert energy_term(flight, _result(), cfg) == pytest.approx(0.0, abs=1e-9)
    cfg.apply_overrides(["stage1.min_stroke=0"])
    flight["qpos"][:, 7:] = 0.0
    assert energy_term(flight, _result(), cfg) == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ConfigError, match="stage1.min_stroke"):
        Config().apply_overrides(["stage1.min_stroke=30"])
    with pytest.raises(ConfigError, match="stage1.min_strouhal"):
        Config().apply_overrides(["stage1.min_strouhal=0.2"])


def test_root_columns_are_the_wing_root_joints_of_every_creature():
    from patagia.sim.develop import develop
    from patagia.sim.metrics import FLAP_JOINTS, ROOT_JOINTS, root_columns

    rng = np.random.default_rng(5)
    for _ in range(6):
        c = develop(random_genome(rng), Config())
        m = c.model
        qadr = m.jnt_qposadr[m.actuator_trnid[:, 0]]
        names = list(c.joint_names)
        assert root_columns(m.nq) == [int(qadr[names.index(j)]) for j in ROOT_JOINTS]
        assert root_columns(m.nq, FLAP_JOINTS) == [int(qadr[names.index(j)])
                                                   for j in ("L0_theta", "R0_theta")]


def test_a_blow_up_loses_all_energy_height_under_the_energy_term():
    """A blow-up speeds up before it is caught, and a flight MuJoCo stops with an
    error has eq. 11 = 0: neither may look like energy held. Scored from their
    recordings they did, and an energy run bred blowing-up creatures."""
    from patagia.sim.develop import develop
    from patagia.sim.flight import fly_one
    from patagia.stages.stage1 import score

    cfg = Config()
    cfg.apply_overrides(["stage1.energy=true"])
    all_lost = cfg.stage1.energy_weight * -(cfg.sim.altitude + cfg.sim.speed ** 2 / (2 * 9.81))
    assert energy_term(None, _result(), cfg) == pytest.approx(all_lost)
    # a glide that runs away to 300 m/s in its last second before it is caught
    v = np.concatenate([np.full(581, 40.0), np.linspace(40.0, 300.0, 20)])
    runaway = _flight(1000.0 - 5.0 * np.arange(601) * 0.05, v)
    r = _result()
    r.end_reason, r.recording = "blowup", runaway
    assert energy_term(runaway, r, cfg) > 0  # what its recording alone would score
    assert score(r, cfg)["fitness"] == pytest.approx(r.fitness + all_lost)
    # real blow-ups: air a thousand times too dense, joints without armature
    cfg.apply_overrides(["aero.rho=1000", "servo.armature=0"])
    rng = np.random.default_rng(0)
    for _ in range(2):
        r = fly_one(develop(random_genome(rng, cfg.genome), cfg), cfg, steps=50).result
        rec = score(r, cfg)
        assert r.end_reason == rec["end_reason"] == "blowup"
        assert rec["fitness"] == pytest.approx(rec["eq11"] + all_lost)
    failed = Result(fitness=0.0, time_aloft=0.0, end_reason="blowup", distance_forward=0.0,
                    mean_speed=0.0, mean_sink_rate=0.0, mean_power_per_kg=0.0,
                    final_position=[0, 0, 0], steps=0, error="mj_step: unstable")
    assert score(failed, cfg)["fitness"] == pytest.approx(all_lost)


def test_evolve_with_the_energy_term_ranks_by_it(tmp_path):
    cfg = tiny_config(["ga.generations=1", "stage1.energy=true", "stage1.settle=1.0"])
    evolve(cfg, tmp_path / "run", seed=2, workers=2)
    ckpt = json.loads((tmp_path / "run/checkpoint.json").read_text())
    deltas = [r["fitness"] - r["eq11"] for r in ckpt["records"]]
    assert all(d < 0 for d in deltas)  # every random creature loses energy height
    assert cfg.stage1.energy and not Config().stage1.energy  # off by default
