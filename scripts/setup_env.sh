#!/usr/bin/env bash
# Create (or refresh) the project environment in .venv: Python packages from
# pyproject.toml, then msgs/ built into the venv prefix. Each step is skipped when
# its inputs have not changed since it last succeeded, so a rerun takes seconds.
# Source it (". scripts/setup_env.sh") to also get the runtime environment.
_lapcam_opts=$(set +o); set -euo pipefail   # restored at the end when sourced
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${LAPCAM_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"
STAMPS="$VENV/.lapcam-stamps"

_hash() { cat "$@" | sha256sum | cut -c1-16; }

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV"
  "$PY" -m venv "$VENV"
  "$VENV/bin/pip" install -q -U pip wheel setuptools
fi
mkdir -p "$STAMPS"

deps_hash=$(_hash "$ROOT/pyproject.toml")
if [ "$(cat "$STAMPS/deps" 2>/dev/null)" != "$deps_hash" ]; then
  echo "[setup] installing Python dependencies (pyproject.toml changed)"
  "$VENV/bin/pip" install -q -e "$ROOT[test]"
  echo "$deps_hash" > "$STAMPS/deps"
fi

# espeak-ng and sox (Debian) synthesise the test utterances of the offline audio path
# (tests/test_asr.py, scripts/bench_asr.py). Installed only as root with apt-get; the
# check is two lookups in PATH, so a rerun with both present costs nothing.
if ! command -v espeak-ng >/dev/null 2>&1 || ! command -v sox >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "[setup] installing espeak-ng and sox (apt-get)"
    { apt-get install -y -qq --no-install-recommends espeak-ng sox >/dev/null 2>&1 || \
      { apt-get update -qq >/dev/null 2>&1 && \
        apt-get install -y -qq --no-install-recommends espeak-ng sox >/dev/null 2>&1; }; } || \
      echo "[setup] could not install espeak-ng/sox: tests/test_asr.py will skip its speech tests"
  fi
fi

msgs_hash=$(_hash "$ROOT"/msgs/CMakeLists.txt "$ROOT"/msgs/package.xml "$ROOT"/msgs/msg/*.msg)
if [ "$(cat "$STAMPS/msgs" 2>/dev/null)" != "$msgs_hash" ] || \
   ! "$VENV/bin/python" -c "import lapcam_msgs.msg" 2>/dev/null; then
  echo "[setup] building msgs/ (lapcam_msgs) into the venv"
  BUILD="$ROOT/build/lapcam_msgs"
  rm -rf "$BUILD"; mkdir -p "$BUILD"
  py_inc=$("$VENV/bin/python" -c "import sysconfig, numpy; print(sysconfig.get_paths()['include'] + ';' + numpy.get_include())")
  (
    cd "$BUILD"
    export AMENT_PREFIX_PATH="$VENV" PATH="$VENV/bin:$PATH"
    cmake "$ROOT/msgs" -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
      -DCMAKE_PREFIX_PATH="$VENV" -DCMAKE_INSTALL_PREFIX="$VENV" \
      -DPython3_EXECUTABLE="$VENV/bin/python" -DLAPCAM_PY_INCLUDES="$py_inc" > cmake.log 2>&1 \
      || { tail -40 cmake.log; exit 1; }
    make -j2 install > make.log 2>&1 || { tail -40 make.log; exit 1; }
  )
  "$VENV/bin/python" -c "import lapcam_msgs.msg" || { echo "[setup] lapcam_msgs does not import"; exit 1; }
  echo "$msgs_hash" > "$STAMPS/msgs"
fi

# Runtime environment: localhost-only DDS unless the caller chose otherwise.
export PATH="$VENV/bin:$PATH"
export VIRTUAL_ENV="$VENV"
export AMENT_PREFIX_PATH="$VENV"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$ROOT/config/fastdds_localhost.xml}"
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
eval "$_lapcam_opts"; unset _lapcam_opts
