#!/usr/bin/env bash
# Set up a virtual environment with patagia and its test extras, then run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q -e ".[all,test]"
.venv/bin/python -m pytest -q "$@"
