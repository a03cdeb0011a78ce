# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The ``helipad-pose`` command line.

- ``detect IMAGE [IMAGE ...] --camera-info CAMERA.yaml``: detect the H in image files and print
  the pose per image (a table, or one JSON object per line with ``--json``).
- ``replay BAG``: run a recorded bag through the node's pipeline (report, CSV, output bag), or
  publish it in real time with ``--realtime``.
- ``make-bags OUT_DIR``: regenerate the bundled recordings.
- ``demo``: the bundled descent through the node and the MAVLink bridge.
- ``sim``: a closed-loop precision landing with ArduCopter SITL (:mod:`.sim`).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
from typing import Sequence

from ..core.annotate import draw_detection
from ..core.camera import Camera
from ..core.errors import HelipadError
from ..core.estimator import Detection, Estimator
from ..core.marker import HMarker
from ..core.params import marker_from_values, MARKER_PARAMS, NODE_PARAMS


def _add_marker_args(p: argparse.ArgumentParser) -> None:
    for name, param in MARKER_PARAMS.items():
        p.add_argument('--' + name.replace('.', '-'), type=float, default=param.default,
                       metavar='M', help=f'{param.description} (default %(default)s)')


def _marker_from_args(args: argparse.Namespace) -> HMarker:
    return marker_from_values({name: getattr(args, name.replace('.', '_'))
                               for name in MARKER_PARAMS})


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


def _error(message: str) -> None:
    print(f'helipad-pose: error: {message}', file=sys.stderr)


def _annotate_dir(path: str) -> Path:
    """Return the --annotate folder, created; HelipadError (one line) when it cannot be written."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise HelipadError(f'--annotate {path}: exists and is not a folder') from None
    except OSError as err:
        raise HelipadError(f'--annotate {path}: cannot create it ({err.strerror})') from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise HelipadError(f'--annotate {path}: the folder is not writable')
    return out


def _write_annotated(out_dir: Path, path: str, image, det: Detection | None, camera: Camera,
                     marker: HMarker) -> None:
    import cv2

    out = draw_detection(image, det, camera, marker) if det is not None else image
    target = out_dir / (Path(path).stem + '.png')
    try:
        ok = cv2.imwrite(str(target), out)
    except cv2.error:
        ok = False
    if not ok:
        raise HelipadError(f'cannot write the annotated image {target}')


def cmd_detect(args: argparse.Namespace) -> int:
    """Run detection on image files.

    Returns the exit status: 0, 1 if an image failed, 2 for bad arguments.
    """
    from .decoding import read_image_file

    try:
        camera = Camera.from_yaml(args.camera_info)
        marker = _marker_from_args(args)
        annotate = _annotate_dir(args.annotate) if args.annotate else None
    except (HelipadError, ValueError) as err:
        _error(str(err))
        return 2
    estimator = Estimator(camera, marker, method=args.method, tone_curve=args.tone_curve)
    status = 0
    if not args.json:
        print(f'{"image":40s} {"found":5s} {"x":>8s} {"y":>8s} {"z":>8s} {"dist":>8s} '
              f'{"rms px":>7s} {"ms":>7s}')
    for path in args.images:
        try:
            image = read_image_file(path)
            found = estimator.search(image, exhaustive=False)
        except HelipadError as err:
            _error(str(err) if path in str(err) else f'{path}: {err}')
            status = 1
            continue
        det = found.best
        rec = _record(path, det, found.elapsed_ms)
        if args.json:
            print(json.dumps(rec), flush=True)
        elif det is None:
            print(f'{path[-40:]:40s} {"no":5s} {"":>8s} {"":>8s} {"":>8s} {"":>8s} {"":>7s} '
                  f'{rec["elapsed_ms"]:7.2f}')
        else:
            x, y, z = det.position
            print(f'{path[-40:]:40s} {"yes":5s} {x:8.3f} {y:8.3f} {z:8.3f} {det.distance:8.3f} '
                  f'{det.reprojection_rms:7.3f} {rec["elapsed_ms"]:7.2f}')
        if annotate is not None:
            try:
                _write_annotated(annotate, path, image, det, camera, marker)
            except HelipadError as err:
                _error(str(err))
                status = 1
    return status


def cmd_replay(args: argparse.Namespace) -> int:
    """Replay a bag offline (report) or in real time (onto the ROS graph)."""
    from .replay import load_params_file, replay_offline
    from .replay_outputs import format_summary

    try:
        params = load_params_file(args.params_file)
        if args.realtime:
            return _replay_realtime(args)
        result = replay_offline(args.bag, args.out, params, camera_info=args.camera_info,
                                image_topic=args.image_topic, truth_topic=args.truth_topic,
                                progress=not args.quiet)
    except HelipadError as err:  # ReplayError, BagError, calibration errors
        _error(str(err))
        return 2
    s = result.summary()
    print(f'replayed {args.bag} ({result.image_topic}) -> {args.out}')
    print(format_summary(s), end='')
    if result.truth_topic is None:
        print('(no ground-truth topic: no evaluation report)')
    else:
        print(f'report: {Path(args.out) / "summary.txt"} and plots in {args.out}')
    return 0


def _replay_realtime(args: argparse.Namespace) -> int:
    import math

    import rclpy

    from ..ros.player import replay_realtime

    if not (args.rate > 0 and math.isfinite(args.rate)):
        raise HelipadError(f'--rate must be a positive number, got {args.rate}')
    rclpy.init()
    node = rclpy.create_node('helipad_pose_replay')
    try:
        n = replay_realtime(args.bag, rate=args.rate, loop=args.loop, node=node)
        print(f'published {n} messages from {args.bag}')
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def cmd_make_bags(args: argparse.Namespace) -> int:
    """Regenerate the bundled recordings."""
    from .recordings import make_bags

    for path in make_bags(Path(args.out_dir)):
        print(path)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Run the bundled default: the descent through the node and the bridge to a peer."""
    from .demo import run_demo

    try:
        return run_demo(Path(args.bag), Path(args.out))
    except HelipadError as err:
        print(f'helipad-pose: error: {err}', file=sys.stderr)
        return 2


class _Parser(argparse.ArgumentParser):
    """argparse with its refusals in one line (exit 2); ``--help`` shows the usage."""

    def error(self, message: str):
        self.exit(2, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``helipad-pose``."""
    parser = _Parser(prog='helipad-pose', description='Helipad H marking detection and pose.')
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser('detect', help='detect the H in image files')
    p.add_argument('images', nargs='+', metavar='IMAGE')
    p.add_argument('--camera-info', required=True, metavar='CAMERA.yaml',
                   help='camera_info YAML (camera_calibration format)')
    _add_marker_args(p)
    method = NODE_PARAMS['method']
    p.add_argument('--method', choices=method.choices, default=method.default,
                   help=method.description)
    tone = NODE_PARAMS['tone_curve']
    p.add_argument('--tone-curve', choices=tone.choices, default=tone.default,
                   help=tone.description)
    p.add_argument('--json', action='store_true', help='one JSON object per image per line')
    p.add_argument('--annotate', metavar='OUT_DIR', help='write annotated images here')
    p.set_defaults(func=cmd_detect)

    r = sub.add_parser('replay', help='run a recorded bag through the pipeline')
    r.add_argument('bag', metavar='BAG', help='rosbag2 directory (MCAP or sqlite3)')
    r.add_argument('--out', default='out/replay', help='output folder (default %(default)s)')
    r.add_argument('--params-file', help='node parameters (ROS 2 YAML, as for --ros-args)')
    r.add_argument('--camera-info', metavar='CAMERA.yaml',
                   help='calibration to use when the bag has no camera_info')
    r.add_argument('--image-topic', help='image topic (default: the first Image topic)')
    r.add_argument('--truth-topic', help='ground-truth PoseStamped topic (camera frame)')
    r.add_argument('--realtime', action='store_true',
                   help='publish onto the ROS graph with the recorded timing instead')
    r.add_argument('--rate', type=float, default=1.0, help='--realtime speed factor')
    r.add_argument('--loop', action='store_true', help='--realtime: start over at the end')
    r.add_argument('--quiet', action='store_true', help='no progress bar')
    r.set_defaults(func=cmd_replay)

    m = sub.add_parser('make-bags', help='regenerate the bundled recordings')
    m.add_argument('out_dir', metavar='OUT_DIR')
    m.set_defaults(func=cmd_make_bags)

    d = sub.add_parser('demo', help='replay the bundled descent through the node and the '
                                    'MAVLink bridge to a local MAVLink listener')
    d.add_argument('--bag', default='bags/descent')
    d.add_argument('--out', default='out/demo')
    d.set_defaults(func=cmd_demo)

    from .sim import fly_ardupilot  # the closed loop with ArduCopter SITL (its options)
    s = sub.add_parser('sim', help='precision landing with ArduCopter SITL in the loop')
    fly_ardupilot.add_arguments(s)
    s.set_defaults(func=fly_ardupilot.cmd_sim)

    from .sim import fly_px4  # the closed loop with PX4 SITL (SIH)
    x = sub.add_parser('sim-px4', help='precision landing with PX4 SITL (SIH) in the loop')
    fly_px4.add_arguments(x)
    x.set_defaults(func=fly_px4.cmd_sim_px4)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``helipad-pose``."""
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
