#!/usr/bin/env bash
# The prepared GPU check (benchmarks/gpu_check.py): CUDA scatter against the float64 reference, scatter
# timings at 504x378, paper-profile training steps per second with and without DoF, one AMP step, peak
# GPU memory. Writes <out>/gpu_check.json and <out>/gpu_check.md (default out: runs/gpu-check).
#
#   benchmarks/gpu_check.sh                 # on a machine with a CUDA device (under 8 minutes)
#   benchmarks/gpu_check.sh --dry           # every step at a tiny size on the CPU (tests the script)
#   benchmarks/gpu_check.sh --out DIR
#
# Python: $PYTHON, else .venv/bin/python, else python3 (dofnerf must be installed: pip install -e .).
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-}"
if [ -z "$PY" ]; then
  if [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python3; fi
fi
if ! "$PY" -c "import dofnerf" 2>/dev/null; then
  echo "error: $PY cannot import dofnerf; install it first (pip install -e .) or set PYTHON" >&2
  exit 2
fi
# the check's own budget is 480 s; the hard limit leaves a minute for start-up and the summary
exec timeout 540 "$PY" -m benchmarks.gpu_check "$@"
