# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Soak: 640x480 frames at 30 Hz through the installed node and bridge, for an hour or less.

A camera in this process publishes 640x480 mono8 pictures of the H (24 renders around a circle
above the pad, cycled: no two of the last 8 alike, so none is refused as a repeat) stamped with
the wall clock, on the shipped Fast DDS profile; ``helipad_pose_node`` and ``mavlink_bridge``
run as processes (``udpin``), and a pymavlink peer plays the autopilot (HEARTBEAT at 1 Hz),
receiving the LANDING_TARGETs. Measured:

- resident memory (VmRSS) of node and bridge every 5 s; its growth after the warm-up: the
  median of the last 30 s less the median of the first 30 s after it (MB);
- latency, image stamp to the LANDING_TARGET's arrival at the peer (wall ms): median, p99;
- exceptions: tracebacks and "unexpected error" lines in either process's log, processes
  that died.

Targets (issue 18): growth <= 5 MB, p99 <= 2x the median, 0 exceptions. Runs on the
ROS_DOMAIN_ID of the environment.

    python bench/soak_benchmark.py [--minutes 60] [--warmup 5] [--rate 30] [--logs out/soak]

The table goes to docs/BENCHMARKS.md (section ``soak``; ``--out`` another markdown file).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import subprocess
import sys
import threading
import time


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # the source tree's helipad_pose (the processes: installed)

from helipad_pose.ros.common import use_shipped_dds_profile  # noqa: E402
from helipad_pose.tools.processes import (executable, free_udp_port,  # noqa: E402
                                          start_process, stop_process)
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene  # noqa: E402
from helipad_pose.tools.sim.camera import (camera_info_message, image_message,  # noqa: E402
                                           wide_camera)
import numpy as np  # noqa: E402
from report import add_output_arguments, machine_line, publish, verdict  # noqa: E402


NS = '/soak'
VIEWS = 24
SAMPLE_S = 5.0
WINDOW_S = 30.0


def pictures(camera) -> list[np.ndarray]:
    """Return VIEWS renders of the H from 15 m, 25° off the vertical, around a circle."""
    out = []
    for k in range(VIEWS):
        R, t = look_at_pose(15.0, 25.0, 360.0 * k / VIEWS)
        out.append(render(camera, R, t, Scene(), Imaging(noise_sigma=1.5), seed=k).image)
    return out


class Camera:
    """Publishes the pictures at ``rate_hz`` from a thread, stamped with the wall clock."""

    def __init__(self, rate_hz: float) -> None:
        import rclpy
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('soak_camera', context=self.context)
        self.image_pub = self.node.create_publisher(Image, f'{NS}/camera/image_raw',
                                                    qos_profile_sensor_data)
        self.info_pub = self.node.create_publisher(CameraInfo, f'{NS}/camera/camera_info',
                                                   qos_profile_sensor_data)
        self.camera = wide_camera()
        self.pictures = pictures(self.camera)
        self.rate_hz = rate_hz
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self._stop.is_set():
            stamp = time.time_ns()
            self.info_pub.publish(camera_info_message(self.camera, 'camera_optical_frame',
                                                      stamp))
            self.image_pub.publish(image_message(self.pictures[self.sent % VIEWS],
                                                 'camera_optical_frame', stamp))
            self.sent += 1
            self._stop.wait(max(0.0, t0 + self.sent / self.rate_hz - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


class Autopilot:
    """The autopilot's side of the link: heartbeats out, LANDING_TARGETs in (with latency)."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.link = mavutil.mavlink_connection(f'udpout:127.0.0.1:{port}', source_system=1,
                                               source_component=1, dialect='common')
        self.latencies: list[tuple[float, float]] = []     # (monotonic s, ms)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        mav = self.mavutil.mavlink
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() > next_hb:
                self.link.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR,
                                             mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                             mav.MAV_STATE_ACTIVE)
                next_hb = time.monotonic() + 1.0
            m = self.link.recv_match(type='LANDING_TARGET', blocking=True, timeout=0.05)
            if m is not None:
                self.latencies.append((time.monotonic(), time.time() * 1e3 - m.time_usec / 1e3))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.link.close()


def rss_mb(pid: int) -> float | None:
    """Return the resident memory of process ``pid`` (MB), None once it is gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def start(name: str, args: list[str], log: Path) -> subprocess.Popen:
    return start_process([executable(name), '--ros-args', '-r', f'__ns:={NS}', *args], log)


def exceptions(log: Path) -> int:
    """Count tracebacks and the node's 'unexpected error' lines in a process's log."""
    text = log.read_text(errors='replace')
    return text.count('Traceback (most recent call last)') + text.count('unexpected error')


def soak(minutes: float, warmup_min: float, rate_hz: float, out: Path) -> dict:
    """Run the soak; return its numbers (see the module docstring)."""
    out.mkdir(parents=True, exist_ok=True)
    use_shipped_dds_profile()
    port = free_udp_port()
    procs = {
        'node': start('helipad_pose_node', ['-r', f'image:={NS}/camera/image_raw', '-r',
                                            f'camera_info:={NS}/camera/camera_info'],
                      out / 'node.log'),
        'bridge': start('mavlink_bridge', ['-p', f'connection:=udpin:127.0.0.1:{port}'],
                        out / 'bridge.log')}
    camera, autopilot = Camera(rate_hz), Autopilot(port)
    memory: dict[str, list[tuple[float, float]]] = {name: [] for name in procs}
    t0 = time.monotonic()
    died = []
    try:
        while time.monotonic() - t0 < minutes * 60.0:
            for name, proc in procs.items():
                mb = rss_mb(proc.pid)
                if mb is not None and proc.poll() is None:
                    memory[name].append((time.monotonic() - t0, mb))
                elif name not in died:
                    died.append(name)
            time.sleep(SAMPLE_S)
    finally:
        for proc in procs.values():
            stop_process(proc, grace_s=10.0)
        autopilot.close()
        camera.close()
    return summarise(minutes, warmup_min * 60.0, rate_hz, camera.sent, autopilot.latencies,
                     memory, died, {name: exceptions(out / f'{name}.log') for name in procs},
                     t0)


def growth(samples: list[tuple[float, float]], warmup_s: float) -> tuple[float, float, float]:
    """Return (RSS after the warm-up, at the end, growth) in MB, medians of WINDOW_S each."""
    after = [mb for t, mb in samples if warmup_s <= t < warmup_s + WINDOW_S]
    end_t = samples[-1][0] if samples else 0.0
    last = [mb for t, mb in samples if t > end_t - WINDOW_S]
    if not after or not last:
        return float('nan'), float('nan'), float('nan')
    a, b = float(np.median(after)), float(np.median(last))
    return a, b, b - a


def summarise(minutes, warmup_s, rate_hz, sent, latencies, memory, died, errors, t0) -> dict:
    """Return the soak's numbers as a dict (MB, ms, counts)."""
    lat = np.array([ms for t, ms in latencies if t - t0 >= warmup_s])
    out = {'minutes': minutes, 'warmup_min': warmup_s / 60.0, 'rate_hz': rate_hz,
           'frames_sent': sent, 'targets_received': len(latencies),
           'latency_median_ms': round(float(np.median(lat)), 1) if lat.size else None,
           'latency_p95_ms': round(float(np.percentile(lat, 95)), 1) if lat.size else None,
           'latency_p99_ms': round(float(np.percentile(lat, 99)), 1) if lat.size else None,
           'exceptions': sum(errors.values()), 'exceptions_by_process': errors, 'died': died}
    for name, samples in memory.items():
        a, b, g = growth(samples, warmup_s)
        out[f'{name}_rss_mb'] = [round(a, 1), round(b, 1)]
        out[f'{name}_rss_growth_mb'] = round(g, 2)
    ok = (out['latency_median_ms'] is not None
          and out['latency_p99_ms'] <= 2.0 * out['latency_median_ms'])
    out['p99_within_2x_median'] = bool(ok)
    out['growth_within_5_mb'] = all(out[f'{n}_rss_growth_mb'] <= 5.0 for n in memory)
    return out


def table(r: dict) -> str:
    """Return the result as the Markdown row of docs/BENCHMARKS.md's soak table."""
    return ('| {minutes:g} min ({warmup_min:g} warm-up) | {frames_sent} / {targets_received} | '
            '{n0} -> {n1} MB ({ng:+.2f}) | {b0} -> {b1} MB ({bg:+.2f}) | {latency_median_ms} / '
            '{latency_p95_ms} / {latency_p99_ms} ms | {exceptions} |').format(
        **r, n0=r['node_rss_mb'][0], n1=r['node_rss_mb'][1], ng=r['node_rss_growth_mb'],
        b0=r['bridge_rss_mb'][0], b1=r['bridge_rss_mb'][1], bg=r['bridge_rss_growth_mb'])


def section(r: dict) -> str:
    """Return the soak's section of docs/BENCHMARKS.md."""
    met = [('resident memory growth after warm-up <= 5 MB', r['growth_within_5_mb']),
           ('latency p99 <= 2x median', r['p99_within_2x_median']),
           ('0 exceptions, no process died', r['exceptions'] == 0 and not r['died'])]
    return '\n'.join([
        '## Soak: node and bridge for an hour (issue 18)', '',
        machine_line(), '',
        f'`python bench/soak_benchmark.py --minutes {r["minutes"]:g}`: {r["rate_hz"]:g} Hz '
        '640x480 mono8 through the installed node and bridge (processes, the shipped Fast DDS '
        "profile) to a MAVLink peer; latency = image stamp to the LANDING_TARGET's arrival, "
        'wall clock; memory = VmRSS, medians of 30 s after the warm-up and at the end.', '',
        '| run | frames sent / targets received | node RSS | bridge RSS | latency median / p95 '
        '/ p99 | exceptions |', '| --- | --- | --- | --- | --- | --- |', table(r), '',
        *[f'- {what}: {verdict(ok)}' for what, ok in met]])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--minutes', type=float, default=60.0, help='length of the run')
    p.add_argument('--warmup', type=float, default=None, metavar='MIN',
                   help='minutes before memory and latency count (default: 10 %% of the run, '
                        'at most 5)')
    p.add_argument('--rate', type=float, default=30.0, help='camera frames per second')
    p.add_argument('--logs', type=Path, default=Path('out/soak'),
                   help="the processes' logs and soak.json")
    add_output_arguments(p)
    args = p.parse_args(argv)
    if args.minutes <= 0 or args.rate <= 0:
        p.error('--minutes and --rate must be > 0')
    warmup = min(5.0, 0.1 * args.minutes) if args.warmup is None else args.warmup
    if not 0 <= warmup * 60.0 + 2 * WINDOW_S <= args.minutes * 60.0:
        p.error('the warm-up and two 30 s windows must fit in the run')
    result = soak(args.minutes, warmup, args.rate, args.logs)
    (args.logs / 'soak.json').write_text(json.dumps(result, indent=2))
    publish(args, 'soak', section(result), result)
    return 0 if (result['exceptions'] == 0 and not result['died']
                 and result['p99_within_2x_median'] and result['growth_within_5_mb']) else 1


if __name__ == '__main__':
    sys.exit(main())
