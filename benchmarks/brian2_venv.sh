#!/usr/bin/env bash
# Brian2 lives in its own virtual environment: the release on this index (2.9) still calls
# ndarray.ptp, gone in numpy 2, so it gets numpy < 2 while our venv has numpy 2.4.
# Idempotent: creates .venv-brian2 (or $BRIAN2_VENV) only when its python cannot import brian2.
set -euo pipefail
VENV="${BRIAN2_VENV:-$(dirname "$0")/../.venv-brian2}"
PY="${PYTHON:-python3}"
if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c "import brian2" 2>/dev/null; then
  echo "$VENV"; exit 0
fi
"$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --quiet brian2 "numpy<2" setuptools
echo "$VENV"
