#!/usr/bin/env bash
# Set up a virtual environment with patagia, then run the main job on built-in
# defaults: `patagia demo` (small stage 1, small stage 2, video, strip, plots).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q -e ".[all]"
.venv/bin/patagia demo --out demo --overwrite "$@"
