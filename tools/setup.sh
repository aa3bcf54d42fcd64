#!/usr/bin/env bash
# Everything a fresh Debian (bookworm) machine needs: libllvm19 for Dr.Jit's LLVM backend,
# a virtual environment in .venv, and sunstrip installed in it with its test tools.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
  echo "setup: need root or sudo to run: $*" >&2; exit 1; fi; }

if ! ls /usr/lib/*-linux-gnu/libLLVM.so.19* >/dev/null 2>&1 \
   && ! ls /usr/lib/llvm-19/lib/libLLVM*.so* >/dev/null 2>&1; then
  echo "setup: installing Debian's libllvm19 (Dr.Jit 1.5 aborts with LLVM 15)"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19 >/dev/null
fi

if ! "$PYTHON" -c "import venv, ensurepip" >/dev/null 2>&1; then
  echo "setup: installing python3-venv"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv >/dev/null
fi

[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e '.[test]'
# The [gnc] extra (Basilisk, for sunstrip.gnc.basilisk and its test) only where its wheel
# exists for this Python and platform; without it that test skips and says why.
if "$VENV/bin/python" -m pip install -q -e '.[gnc]' >/dev/null 2>&1; then
  echo "setup: [gnc] extra installed (Basilisk $("$VENV/bin/python" -c \
    'from importlib.metadata import version; print(version("bsk"))'))"
else
  where=$("$VENV/bin/python" -c 'import platform as p; print(p.python_version(), p.machine())')
  echo "setup: [gnc] extra not installed: pip could not install bsk for Python $where" \
    "(no wheel for it, or no index); the Basilisk test will skip"
fi
# The sensor's Basilisk output message (FineSunSensorMsg, sunstrip/gnc/bsk_payload), built
# with bsk-sdk of bsk's own version (CMake, a C++ compiler, Python.h; ~2 min on 2 cores,
# skipped when already built for this Basilisk). Never fatal: without it SunstripFss has no
# fssOutMsg and the test of that message skips, saying why.
if bsk=$("$VENV/bin/python" -c 'import Basilisk; print(Basilisk.__version__)' 2>/dev/null); then
  if ! command -v cmake >/dev/null || ! command -v c++ >/dev/null; then
    echo "setup: installing cmake and g++ (for the FineSunSensorMsg build)"
    ( as_root apt-get update -qq && as_root env DEBIAN_FRONTEND=noninteractive \
        apt-get install -y -qq cmake g++ >/dev/null ) || true
  fi
  inc=$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
  if [ ! -f "$inc/Python.h" ]; then
    echo "setup: installing python3-dev (Python.h, for the FineSunSensorMsg build)"
    ( as_root apt-get update -qq && as_root env DEBIAN_FRONTEND=noninteractive \
        apt-get install -y -qq python3-dev >/dev/null ) || true
  fi
  mkdir -p build
  if ! "$VENV/bin/python" -m pip install -q "bsk-sdk==$bsk" >build/bsk_payload.log 2>&1; then
    echo "setup: FineSunSensorMsg not built: pip could not install bsk-sdk==$bsk" \
      "(build/bsk_payload.log); SunstripFss will have no fssOutMsg"
  elif "$VENV/bin/python" sunstrip/gnc/bsk_payload/build.py --build-dir build/bsk_payload \
       >>build/bsk_payload.log 2>&1; then
    echo "setup: $(tail -n 1 build/bsk_payload.log)"
  else
    echo "setup: $(tail -n 1 build/bsk_payload.log); SunstripFss will have no fssOutMsg"
  fi
fi
echo "setup: ready ($("$VENV/bin/python" --version), $VENV)"
