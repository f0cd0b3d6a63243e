#!/usr/bin/env bash
# Set up .venv with patagia and its test extras, then run every test. As root
# with apt-get (a fresh Debian machine, CI) it first installs what rendering
# and the viewer's browser test need; elsewhere the tests that lack them skip,
# each saying why (listed at the end by pytest -rs).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
build_tools
debian_packages "for offscreen rendering and the viewer's browser test" \
  "the tests that need them skip, saying why" "${GL_PACKAGES[@]}" chromium
make_venv "all,test"
.venv/bin/python -m pytest -q -rs "$@"
