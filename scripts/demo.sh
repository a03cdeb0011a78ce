#!/usr/bin/env bash
# Fresh machine -> a virtual environment -> detection and pose on the bundled sample frames,
# with annotated pictures written to out/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.txt
.venv/bin/python -m pip install -q .
.venv/bin/helipad-pose detect samples/*.png --camera-info samples/camera.yaml --annotate out/demo
echo "annotated images: out/demo/"
