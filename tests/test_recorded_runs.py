"""The examples fly, and small runs evolve, exactly as recorded before the
package was re-laid-out (tests/data, made by the commands below at 98a187b on
the 2-core AMD EPYC): a redesign changes where code lives, not what it computes.
A change meant to alter the physics or the search records these again. The
runs were recorded with the defaults of then, Table 1: `--preset paper` now.
The slow creature's course brain was replaced on 2026-12-18 by the one `patagia
train` makes (examples/README.md); its three flights were recorded then, as were
those of default_seed12 (bred and trained by the plain commands). Everything was
recorded again when the servo law moved to the substep's end (issue 20: servo
power that converges), which changes every flight, and the slow creature's
course brain was trained again under it."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from patagia import cli

ROOT = Path(__file__).parent.parent
DATA = Path(__file__).parent / "data"
EX = ROOT / "examples"
GENOMES = ["glider", "glider_aileron", "energy_seed3", "energy_roll_seed1", "energy_slow_seed1",
           "default_seed12"]

FLIGHTS = {f"{g}.json": [str(EX / f"{g}.json")] for g in GENOMES}
FLIGHTS |= {f"{g}_100s.json": [str(EX / f"{g}.json"), "--seconds", "100"] for g in GENOMES}
# the slow creature's course brain, made by `patagia train` (examples/README.md): it
# carries its config, so it flies as trained with no --set
SLOW_BRAIN = [str(EX / "energy_slow_seed1.json"), "--brain",
              str(EX / "energy_slow_seed1_course_brain.json")]
FLIGHTS |= {"energy_slow_seed1_course_brain.json": [*SLOW_BRAIN, "--path", "course"]}
FLIGHTS |= {f"energy_slow_seed1_course_brain_{p}.json": [*SLOW_BRAIN, "--path", p, "--seconds",
                                                       "60"]
            for p in ("left", "zigzag")}
FLIGHTS |= {"default_seed12_course_brain.json": [
    str(EX / "default_seed12.json"), "--brain", str(EX / "default_seed12_course_brain.json"),
    "--path", "course"]}


@pytest.mark.parametrize("name", sorted(FLIGHTS))
def test_example_flies_exactly_as_recorded(name, capsys):
    assert cli.main(["simulate", *FLIGHTS[name], "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads((DATA / "flights" / name).read_text())


GLIDER = str(EX / "glider.json")
RUNS = {
    "history_stage2_ga_left_seed3.csv": [
        "train", "--creature", GLIDER, "--path", "left", "--seed", "3", "--preset", "paper",
        "--set", "stage2.population=12", "--set", "stage2.generations=4",
        "--set", "stage2.steps=200"],
    "history_stage2_cmaes_left_seed3.csv": [
        "train", "--creature", GLIDER, "--path", "left", "--seed", "3", "--optimizer", "cmaes",
        "--preset", "paper",
        "--set", "stage2.population=12", "--set", "stage2.generations=4",
        "--set", "stage2.steps=200"],
    "history_stage2_random2_distance_seed5.csv": [
        "train", "--creature", GLIDER, "--paths", "random:2", "--seed", "5", "--preset", "paper",
        "--set", "stage2.population=8", "--set", "stage2.generations=3",
        "--set", "stage2.steps=200", "--set", "stage2.objective=distance"],
    "history_stage1_seed4.csv": [
        "evolve", "--seed", "4", "--preset", "paper", "--set", "ga.population=12",
        "--set", "ga.generations=3",
        "--set", "fitness.steps=100"],
}


def _without_seconds(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


@pytest.mark.parametrize("name", sorted(RUNS))
def test_small_run_evolves_exactly_as_recorded(name, tmp_path):
    if "cmaes" in name:
        pytest.importorskip("cma")
    out = tmp_path / "run"
    assert cli.main([*RUNS[name], "--out", str(out), "--workers", "2", "--quiet"]) == 0
    assert _without_seconds(out / "history.csv") == _without_seconds(DATA / name)
