# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Closed-loop precision landings with a real autopilot in software-in-the-loop.

The parts a flight is made of, each usable alone:

- :mod:`.world`: the vehicle's true pose, the pad's pose over time, the view geometry;
- :mod:`.camera`: the simulated camera (a frame source, paced and published on ROS);
- :mod:`.relay`: the companion link through a relay that times every LANDING_TARGET;
- :mod:`.events`: triggers at heights on the descent, the occlusion, hooks on the flight;
- :mod:`.ros_side`: this process's node (camera, ``/clock``, the bridge's diagnostics);
- :mod:`.autopilot`: what the flight asks of an autopilot driver; :mod:`.ardupilot` (with
  :mod:`.ardupilot_link`) for ArduCopter SITL, :mod:`.px4` (with :mod:`.px4_sitl` and
  :mod:`.px4_truth`) for PX4 SITL with SIH;
- :mod:`.flight`: the one flight script; :mod:`.report` and :mod:`.figures`: its record;
- :mod:`.fly_ardupilot` and :mod:`.fly_px4`: ``helipad-pose sim`` and ``sim-px4``.
"""

import os


os.environ.setdefault('MAVLINK20', '1')  # MAVLink 2 framing, before pymavlink is imported
