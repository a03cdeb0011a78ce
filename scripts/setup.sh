#!/usr/bin/env bash
# Sourced by demo.sh and test.sh: a virtual environment in .venv with the pinned dependencies
# and the package itself.
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.txt
.venv/bin/python -m pip install -q .
