"""A throwaway Ray cluster on this machine, for the tests and benchmarks/bench_ray.py
(test support: not part of the shipped package)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from patagia.sim.ray_backend import RayError, require_ray


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        kids.setdefault(ppid, []).append(int(d))
    return kids


def _proc_text(pid: int, what: str) -> str:
    try:
        with open(f"/proc/{pid}/{what}", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


@dataclass
class LocalCluster:
    """A Ray cluster of `nodes` nodes on this machine, for tests and benchmarks.

    Its sockets, logs and auth token live under `root` (keep it short: Unix
    socket paths are limited to 107 bytes). Every process it starts carries
    PATAGIA_RAY_CLUSTER=`root` in its environment, which is how `stop` finds
    exactly these processes (and their children) to end by pid: `ray stop`
    would end every Ray process on the machine, other people's too."""

    root: Path
    port: int
    env: dict[str, str]
    nodes: int = 0

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    @property
    def driver_env(self) -> dict[str, str]:
        """What a driver process needs to join (the token; no cluster marker)."""
        return {k: v for k, v in self.env.items() if k != "PATAGIA_RAY_CLUSTER"}

    @classmethod
    def start(cls, nodes: int = 2, cpus_per_node: int = 1,
              root: str | Path | None = None, timeout: float = 120.0) -> LocalCluster:
        import secrets
        import shutil
        import subprocess
        import sys
        import tempfile

        require_ray()
        base = Path(root) if root else Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
        base.mkdir(parents=True, exist_ok=True)
        token = base / "token"
        token.write_text(secrets.token_hex(32) + "\n")
        token.chmod(0o600)
        env = {**os.environ, "RAY_TMPDIR": str(base), "RAY_AUTH_TOKEN_PATH": str(token),
               "PATAGIA_RAY_CLUSTER": str(base)}
        ray_cli = shutil.which("ray", path=os.path.dirname(sys.executable)) or "ray"
        cluster = cls(root=base, port=_free_port(), env=env)
        try:
            for k in range(nodes):
                # nodes on one machine need ports of their own
                common = [f"--num-cpus={cpus_per_node}", f"--temp-dir={base / 'ray'}",
                          "--disable-usage-stats", f"--dashboard-agent-listen-port={_free_port()}",
                          f"--metrics-export-port={_free_port()}"]
                if k == 0:
                    cmd = [ray_cli, "start", "--head", f"--port={cluster.port}",
                           "--node-ip-address=127.0.0.1", "--include-dashboard=false",
                           f"--dashboard-port={_free_port()}",
                           f"--ray-client-server-port={_free_port()}"]
                else:
                    cmd = [ray_cli, "start", f"--address={cluster.address}"]
                done = subprocess.run(cmd + common, env=env, capture_output=True, text=True,
                                      timeout=timeout)
                if done.returncode != 0:
                    tail = " ".join((done.stderr or done.stdout).split()[-30:])
                    raise RayError(f"ray start (node {k}) failed: {tail}")
                cluster.nodes += 1
        except BaseException:
            cluster.stop()
            raise
        return cluster

    def pids(self) -> list[int]:
        """This cluster's processes: those marked with its root, and their children."""
        mark = f"PATAGIA_RAY_CLUSTER={self.root}"
        me = os.getpid()
        roots = [int(d) for d in os.listdir("/proc") if d.isdigit() and int(d) != me
                 and mark in _proc_text(int(d), "environ").split(" ")]
        kids, out, todo = _children(), set(), list(roots)
        while todo:
            p = todo.pop()
            if p in out or p == me:
                continue
            out.add(p)
            todo += kids.get(p, [])
        return sorted(out)

    def worker_pids(self, task: str) -> list[int]:
        """Worker processes running the task function `task` right now (Ray titles
        them `ray::<task>`)."""
        return [p for p in self.pids() if _proc_text(p, "cmdline").startswith(f"ray::{task}")]

    def stop(self) -> None:
        """End every process of this cluster (by pid) and remove its folder."""
        import shutil
        import signal
        import time

        for sig in (signal.SIGTERM, signal.SIGKILL):
            pids = self.pids()
            for p in pids:
                try:
                    os.kill(p, sig)
                except (ProcessLookupError, PermissionError):
                    pass
            deadline = time.monotonic() + 2.0
            while pids and time.monotonic() < deadline:
                pids = [p for p in pids if _alive(p)]
                time.sleep(0.1)
            if not pids:
                break
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> LocalCluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False

