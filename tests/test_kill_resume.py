"""A `patagia evolve` killed (SIGKILL) at random moments and resumed each time
ends with the same history and best genome as the run that was never killed."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

GENERATIONS = 8
PATAGIA = [sys.executable, "-m", "patagia.cli"]
RUN = ["--seed", "3", "--set", "ga.population=8", "--set", f"ga.generations={GENERATIONS}",
       "--set", "fitness.steps=100", "--quiet"]
TIMING = ("seconds",)


def _evolve(out: Path, *flags: str) -> subprocess.Popen:
    # a resumed run takes everything from its folder's config.toml and meta.json
    run = ["--quiet"] if "--resume" in flags else RUN
    return subprocess.Popen([*PATAGIA, "evolve", "--out", str(out), *flags, *run],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows(out: Path) -> int:
    try:
        return len((out / "history.csv").read_text().splitlines()) - 1
    except OSError:
        return 0


def _history(out: Path) -> list[dict[str, str]]:
    with open(out / "history.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(f)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("uninterrupted") / "run"
    p = _evolve(out)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    return out


def test_cli_module_entry_point_runs_evolve(reference: Path) -> None:
    out = reference
    assert len(_history(out)) == GENERATIONS
    assert (out / "best.json").is_file()


@pytest.mark.slow
def test_evolve_killed_at_random_moments_resumes_to_the_uninterrupted_result(
        reference: Path, tmp_path: Path) -> None:
    ref = reference
    out = tmp_path / "run"
    rng = np.random.default_rng(5)

    def start() -> tuple[subprocess.Popen, int | None]:
        if (out / "checkpoint.json").exists() or (out / "checkpoint.prev.json").exists():
            return _evolve(out, "--resume"), _rows(out)
        # killed before the first checkpoint: nothing to resume, start again
        return (_evolve(out, "--overwrite") if out.exists() else _evolve(out)), None

    # each kill comes a random moment after some generation has finished (or at
    # once, in start-up); at least one generation is always left to do
    plan = sorted(int(x) for x in rng.integers(0, GENERATIONS - 1, size=5))
    kills, resumed_from = 0, []
    for target in plan:
        p, done = start()
        if done is not None:
            resumed_from.append(done)
        while p.poll() is None and _rows(out) < target:
            time.sleep(0.01)
        time.sleep(float(rng.uniform(0.0, 0.3)))
        if p.poll() is not None:  # finished first: the plan was too slow for this machine
            assert p.wait() == 0, p.communicate()[1]
            break
        os.kill(p.pid, signal.SIGKILL)
        p.communicate()
        kills += 1
    else:
        p, done = start()
        if done is not None:
            resumed_from.append(done)
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    print(f"{kills} kills (plan {plan}); resumed with {resumed_from} generations done")
    assert kills >= 3, "the run ended before it could be killed often enough"
    assert resumed_from and max(resumed_from) >= 1, "no resume from a finished generation"
    assert _history(out) == _history(ref)
    assert (out / "best.json").read_text() == (ref / "best.json").read_text()
    assert (out / "best.xml").read_text() == (ref / "best.xml").read_text()
    for k in range(GENERATIONS):
        g = f"generations/gen_{k:04d}.json"
        assert (out / g).read_text() == (ref / g).read_text()
    assert not list(out.glob("*.tmp")), "a temporary file was left behind"
