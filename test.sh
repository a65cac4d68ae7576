#!/usr/bin/env bash
# Test suite: set up the environment (first call installs it), then run pytest from
# the repository root. Arguments go to pytest; its exit code is this script's.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck source=scripts/setup_env.sh
source "$ROOT/scripts/setup_env.sh"
cd "$ROOT"
# one BLAS thread, as ./run.sh: the graph tests compare node processes with the reference
# simulator bit for bit (tests/conftest.py)
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
exec python -m pytest "$@"
