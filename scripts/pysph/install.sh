#!/bin/bash
# Install PySPH 1.0b2 (its Cython backend, serial; no OpenCL or CUDA) into the private virtual
# environment VENV (default out/pysph/venv), from PyPI. Idempotent: an existing install is kept.
#
#     scripts/pysph/install.sh [VENV]
#
# The sdist declares Cython >= 0.20 and numpy >= 2; it builds with Cython 3 and numpy 2 without
# build isolation (forcing cython<3 or an older numpy fails in gpu_nnps_base). The build takes
# about 6 minutes of one core.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
VENV=${1:-$ROOT/out/pysph/venv}
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
PY=$VENV/bin/python
if "$PY" -c "import pysph.base.nnps" 2>/dev/null; then
    exit 0
fi
"$PY" -m pip install -q -U pip
"$PY" -m pip install -q "numpy>=2,<3" "cython>=3" mako cyarray compyle pytools beaker setuptools wheel
LOG=$(dirname "$VENV")/build.log
echo "building PySPH 1.0b2 from its source distribution on the package index (log: $LOG)"
"$PY" -m pip install -v --no-build-isolation --no-deps --no-binary pysph pysph==1.0b2 > "$LOG" 2>&1
"$PY" -c "import pysph; print('PySPH', pysph.__version__)"
