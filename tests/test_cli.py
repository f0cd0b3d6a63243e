"""The `patagia` command's core subcommands, as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
    (["simulate", "GOOD", "--set", "fitness.steps=-3"], "fitness.steps"),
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
    # eq. 11 alone (the paper's preset): the default's energy term is not what simulate prints
    run("evolve", "--out", str(run_dir), "--seed", "2", "--workers", "1", "--preset", "paper",
        "--set", "ga.population=6", "--set", "ga.generations=2", "--set", "fitness.steps=40",
        "--set", "sim.substep=0.0025")
    with open(run_dir / "history.csv") as f:
        best = float(list(csv.DictReader(f))[-1]["best"])
    out = json.loads(run("simulate", str(run_dir), "--json").stdout)
    assert out["fitness"] == pytest.approx(best, rel=1e-12)
    assert out["time_aloft"] == pytest.approx(40 * 0.05)


# ------------------------------------------------------- --set: keys in use
ROOT = Path(__file__).parent.parent
GLIDER = str(ROOT / "examples" / "glider.json")
COURSE_BRAIN = str(ROOT / "examples" / "energy_slow_seed1_course_brain.json")
SLOW = str(ROOT / "examples" / "energy_slow_seed1.json")


@pytest.mark.parametrize("args, key, uses", [
    # the measured case: stage 2 reads stage2.population, not ga.population
    (["train", "--creature", GLIDER, "--path", "left", "--out", "OUT",
      "--set", "ga.population=16", "--set", "ga.generations=3"], "ga.population", "stage2.*"),
    (["evolve", "--out", "OUT", "--set", "stage2.population=6"], "stage2.population", "ga.*"),
    (["simulate", GLIDER, "--set", "stage2.steps=100"], "stage2.steps", "fitness.{steps"),
    (["simulate", SLOW, "--brain", COURSE_BRAIN, "--path", "course",
      "--set", "fitness.steps=100"], "fitness.steps", "stage2.*"),
    (["export-mjcf", GLIDER, "--set", "servo.torque_limit=3"], "servo.torque_limit",
     "servo.* (not torque_limit)"),
    (["genome", "random", "--set", "genome.density=500"], "genome.density", "genome.*"),
])
def test_a_set_of_a_key_the_command_does_not_read_is_refused(tmp_path, args, key, uses):
    out = tmp_path / "run"
    p = run(*[str(out) if a == "OUT" else a for a in args], check=False)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and f"does not use {key}" in lines[0] and uses in lines[0], p.stderr
    assert not out.exists()  # refused before any run folder is made


def test_comparing_runs_refuses_a_set_as_it_reads_no_config(tmp_path):
    p = run("plot", str(tmp_path / "a"), str(tmp_path / "b"), "-o", str(tmp_path / "cmp"),
            "--set", "sim.speed=30", check=False)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "reads no config value" in lines[0]


def test_a_key_the_command_reads_still_changes_what_it_does():
    base = json.loads(run("simulate", GLIDER, "--seconds", "2", "--json").stdout)
    slow = json.loads(run("simulate", GLIDER, "--seconds", "2", "--json",
                          "--set", "sim.speed=30").stdout)
    assert slow["mean_speed"] < base["mean_speed"] - 5
    # with a brain a stage2 key is read: the path fitness weights of eq. 12
    brain = ["simulate", SLOW, "--brain", COURSE_BRAIN, "--path", "course", "--seconds", "5",
             "--json"]
    a = json.loads(run(*brain).stdout)
    b = json.loads(run(*brain, "--set", "stage2.k1=5").stdout)
    assert a["path_fitness"] != b["path_fitness"] and a["mean_path_distance"] == \
        b["mean_path_distance"]


def test_a_config_file_may_hold_sections_the_command_does_not_read(tmp_path):
    f = tmp_path / "shared.toml"
    f.write_text("[ga]\npopulation = 16\n[stage2]\npopulation = 16\n")
    out = json.loads(run("simulate", GLIDER, "--seconds", "1", "--config", str(f),
                         "--json").stdout)
    assert out["steps"] == 20


def test_resumes_refuse_a_set_of_a_key_the_stage_does_not_read(tmp_path):
    s1, s2 = tmp_path / "s1", tmp_path / "s2"
    run("evolve", "--out", str(s1), "--quiet", "--set", "ga.population=4",
        "--set", "ga.generations=1", "--set", "fitness.steps=20")
    run("train", "--creature", str(s1), "--path", "left", "--out", str(s2), "--quiet",
        "--workers", "1", "--set", "stage2.population=4", "--set", "stage2.generations=1",
        "--set", "stage2.steps=20")
    for args, key in ((["evolve", "--out", str(s1), "--resume"], "stage2.generations"),
                      (["train", "--out", str(s2), "--resume"], "ga.generations")):
        p = run(*args, "--set", f"{key}=2", check=False)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and f"does not use {key}" in lines[0], \
            p.stderr


def test_every_command_with_set_has_its_keys_in_the_table():
    """A new command taking --set must say which keys it reads (cli/keys.py),
    and the table names only keys the config has."""
    from patagia.cli import keys
    from patagia.model.config import Config

    with_set = {name for name, p in _subcommands() if _set_action(p) is not None}
    assert with_set == set(keys.USES)
    cfg = Config().to_dict()
    for command, (plain, brain) in keys.USES.items():
        for key in plain | (brain or frozenset()):
            section, _, name = key.partition(".")
            assert name in cfg.get(section, {}), f"{command}: no config key {key}"


def test_a_flight_without_a_brain_reads_no_stage2_key(cfg):
    """What the table says of simulate/render/plot/view without --brain:
    episode_settings passes stage2 keys and genome.tail_twist to every flight,
    but the C++ episode reads them only with a brain on a path."""
    from patagia.model.genome import Genome
    from patagia.sim.develop import develop
    from patagia.sim.flight import fly_one

    genome = Genome.load(GLIDER, cfg.genome)
    base = fly_one(develop(genome, cfg), cfg, 60).result.metrics()
    for key, value in (("stage2.k1", 9.0), ("stage2.penalty_heading", 1.0),
                       ("stage2.reach_distance", 1.0), ("stage2.position_scale", 1.0),
                       ("stage2.gyro", "gravity"), ("stage2.end_at_path_end", False),
                       ("genome.tail_twist", [-0.1, 0.1]), ("fitness.cull_fraction", 0.01)):
        cfg.set(key, value)
    assert fly_one(develop(genome, cfg), cfg, 60).result.metrics() == base


@pytest.mark.parametrize("items", [
    ["ga.elite=0.5"], ["ga.tournament=0.5"], ["ga.copy=0.2", "ga.random=0.2"],
    ["ga.population=3"], ["ga.generations=7"], ["ga.mutation_rate=0.9"],
    ["ga.mutation_scale=2.0"], ["ga.crossover_points=[2, 3]"],
    ["stage2.elite=0.5"], ["stage2.tournament=0.5"], ["stage2.copy=0.2", "stage2.random=0.2"],
])
def test_train_breeds_with_its_own_keys_and_reads_no_ga_key(tmp_path, items):
    """Stage 2 breeds with [stage2]'s fractions and reads nothing of ga: a key
    the table gives train changes the next population, a ga key changes nothing."""
    from patagia.cli import keys
    from patagia.model.config import Config
    from patagia.model.genome import Genome
    from patagia.runs import RunDir
    from patagia.stages.stage2 import train

    def next_population(extra: list[str]) -> list:
        cfg = Config()
        cfg.apply_overrides(["stage2.population=8", "stage2.generations=1",
                             "stage2.steps=20", *extra])
        out = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        train(cfg, Genome.load(GLIDER, cfg.genome), "left", str(out), progress=False)
        return RunDir.open(out, "stage2").read_checkpoint("stage2")[0]["optimizer"]["population"]

    read = {item.partition("=")[0] in keys.uses("train") for item in items}
    assert len(read) == 1
    assert (next_population(items) != next_population([])) == read.pop()


# ------------------------------------------------- help and docs examples
def _subcommands():
    """(name, parser) of every subcommand ('genome random' for a nested one)."""
    import argparse

    from patagia.cli.main import build_parser

    def walk(parser, prefix):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield from walk(sub, f"{prefix} {name}".strip())
                return
        yield prefix, parser

    return list(walk(build_parser(), ""))


def _set_action(parser):
    return next((a for a in parser._actions if "--set" in a.option_strings), None)


def _check_command(argv: list[str], where: str) -> None:
    """`argv` (after `patagia`) parses and its --set keys are read by its command."""
    from patagia.cli.keys import refuse_unused
    from patagia.cli.main import build_parser
    from patagia.errors import UsageError

    try:
        args = build_parser().parse_args(argv)
    except SystemExit:
        pytest.fail(f"{where}: `patagia {' '.join(argv)}` does not parse")
    if hasattr(args, "set"):
        try:
            refuse_unused(args, brain=bool(getattr(args, "brain", None)))
        except UsageError as e:
            pytest.fail(f"{where}: `patagia {' '.join(argv)}`: {e}")


def _patagia_argv(line: str) -> list[str] | None:
    """The arguments of a shell line that runs `patagia` (up to a redirection
    or pipe; comments dropped), None for any other line."""
    import shlex

    lex = shlex.shlex(line, posix=True, punctuation_chars=True)
    lex.whitespace_split = True
    tokens = list(lex)
    if tokens[:1] == ["$"]:
        tokens = tokens[1:]
    if not tokens or not (tokens[0] == "patagia" or tokens[0].endswith("/patagia")):
        return None
    argv = []
    for t in tokens[1:]:
        if t in (">", ">>", "<", "|", "||", "&&", ";", "&"):
            break
        argv.append(t)
    return argv


def test_every_help_example_parses_and_sets_keys_its_command_reads():
    import shlex

    from patagia.cli import keys

    seen = 0
    for name, parser in _subcommands():
        action = _set_action(parser)
        if action is not None:  # the --set help's own example
            item = shlex.split(action.help.split("e.g. --set ", 1)[1])[0]
            assert item.partition("=")[0] in keys.uses(name), f"patagia {name} --help: {item}"
        for line in (parser.epilog or "").splitlines()[1:]:
            argv = _patagia_argv(line)
            assert argv is not None and " ".join(argv[:len(name.split())]) == name, line
            _check_command(argv, f"patagia {name} --help")
            seen += 1
    assert seen >= 15


def _doc_commands(path: Path) -> list[str]:
    """The shell lines of a markdown file's code (indented or fenced blocks),
    continuation lines joined and VAR="..." assignments substituted."""
    import re

    lines, fenced, joined = [], False, ""
    for raw in path.read_text().splitlines():
        if raw.strip().startswith("```"):
            fenced = not fenced
            continue
        if not (fenced or raw.startswith("    ")):
            joined = ""
            continue
        joined += raw.strip()
        if joined.endswith("\\"):
            joined = joined[:-1] + " "
            continue
        lines.append(joined)
        joined = ""
    variables: dict[str, str] = {}
    out = []
    for line in lines:
        m = re.fullmatch(r'(\w+)="([^"]*)"', line)
        if m:
            variables[m[1]] = m[2]
            continue
        out.append(re.sub(r"\$(\w+)", lambda v: variables.get(v[1], v[0]), line))
    return out


DOCS = [ROOT / "README.md", ROOT / "examples" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_documented_command_parses_and_sets_keys_its_command_reads(doc):
    commands = [argv for line in _doc_commands(doc) if (argv := _patagia_argv(line))]
    for argv in commands:
        _check_command(argv, str(doc.relative_to(ROOT)))
    if doc == ROOT / "README.md":
        assert len(commands) >= 15
