"""The built-in simulated quadcopter: behaves on the wire like an ArduCopter over MAVLink 2,
or like PX4 v1.15+ (``uav-sim --autopilot=px4``).

``model`` is the pure kinematic model and vehicle state machine, ``personality`` what
differs on the wire per autopilot, ``mavlink_server`` the I/O shell over pymavlink,
``testing`` a fake link for driving the shell in-process, ``cli`` the ``uav-sim`` entry
point.
"""

from __future__ import annotations

from uavcov.onboard.sim.model import Faults, Mode, SimConfig, Vehicle

__all__ = ["Faults", "Mode", "SimConfig", "Vehicle"]
