"""Speed of the C++ episode loop against bare MuJoCo and the Python loop,
thread scaling and batch memory, measured side by side in one run.

    .venv/bin/python benchmarks/bench_core.py [--quick] [--json]

Same figures as `patagia bench`; see benchmarks/RESULTS.md."""

from __future__ import annotations

import argparse
import json
import time

from patagia.bench import run_bench


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="smaller measurements (seconds)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    args = p.parse_args()
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    t = time.perf_counter()
    report = run_bench(quick=args.quick)
    report["date"] = started
    report["bench_wall_s"] = round(time.perf_counter() - t, 1)
    if args.json:
        print(json.dumps(report, indent=1))
        return
    for k, v in report.items():
        print(f"{k:>32}: {v:.4g}" if isinstance(v, float) else f"{k:>32}: {v}")


if __name__ == "__main__":
    main()
