"""Issue 21's front door: every hostile input or unwritable output ends in one
line on stderr and exit 2 (a broken pipe: quietly), a bug in one line and exit
1, never in a traceback, an overflow, a recursion or a hang. In-process through
`cli.main` where nothing can hang or signal; a subprocess where the process's
own stdout is the point."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from patagia import files
from patagia.cli.main import main
from patagia.errors import InputError
from patagia.model.brain import Brain, Layout
from patagia.model.config import Config, ConfigError
from patagia.model.genome import Genome

ROOT = Path(__file__).parent.parent
GLIDER = ROOT / "examples" / "glider.json"
TIMEOUT = 60


@pytest.fixture
def work(tmp_path: Path, monkeypatch) -> Path:
    (tmp_path / "g.json").write_text(GLIDER.read_text())
    monkeypatch.chdir(tmp_path)
    return tmp_path


def refused(capsys, *args: str, needle: str = "", code: int = 2) -> str:
    """Run `patagia ARGS` in-process; its one stderr line (exit `code`)."""
    got = main(list(args))
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert got == code, (got, err[-2000:])
    assert len(lines) == 1 and lines[0].startswith("patagia: "), err[-2000:]
    assert needle in lines[0], lines[0]
    return lines[0]


def patagia(*args: str, cwd: Path, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "patagia.cli", *args], cwd=cwd, text=True,
                          timeout=TIMEOUT, **({"capture_output": True} | kw))


def _brain(work: Path) -> Path:
    g = Genome.load(GLIDER)
    layout = Layout.for_genome(g, 1.0)
    p = work / "b.json"
    Brain(g, layout, np.zeros(layout.n_weights)).save(p)
    return p


TINY = ["--quiet", "--set", "ga.population=4", "--set", "ga.generations=1",
        "--set", "fitness.steps=10"]


# ------------------------------------------------------- config values
@pytest.mark.parametrize("item, needle", [
    ("genome.density=0", "genome.density"), ("genome.density=-5", "genome.density"),
    ("genome.wing_radius=0", "genome.wing_radius"),
    ("genome.body_radius=[-0.5,-0.1]", "genome.body_radius"),
    ("genome.segments=[1000,1000]", "genome.segments"), ("genome.cycle=[0,0]", "genome.cycle"),
    ("genome.tail_radius=[0,0]", "genome.tail_radius"), ("sim.control_dt=1e-4", "sim.control_dt"),
    ("aero.rho=1e300", "aero.rho"), ("aero.cl_slope=1e300", "aero.cl_slope"),
    ("fitness.ka=" + "9" * 400, "fitness.ka"), ("stage2.k1=1e400", "stage2.k1"),
    ("sim.substep=1e-5", "substeps"),
])
def test_a_config_value_that_cannot_fly_is_refused(capsys, work: Path, item: str, needle: str):
    refused(capsys, "simulate", "g.json", "--set", item, needle=needle)


def test_every_number_in_the_config_has_a_range():
    import dataclasses

    cfg = Config()
    for sec in dataclasses.fields(cfg):
        for f in dataclasses.fields(getattr(cfg, sec.name)):
            value = getattr(getattr(cfg, sec.name), f.name)
            if isinstance(value, int | float | tuple) and not isinstance(value, bool):
                lo, hi = f.metadata["range"]
                items = value if isinstance(value, tuple) else (value,)
                assert all(lo <= v <= hi for v in items), (sec.name, f.name)


def test_every_shipped_example_is_valid_under_the_ranges():
    for p in (ROOT / "examples").glob("*.json"):
        if "brain" in p.name:
            Brain.load(p)
        else:
            Genome.load(p, Config().genome)
    for p in (ROOT / "examples").glob("*.toml"):
        Config.load(p)


def test_energy_without_gravity_is_refused(capsys, work: Path):
    refused(capsys, "evolve", "--out", "r", *TINY, "--set", "sim.gravity=0",
            "--set", "stage1.energy=true", needle="sim.gravity")
    assert not (work / "r").exists()


@pytest.mark.parametrize("item", ["genome.segments=[1000,1000]", "genome.density=0"])
def test_evolve_refuses_a_config_that_cannot_develop_before_it_starts(capsys, work: Path,
                                                                      item: str):
    refused(capsys, "evolve", "--out", "r", *TINY, "--set", item)
    assert not (work / "r").exists()


@pytest.mark.parametrize("item", ["sim.speed=30\n[ga]\ngenerations=9",
                                  "sim.speed=30\nx=1", "sim.speed=30\r\nx=1"])
def test_a_set_value_with_a_line_break_is_refused(capsys, work: Path, item: str):
    refused(capsys, "simulate", "g.json", "--set", item, needle="line")


# ---------------------------------------------------------- JSON limits
BIG_INT = "1" * 401
BIG_NUMBER = "1." + "1" * 5001
NESTED = "[" * 100000


@pytest.mark.parametrize("kind", ["genome", "path", "brain"])
@pytest.mark.parametrize("payload", ["int", "number", "nested", "overflow"])
def test_json_limits_in_every_loader(capsys, work: Path, kind: str, payload: str):
    text = {"int": BIG_INT, "number": BIG_NUMBER, "nested": NESTED, "overflow": "1e400"}[payload]
    if kind == "genome":
        body = GLIDER.read_text().replace('"radius": ', f'"radius": {text}, "x": ', 1)
        args = ["simulate", "bad.json"]
    elif kind == "path":
        body = ('{"format": "patagia.path", "version": 1, "name": "p",'
                f' "waypoints": [[0, 0, 0], [{text}, 0, 0]]}}')
        args = ["train", "--creature", "g.json", "--path", "bad.json", "--out", "t", "--quiet"]
    else:
        b = json.loads(_brain(work).read_text())
        b["weights"][0] = "@@"
        body = json.dumps(b).replace('"@@"', text)
        args = ["simulate", "g.json", "--brain", "bad.json", "--path", "left"]
    (work / "bad.json").write_text(body if payload != "nested" else text)
    line = refused(capsys, *args, needle="bad.json")
    assert {"int": "digits", "number": "characters", "nested": "levels",
            "overflow": "float range"}[payload] in line


@pytest.mark.parametrize("text, needle", [
    ("[sim]\nspeed = " + "1" * 5000, "digits"), ("[sim]\nspeed = 1e400", "float range"),
    ("[sim]\nspeed = " + "[" * 100000, "levels"), ("[sim\n", "not valid TOML"),
])
def test_toml_limits_in_the_config_loader(capsys, work: Path, text: str, needle: str):
    (work / "c.toml").write_text(text)
    assert needle in refused(capsys, "simulate", "g.json", "--config", "c.toml",
                             needle="c.toml")


def test_a_file_over_the_size_limit_is_refused(tmp_path: Path):
    p = tmp_path / "big.json"
    p.write_text("[" + "0," * 100 + "0]")
    assert files.read_json(p, "genome", InputError) == [0] * 101
    with pytest.raises(InputError, match=r"genome .*big.json is over the"):
        files.read_json(p, "genome", InputError, max_bytes=100)
    with pytest.raises(InputError, match="is a folder"):
        files.read_json(tmp_path, "genome", InputError)


def test_the_readers_keep_what_patagia_writes():
    text = json.dumps({"a": [1.5, -2, float("inf"), "[[[{"], "s": 2**128, "x": 1e-300})
    assert files.parse_json(text, "x", InputError) == json.loads(text)
    assert files.nesting_depth('{"a": [[1], "]]]]"], "b": {}}') == 3


def test_a_checkpoint_past_the_limits_is_one_line(tmp_path: Path):
    from patagia.runs import RunDirError, load_checkpoint

    (tmp_path / "checkpoint.json").write_text(NESTED)
    with pytest.raises(RunDirError, match="levels"):
        load_checkpoint(tmp_path / "checkpoint.json", "stage1")


# ------------------------------------------------------------ CLI numbers
@pytest.mark.parametrize("args, needle", [
    (["genome", "random", "--seed", "-1"], "--seed"),
    (["genome", "random", "--segments", "1000"], "--segments"),
    (["evolve", "--out", "r", "--seed", "-1"], "--seed"),
    (["train", "--creature", "g.json", "--path", "left", "--out", "t", "--seed", "-1"],
     "--seed"),
    (["simulate", "g.json", "--seconds", "inf"], "--seconds"),
    (["simulate", "g.json", "--seconds", "nan"], "--seconds"),
    (["simulate", "g.json", "--seconds", "1e12"], "--seconds"),
    (["simulate", "g.json", "--seconds", "0"], "--seconds"),
    (["simulate", "g.json", "--seconds", "1e5", "--set", "sim.control_dt=1e-4",
      "--set", "sim.substep=1e-5"], "--seconds"),
    (["plot", "g.json", "--seconds", "1e5", "--set", "sim.control_dt=1e-4",
      "--set", "sim.substep=1e-5"], "--seconds"),
    (["train", "--creature", "g.json", "--paths", "random:99999999999", "--out", "t"],
     "--paths"),
    (["render", "g.json", "-o", "x.png", "--frame", "-1"], "--frame"),
    (["render", "g.json", "-o", "x.png", "--width", "0"], "--width"),
    (["render", "g.json", "-o", "x.mp4", "--fps", "0"], "--fps"),
    (["evolve", "--out", "r", "--workers", "100000"], "--workers"),
    (["train", "--creature", "g.json", "--path", "left", "--out", "t", "--workers", "0"],
     "--workers"),
    (["view", "g.json", "--port", "70000"], "--port"),
])
def test_a_number_out_of_range_is_refused(capsys, work: Path, args: list[str], needle: str):
    refused(capsys, *args, needle=needle)
    assert not (work / "r").exists() and not (work / "t").exists()


# --------------------------------------------------------------- outputs
@pytest.mark.parametrize("args, needle", [
    (["export-mjcf", "g.json", "-o", "/dev/full"], "No space left"),
    (["export-mjcf", "g.json", "-o", "nodir/x.xml"], "does not exist"),
    (["export-mjcf", "g.json", "-o", "."], "folder"),
    (["simulate", "g.json", "--seconds", "1", "--record", "nodir/r.csv"], "does not exist"),
])
def test_an_output_that_cannot_be_written_is_one_line(capsys, work: Path, args: list[str],
                                                      needle: str):
    refused(capsys, *args, needle=needle)


def test_an_unwritable_output_is_one_line(capsys, work: Path, monkeypatch):
    real = os.open

    def denied(path, flags, *a, **kw):
        if flags & os.O_CREAT:
            raise PermissionError(13, "Permission denied", str(path))
        return real(path, flags, *a, **kw)

    monkeypatch.setattr(os, "open", denied)
    refused(capsys, "simulate", "g.json", "--seconds", "1", "--record", "r.csv",
            needle="Permission denied")
    refused(capsys, "evolve", "--out", "r", *TINY, needle="Permission denied")


def test_json_to_a_full_disk_is_one_line(tmp_path: Path):
    (tmp_path / "g.json").write_text(GLIDER.read_text())
    with open("/dev/full", "w") as full:
        done = patagia("simulate", "g.json", "--seconds", "1", "--json", cwd=tmp_path,
                       capture_output=False, stdout=full, stderr=subprocess.PIPE)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        "patagia: cannot write to standard output: No space left on device"]


def test_a_broken_pipe_is_quiet(tmp_path: Path):
    """Exit 141 (128 + SIGPIPE, as a shell reports it), nothing on stderr."""
    (tmp_path / "g.json").write_text(GLIDER.read_text())
    for _ in range(3):
        done = subprocess.run(f"{sys.executable} -m patagia.cli simulate g.json --seconds 1 "
                              "2>err.txt | head -c1 >/dev/null; echo ${PIPESTATUS[0]}",
                              shell=True, executable="/bin/bash", cwd=tmp_path,
                              capture_output=True, text=True, timeout=TIMEOUT)
        assert (tmp_path / "err.txt").read_text() == ""
        assert done.stdout.strip() in ("0", "141"), done.stdout


def test_a_broken_pipe_mid_output_is_quiet(capsys, work: Path, monkeypatch):
    cli_main = importlib.import_module("patagia.cli.main")

    def closed(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(cli_main, "cmd_genome_random", closed)
    assert main(["genome", "random"]) == 141
    assert capsys.readouterr().err == ""


# -------------------------------------------------------------- symlinks
@pytest.mark.parametrize("command", ["evolve", "train"])
def test_out_on_a_dangling_symlink_or_a_loop_is_one_line(capsys, work: Path, command: str):
    (work / "dangling").symlink_to(work / "nowhere" / "deeper")
    (work / "loop").symlink_to(work / "loop")
    more = TINY if command == "evolve" else ["--creature", "g.json", "--path", "left"]
    for out in ("dangling", "loop"):
        refused(capsys, command, "--out", out, *more, needle="link")


# ------------------------------------------------------- the last boundary
def test_a_bug_is_one_line_and_exit_1(capsys, work: Path, monkeypatch):
    cli_main = importlib.import_module("patagia.cli.main")

    def bug(args):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(cli_main, "cmd_genome_random", bug)
    monkeypatch.delenv("PATAGIA_DEBUG", raising=False)
    line = refused(capsys, "genome", "random", code=1)
    assert line.startswith("patagia: internal error: ZeroDivisionError: float division")
    monkeypatch.setenv("PATAGIA_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        main(["genome", "random"])


def test_an_input_error_from_the_library_is_one_line(capsys, work: Path, monkeypatch):
    cli_main = importlib.import_module("patagia.cli.main")

    def bad(args):
        raise ConfigError("x = 1: expected\na value")

    monkeypatch.setattr(cli_main, "cmd_genome_random", bad)
    assert refused(capsys, "genome", "random") == "patagia: x = 1: expected a value"


def test_ctrl_c_is_exit_130(capsys, work: Path, monkeypatch):
    cli_main = importlib.import_module("patagia.cli.main")

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_main, "cmd_genome_random", interrupted)
    assert refused(capsys, "genome", "random", code=130) == "patagia: interrupted"


def test_a_resumed_run_whose_meta_seed_is_no_integer_is_one_line(capsys, work: Path):
    assert main(["evolve", "--out", "run", *TINY]) == 0
    meta = json.loads((work / "run" / "meta.json").read_text())
    meta["seed"] = "x"
    (work / "run" / "meta.json").write_text(json.dumps(meta))
    capsys.readouterr()
    refused(capsys, "evolve", "--out", "run", "--resume", "--quiet",
            needle="seed must be an integer")


def test_an_os_error_without_a_file_is_one_line(capsys, work: Path, monkeypatch):
    cli_main = importlib.import_module("patagia.cli.main")

    def unbound(args):
        raise OSError(99, "Cannot assign requested address")

    monkeypatch.setattr(cli_main, "cmd_genome_random", unbound)
    assert refused(capsys, "genome", "random") == "patagia: Cannot assign requested address"
