"""The `patagia` command's core subcommands, as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from patagia.sim.recording import load_recording


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run([sys.executable, "-m", "patagia.cli", *args], capture_output=True,
                       text=True, timeout=300)
    if check and p.returncode != 0:
        raise AssertionError(f"patagia {' '.join(args)} failed ({p.returncode}): {p.stderr}")
    return p


@pytest.fixture(scope="module")
def genome_file(tmp_path_factory):
    f = tmp_path_factory.mktemp("g") / "g.json"
    f.write_text(run("genome", "random", "--seed", "7", "--segments", "5").stdout)
    return f


def test_genome_random_is_seeded_and_valid_json():
    a = run("genome", "random", "--seed", "3").stdout
    b = run("genome", "random", "--seed", "3").stdout
    c = run("genome", "random", "--seed", "4").stdout
    assert a == b != c
    assert len(json.loads(run("genome", "random", "--segments", "10").stdout)["segments"]) == 10


def test_simulate_json_has_the_documented_metrics(genome_file):
    out = json.loads(run("simulate", str(genome_file), "--seconds", "3", "--json").stdout)
    for key in ("time_aloft", "end_reason", "fitness", "distance_forward", "mean_speed",
                "mean_sink_rate", "mean_power_per_kg", "final_position"):
        assert key in out
    assert out["end_reason"] in ("ground", "blowup", "timeout")
    assert out["time_aloft"] == pytest.approx(3.0)
    x, y, z = out["final_position"]
    assert 0 < x < 3 * 80 and z < 1000  # flew forward from (0, 0, 1000) and sank


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_record_writes_the_trajectory(genome_file, tmp_path, suffix):
    f = tmp_path / f"rec{suffix}"
    run("simulate", str(genome_file), "--seconds", "2", "--record", str(f))
    cols, data = load_recording(f)
    assert cols[:4] == ["time", "x", "y", "z"] and "L0_theta" in cols and "R4_psi_target" in cols
    assert data.shape == (41, len(cols))  # row 0 is the start, then one per 0.05 s step
    assert data[0, 3] == pytest.approx(1000.0)
    np.testing.assert_allclose(data[:, 0], np.arange(41) * 0.05, atol=1e-9)


def test_export_mjcf_loads_in_mujoco(genome_file, tmp_path):
    out = tmp_path / "c.xml"
    run("export-mjcf", str(genome_file), "-o", str(out))
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nu == 20


@pytest.mark.parametrize("args, needle", [
    (["simulate", "/no/such/file.json"], "no such genome file"),
    (["simulate", "BROKEN"], "not valid JSON"),
    (["simulate", "RANGE"], "body.radius"),
    (["simulate", "GOOD", "--set", "ga.population=-3"], "ga.population"),
    (["simulate", "GOOD", "--set", "nosuch.key=1"], "unknown config key"),
    (["simulate", "GOOD", "--seconds", "-1"], "--seconds"),
    (["simulate", "GOOD", "--record", "x.txt"], "--record"),
    (["genome", "random", "--segments", "11"], "--segments"),
    (["export-mjcf", "BROKEN"], "not valid JSON"),
])
def test_bad_input_is_one_line_and_exit_code_2(genome_file, tmp_path, args, needle):
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "patagia.genome", ')
    bad_range = tmp_path / "range.json"
    d = json.loads(genome_file.read_text())
    d["body"]["radius"] = 5.0
    bad_range.write_text(json.dumps(d))
    subst = {"BROKEN": str(broken), "RANGE": str(bad_range), "GOOD": str(genome_file)}
    p = run(*[subst.get(a, a) for a in args], check=False)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr


def test_simulate_a_run_folder_flies_its_best_with_the_runs_own_config(tmp_path):
    """A run evolved with other physics settings is flown with them, so its
    best creature scores what the run recorded."""
    import csv

    run_dir = tmp_path / "run"
    run("evolve", "--out", str(run_dir), "--seed", "2", "--workers", "1",
        "--set", "ga.population=6", "--set", "ga.generations=2", "--set", "fitness.steps=40",
        "--set", "sim.substep=0.0025")
    with open(run_dir / "history.csv") as f:
        best = float(list(csv.DictReader(f))[-1]["best"])
    out = json.loads(run("simulate", str(run_dir), "--json").stdout)
    assert out["fitness"] == pytest.approx(best, rel=1e-12)
    assert out["time_aloft"] == pytest.approx(40 * 0.05)
