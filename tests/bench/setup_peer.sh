#!/usr/bin/env bash
# Environment for the crocoddyl peer benchmark (separate: crocoddyl 3.2.1 needs pin 4.0.0; docs/benchmarks.md).
set -euo pipefail
cd "$(dirname "$0")/../.."
python3 -m venv .venv-peer
.venv-peer/bin/python -m pip install --quiet "crocoddyl==3.2.1" "pin==4.0.0" numpy
.venv-peer/bin/python -c "import crocoddyl, pinocchio; print('peer env: crocoddyl', crocoddyl.__version__, 'pin', pinocchio.__version__)"
