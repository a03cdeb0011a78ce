#!/usr/bin/env bash
# Fresh machine -> a virtual environment with the pinned dependencies and the package -> the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.txt
.venv/bin/python -m pip install -q .
PATH="$PWD/.venv/bin:$PATH" .venv/bin/python -m pytest -q test "$@"
