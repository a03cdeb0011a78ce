"""The ``helipad-pose`` command line.

``helipad-pose detect IMAGE [IMAGE ...] --camera-info CAMERA.yaml [...]``: detect the H in image
files and print the pose per image (a table, or one JSON object per line with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from .annotate import draw_detection
from .camera import Camera
from .errors import HelipadError
from .estimator import Detection, Estimator
from .marker import HMarker


def _add_marker_args(p: argparse.ArgumentParser) -> None:
    d = HMarker()
    p.add_argument('--marker-height', type=float, default=d.height, metavar='M',
                   help='H height (leg length), metres (default %(default)s)')
    p.add_argument('--marker-width', type=float, default=d.width, metavar='M',
                   help='H width, metres (default %(default)s)')
    p.add_argument('--marker-stroke', type=float, default=d.stroke, metavar='M',
                   help='leg stroke width, metres (default %(default)s)')
    p.add_argument('--marker-crossbar', type=float, default=d.crossbar, metavar='M',
                   help='cross-arm thickness, metres (default %(default)s)')


def _marker_from_args(args: argparse.Namespace) -> HMarker:
    return HMarker(height=args.marker_height, width=args.marker_width,
                   stroke=args.marker_stroke, crossbar=args.marker_crossbar)


def _record(path: str, det: Detection | None, elapsed_ms: float) -> dict:
    if det is None:
        return {'image': path, 'detected': False, 'position': None, 'orientation': None,
                'reprojection_rms_px': None, 'corners': None, 'elapsed_ms': round(elapsed_ms, 3)}
    return {'image': path, 'detected': True,
            'position': [round(float(v), 6) for v in det.position],
            'orientation': [round(float(v), 9) for v in det.quaternion],
            'reprojection_rms_px': round(float(det.reprojection_rms), 4),
            'corners': [[round(float(u), 3), round(float(v), 3)] for u, v in det.corners],
            'elapsed_ms': round(elapsed_ms, 3)}


def cmd_detect(args: argparse.Namespace) -> int:
    """Run detection on image files; returns the exit status."""
    import cv2

    try:
        camera = Camera.from_yaml(args.camera_info)
        marker = _marker_from_args(args)
    except HelipadError as err:
        print(f'helipad-pose: error: {err}', file=sys.stderr)
        return 2
    estimator = Estimator(camera, marker, method=args.method)
    status = 0
    if not args.json:
        print(f'{"image":40s} {"found":5s} {"x":>8s} {"y":>8s} {"z":>8s} {"dist":>8s} '
              f'{"rms px":>7s} {"ms":>7s}')
    if args.annotate:
        Path(args.annotate).mkdir(parents=True, exist_ok=True)
    for path in args.images:
        image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if image is None:
            print(f'helipad-pose: error: cannot read image {path}', file=sys.stderr)
            status = 1
            continue
        try:
            det = estimator.process(image)
        except HelipadError as err:
            print(f'helipad-pose: error: {path}: {err}', file=sys.stderr)
            status = 1
            continue
        rec = _record(path, det, estimator.last_elapsed_ms)
        if args.json:
            print(json.dumps(rec), flush=True)
        elif det is None:
            print(f'{path[-40:]:40s} {"no":5s} {"":>8s} {"":>8s} {"":>8s} {"":>8s} {"":>7s} '
                  f'{rec["elapsed_ms"]:7.2f}')
        else:
            x, y, z = det.position
            print(f'{path[-40:]:40s} {"yes":5s} {x:8.3f} {y:8.3f} {z:8.3f} {det.distance:8.3f} '
                  f'{det.reprojection_rms:7.3f} {rec["elapsed_ms"]:7.2f}')
        if args.annotate:
            out = draw_detection(image, det, camera, marker) if det is not None else image
            cv2.imwrite(str(Path(args.annotate) / (Path(path).stem + '.png')), out)
    return status


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``helipad-pose``."""
    parser = argparse.ArgumentParser(prog='helipad-pose',
                                     description='Helipad H marking detection and pose.')
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser('detect', help='detect the H in image files')
    p.add_argument('images', nargs='+', metavar='IMAGE')
    p.add_argument('--camera-info', required=True, metavar='CAMERA.yaml',
                   help='camera_info YAML (camera_calibration format)')
    _add_marker_args(p)
    p.add_argument('--method', choices=('robust', 'paper'), default='robust')
    p.add_argument('--json', action='store_true', help='one JSON object per image per line')
    p.add_argument('--annotate', metavar='OUT_DIR', help='write annotated images here')
    p.set_defaults(func=cmd_detect)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``helipad-pose``."""
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
