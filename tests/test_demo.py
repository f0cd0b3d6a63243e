"""`patagia demo` runs end to end on a tiny budget and leaves every product."""

from __future__ import annotations

import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest


@pytest.mark.gl  # its video, strip and plots
def test_demo_runs_end_to_end_with_a_tiny_budget(tmp_path):
    out = tmp_path / "demo"
    p = subprocess.run([sys.executable, "-m", "patagia.cli", "demo", "--out", str(out),
                        "--quick"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "patagia view" in p.stdout
    for f in ("stage1/best.json", "stage1/history.csv", "stage1/trim.json",
              "media/flight.mp4", "media/strip.png", "media/plots/fitness.png",
              "media/plots/coefficients.png", "media/path.mp4", "media/path_strip.png",
              "media/path_plots/flight.png"):
        assert (out / f).stat().st_size > 0, f
    # its tiny budget breeds no path follower, and it says so before showing the shipped one
    assert "bred no glider" in p.stdout or "not yet a path follower" in p.stdout
    assert "examples/default_seed12_course_brain.json" in p.stdout
    strip = iio.imread(out / "media" / "strip.png")
    assert strip.ndim == 3 and np.std(strip) > 5  # a picture, not a blank
    # a second demo into the same folder is refused, nothing overwritten
    before = (out / "stage1" / "history.csv").read_bytes()
    q = subprocess.run([sys.executable, "-m", "patagia.cli", "demo", "--out", str(out),
                        "--quick"], capture_output=True, text=True, timeout=60)
    assert q.returncode == 2 and len(q.stderr.strip().splitlines()) == 1
    assert (out / "stage1" / "history.csv").read_bytes() == before
