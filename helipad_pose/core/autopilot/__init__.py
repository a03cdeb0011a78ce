# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What the autopilot is told, and what is known of it: no ROS import and no link here.

- :mod:`.landing_target`: the MAVLink ``LANDING_TARGET`` fields per autopilot profile, from the
  landing site's pose in the vehicle body frame (and, for PX4's local frame, the vehicle's).
- :mod:`.vehicle_state`: the vehicle's recent position and attitude, queried at an image time.
- :mod:`.clock_fit`: our clock as a line of the autopilot's boot clock, which that query maps
  the image time through.

:mod:`helipad_pose.ros.bridge` sends the messages and feeds the vehicle state.
"""

from .clock_fit import ClockFit
from .landing_target import landing_target_fields, PROFILES
from .vehicle_state import VehicleSample, VehicleState


__all__ = ['ClockFit', 'PROFILES', 'VehicleSample', 'VehicleState', 'landing_target_fields']
