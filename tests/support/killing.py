"""Kill a run part-way (SIGKILL, as a crash or an out-of-memory kill would)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path


def kill_midway(cmd: list[str], out: Path, after: int) -> int:
    """Start a run, kill -9 it once `after` generations are checkpointed; the
    generation reached at the kill."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 90
        while time.time() < deadline:
            try:
                gen = json.loads((out / "checkpoint.json").read_text())["generation"]
            except (OSError, ValueError, KeyError):
                gen = 0
            if gen >= after:
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.01)
        assert proc.poll() is None, "the run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "best.json").exists()
    return json.loads((out / "checkpoint.json").read_text())["generation"]
