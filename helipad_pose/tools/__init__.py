# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Tools over the core: the command line, bag replay, demo, renderer and recordings."""
