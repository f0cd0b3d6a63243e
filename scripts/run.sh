#!/usr/bin/env bash
# Set up .venv with patagia and what the demo uses (the demo extra: video and
# plots, and viser for the `patagia view` line it prints; no Ray, no CMA-ES),
# then run the main job on built-in defaults: `patagia demo` (small stage 1,
# small stage 2, videos, strip, plots). As root with apt-get it first installs
# the offscreen OpenGL its videos need.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
build_tools
debian_packages "for the demo's videos" \
  "the demo stops at its first video unless offscreen OpenGL works" "${GL_PACKAGES[@]}"
make_venv "demo"
.venv/bin/patagia demo --out demo --overwrite "$@"
