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
echo "setup: ready ($("$VENV/bin/python" --version), $VENV)"
