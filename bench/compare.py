# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""helipad_pose against the paper it implements and the fiducials people print instead.

Measures, in one run on one machine:

- speed: detection + pose per frame for helipad_pose, OpenCV ArUco (detectMarkers +
  solvePnP IPPE_SQUARE) and AprilTag 3 (pupil-apriltags, tag36h11, decimate 1 and 2), at
  640×480, 1280×720 and 1920×1080 with the marker the same pixel size, single-threaded and with
  default threads; peak memory of each (a separate process each);
- accuracy on the same rendered scenes: ``robust``, ``paper`` and cv2.solvePnP (IPPE + LM) from
  the same 12 detected corners;
- the paper's own measures (Tables 1-2): orthogonality defect of the recovered directions and
  the reprojection error of the estimated centre, by tilt;
- replay throughput on the bundled bags.

    python bench/compare.py                 # the full run, writes docs/BENCHMARKS.md + plots
    python bench/compare.py --quick --out /tmp/bench   # a smoke run

Needs the ``bench`` extra (``pip install -r requirements-bench.txt``) for AprilTag; without it
that part is skipped and says so.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from compare_accuracy import accuracy
from compare_detectors import DETECTORS
from compare_report import write_report
from compare_scenes import SIZES
from compare_speed import peak_memory, print_speed, replay_throughput, speed_table
from report import ROOT, write_section


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='tiny sizes (smoke test)')
    ap.add_argument('--out', type=Path, default=ROOT / 'docs')
    ap.add_argument('--speed', action='store_true',
                    help='only the one-thread speed table and its stage split, printed')
    args = ap.parse_args(argv)
    repeats, n_acc = (3, 6) if args.quick else (40, 150)
    sizes = ['640x480'] if args.quick else list(SIZES)
    if args.speed:
        print_speed(speed_table(repeats, sizes, threads=(1,)))
        return 0
    speed = speed_table(repeats, sizes)
    memory = {} if args.quick else {n: peak_memory(n, '1920x1080') for n in DETECTORS}
    acc = accuracy(n_acc)
    replay = [] if args.quick else replay_throughput()
    text = write_report(args.out, speed, memory, acc, replay, args)
    name = 'BENCHMARKS.md' if not args.quick else 'BENCHMARKS_quick.md'
    # Its own section: the issue-17 benchmarks keep theirs in the same file (report.py).
    write_section(args.out / name, 'compare', text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
