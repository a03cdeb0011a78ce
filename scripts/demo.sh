#!/usr/bin/env bash
# Fresh machine -> a virtual environment -> the bundled descent (bags/descent) replayed through
# helipad_pose_node and mavlink_bridge to a local MAVLink listener; the accuracy report and its
# plots are left in out/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
.venv/bin/helipad-pose demo --bag bags/descent --out out/demo
