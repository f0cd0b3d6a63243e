"""The one progress output of both stage drivers (stages/progress.py): off a
terminal, one line per finished generation on stderr, counted in flights;
nothing when disabled."""

from __future__ import annotations

import re

import numpy as np

from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.stages.progress import Progress

LINE = re.compile(r"^(stage [12]) gen (\d+)/(\d+) (.*) (\d+\.\d) s ([\d.]+|-) flights/s$")


def test_one_line_per_generation_off_a_terminal(capsys):
    with Progress("stage 2", generations=3, total=30, enabled=True) as bar:
        for g in range(2):
            bar.advance(10, g)
            bar.generation_done(g, f"best {g}", seconds=1.25)
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 2
    for g, line in enumerate(lines):
        m = LINE.match(line)
        assert m, line
        assert m.group(1, 2, 3, 4, 5) == ("stage 2", str(g), "2", f"best {g}", "1.2")
        assert float(m.group(6)) > 0


def test_nothing_when_disabled(capsys):
    with Progress("stage 1", generations=2, total=4, enabled=False) as bar:
        bar.advance(4, 0)
        bar.generation_done(0, "best 1", seconds=0.5)
    assert capsys.readouterr() == ("", "")


def test_both_stages_report_through_it(tmp_path, capsys):
    from patagia.stages.stage1 import evolve
    from patagia.stages.stage2 import train

    cfg = Config()
    for key, value in (("ga.population", 4), ("ga.generations", 2), ("fitness.steps", 20),
                       ("stage2.population", 4), ("stage2.generations", 2),
                       ("stage2.steps", 20), ("stage2.hidden_ratio", 0.2)):
        cfg.set(key, value)
    evolve(cfg, tmp_path / "s1", seed=1, progress=True)
    genome = random_genome(np.random.default_rng(1), cfg.genome)
    train(cfg, genome, "straight", str(tmp_path / "s2"), seed=1, progress=True)
    lines = capsys.readouterr().err.splitlines()
    stages = [LINE.match(line).group(1, 2) for line in lines]
    assert stages == [("stage 1", "0"), ("stage 1", "1"), ("stage 2", "0"), ("stage 2", "1")]
    assert "aloft" in lines[0] and "survivors" in lines[2]
