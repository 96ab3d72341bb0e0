#!/usr/bin/env bash
# Creates .venv (Python 3.11, as the bpy module requires) and installs Tessera into it,
# with bpy, embreex, numpy, OpenImageIO and pytest. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")"
py=""
for c in python3.11 python3 python; do
  if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
    py="$c"; break
  fi
done
if [ -z "$py" ]; then
  echo "setup.sh: Python 3.11 is required (the bpy module is built for it)" >&2
  exit 1
fi
[ -x .venv/bin/python ] || "$py" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e '.[test]'
# compile and cache the shading kernels now (about 10 s), so that the first render has them
.venv/bin/tessera compile-kernels >/dev/null
