#!/usr/bin/env bash
# Fresh machine -> a virtual environment with the pinned dependencies and the package -> the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
# The tests also run the benchmarks' AprilTag 3 regression: the bench extra (pupil-apriltags).
.venv/bin/python -m pip install -q -r requirements-bench.txt
PATH="$PWD/.venv/bin:$PATH" .venv/bin/python -m pytest -q test "$@"
