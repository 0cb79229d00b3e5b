"""The built-in simulated quadcopter: behaves on the wire like an ArduCopter over MAVLink 2.

``model`` is the pure kinematic model and vehicle state machine, ``mavlink_server`` the
I/O shell over pymavlink, ``cli`` the ``uav-sim`` entry point.
"""

from __future__ import annotations

from uavcov.onboard.sim.model import Faults, Mode, SimConfig, Vehicle

__all__ = ["Faults", "Mode", "SimConfig", "Vehicle"]
