#!/usr/bin/env bash
# Create the Python virtual environment used by the scipy side of the benchmark.
# The venv lives OUTSIDE the repository (default: VENV below, under the system temporary
# directory; override with CFM_BENCH_VENV). Idempotent: if the venv already has the pinned versions,
# nothing is installed.
set -euo pipefail

VENV="${CFM_BENCH_VENV:-/tmp/cfm-bench-venv}"
PYTHON="${PYTHON:-python3}"

# Pinned versions (scipy 1.17.x produced the data folder's reference/spectra_k200.json).
NUMPY_VERSION="2.4.6"
SCIPY_VERSION="1.17.1"
THREADPOOLCTL_VERSION="3.8.0"

want="numpy==${NUMPY_VERSION} scipy==${SCIPY_VERSION} threadpoolctl==${THREADPOOLCTL_VERSION}"

check_installed() {
    [ -x "$VENV/bin/python" ] || return 1
    "$VENV/bin/python" - "$NUMPY_VERSION" "$SCIPY_VERSION" "$THREADPOOLCTL_VERSION" <<'PY' 2>/dev/null
import sys
import numpy, scipy, threadpoolctl
want = sys.argv[1:4]
have = [numpy.__version__, scipy.__version__, threadpoolctl.__version__]
sys.exit(0 if have == want else 1)
PY
}

if check_installed; then
    echo "venv already set up at $VENV ($want)"
    exit 0
fi

if [ ! -x "$VENV/bin/python" ]; then
    echo "creating venv at $VENV"
    "$PYTHON" -m venv "$VENV"
fi

"$VENV/bin/python" -m pip install --quiet --upgrade pip
# shellcheck disable=SC2086
"$VENV/bin/python" -m pip install --quiet $want

if check_installed; then
    "$VENV/bin/python" -c 'import numpy, scipy, threadpoolctl, sys; print("venv ready:", sys.prefix, "numpy", numpy.__version__, "scipy", scipy.__version__, "threadpoolctl", threadpoolctl.__version__)'
else
    echo "error: venv at $VENV does not have the expected versions ($want)" >&2
    exit 1
fi
