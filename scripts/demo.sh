#!/usr/bin/env bash
# Fresh machine -> a virtual environment -> the bundled descent (bags/descent) replayed through
# helipad_pose_node and mavlink_bridge to a local MAVLink listener; the accuracy report and its
# plots are left in out/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.txt
.venv/bin/python -m pip install -q .
.venv/bin/helipad-pose demo --bag bags/descent --out out/demo
