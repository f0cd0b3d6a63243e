# Sourced by run.sh and test.sh (not run by itself): what a fresh machine
# lacks. Debian packages are installed with apt-get when running as root (a
# fresh machine, CI); elsewhere one line says what is missing and what that
# costs. Then .venv with patagia and the extras asked for (the C++ core
# builds on install).

# debian_packages WHAT_FOR IF_MISSING PACKAGE...: install the PACKAGEs not
# installed yet; WHAT_FOR names their use, IF_MISSING what happens without them
# (the one line printed where they cannot be installed).
debian_packages() {
  local what=$1 consequence=$2 missing=() p
  shift 2
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "$(basename "$0"): installing ${missing[*]} ($what) with apt-get"
    if ! { DEBIAN_FRONTEND=noninteractive apt-get update -qq &&
           DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
             "${missing[@]}"; } </dev/null >/dev/null; then
      echo "$(basename "$0"): apt-get could not install ${missing[*]}: $consequence"
    fi
  else
    echo "$(basename "$0"): ${missing[*]} not installed; installing needs root and apt-get" \
         "($what): $consequence"
  fi
}

# build_tools: Python's venv, a C++ compiler, CMake and make, where missing.
build_tools() {
  local need=()
  python3 -c "import ensurepip, venv" 2>/dev/null || need+=(python3-venv)
  command -v c++ >/dev/null 2>&1 || need+=(g++)
  command -v cmake >/dev/null 2>&1 || need+=(cmake)
  command -v make >/dev/null 2>&1 || command -v ninja >/dev/null 2>&1 || need+=(make)
  [ ${#need[@]} -eq 0 ] ||
    debian_packages "to build patagia" "the install below fails without them" "${need[@]}"
}

# make_venv EXTRAS: .venv with patagia installed editable with those extras.
make_venv() {
  python3 -m venv .venv
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -e ".[$1]"
}

# offscreen OpenGL for MuJoCo's renderer: EGL, with OSMesa as the fallback
# (videos are encoded by imageio-ffmpeg's own ffmpeg, so no Debian ffmpeg)
GL_PACKAGES=(libegl1 libosmesa6 libgl1 libglx-mesa0 libgles2)
