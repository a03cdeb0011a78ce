#!/usr/bin/env bash
# Fresh machine -> a virtual environment with the pinned dependencies and the package -> the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
PATH="$PWD/.venv/bin:$PATH" .venv/bin/python -m pytest -q test "$@"
