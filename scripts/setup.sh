#!/usr/bin/env bash
# Idempotent set-up of drone_density_ros on a Debian machine with Python 3.11:
#   1. .venv (Python 3.11) with exactly the pins of scripts/requirements.txt,
#   2. the package (and the vendored tf2_msgs) built by colcon into install/.
# Each stage runs only when its inputs changed (hash stamps in .venv/.stamps), so a
# second run takes about a second. Source scripts/env.sh afterwards to use the result.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PYTHON="${PYTHON:-python3.11}"
VENV="$ROOT/.venv"
STAMPS="$VENV/.stamps"

say() { printf '[setup] %s\n' "$*" >&2; }

# 1. The virtual environment.
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
  command -v "$PYTHON" >/dev/null || { say "error: $PYTHON not found (Python 3.11 is required)"; exit 1; }
  say "creating $VENV with $("$PYTHON" --version)"
  rm -rf "$VENV"
  "$PYTHON" -m venv "$VENV"
fi
mkdir -p "$STAMPS"

# 1b. Debian packages: Chromium for the browser test of the rerun web viewer (test/test_rerun_browser.py).
if [ ! -x /usr/bin/chromium ] && command -v apt-get >/dev/null; then
  say "installing Debian's chromium (headless browser test)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null 2>&1 \
    || { $SUDO apt-get update -qq >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null; } \
    || say "warning: could not install chromium; the browser test will fail"
fi

# 2. The pinned dependencies.
req_hash="$(sha256sum scripts/requirements.txt | cut -c1-32)"
if [ "$(cat "$STAMPS/requirements" 2>/dev/null)" != "$req_hash" ]; then
  say "installing scripts/requirements.txt into .venv (first run: about a minute)"
  "$VENV/bin/python" -m pip install --disable-pip-version-check -q -r scripts/requirements.txt
  # The ROS wheels were built in a manylinux image: their exported CMake targets name
  # that image's Python include folders. Point them at this venv's Python so colcon can
  # build the vendored tf2_msgs interface package against them.
  py_inc="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
  np_inc="$("$VENV/bin/python" -c 'import numpy; print(numpy.get_include())')"
  { grep -rlE '/opt/python/cp311-cp311/' "$VENV/share" --include='*.cmake' 2>/dev/null || true; } | while read -r f; do
    sed -i -e "s#/opt/python/cp311-cp311/include/python3.11#$py_inc#g" \
           -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_inc#g" "$f"
  done
  echo "$req_hash" > "$STAMPS/requirements"
  rm -f "$STAMPS/build"
fi

# 3. The colcon build (symlink install: Python edits need no rebuild; new files,
#    entry points or package metadata do, and change these hashes).
tf2_hash="$(find scripts/vendor -type f | sort | xargs cat | sha256sum | cut -c1-32)"
pkg_hash="$( { cat package.xml setup.py setup.cfg; ls resource config launch; } | sha256sum | cut -c1-32)"
colcon_build() {
  mkdir -p log
  (
    export PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV" PYTHONNOUSERSITE=1
    unset PYTHONPATH
    colcon --log-base log build --symlink-install --base-paths . scripts/vendor/tf2_msgs "$@" \
      --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$VENV/bin/python" \
      --event-handlers console_cohesion- summary- status- > log/colcon_last.txt 2>&1 \
      || { say "colcon build failed; its output:"; cat log/colcon_last.txt >&2; exit 1; }
  )
}
if [ "$(cat "$STAMPS/tf2" 2>/dev/null)" != "$tf2_hash" ] || [ ! -d install/tf2_msgs ]; then
  say "building the vendored tf2_msgs and the package with colcon into install/"
  rm -rf build install   # a clean build: stale CMake caches would point at moved sources
  colcon_build
  echo "$tf2_hash" > "$STAMPS/tf2"
  echo "$pkg_hash" > "$STAMPS/build"
elif [ "$(cat "$STAMPS/build" 2>/dev/null)" != "$pkg_hash" ] || [ ! -d install/drone_density_ros ]; then
  say "rebuilding drone_density_ros with colcon into install/"
  colcon_build --packages-select drone_density_ros
  echo "$pkg_hash" > "$STAMPS/build"
fi
say "ready: source scripts/env.sh"
