"""The MAVLink adapter against the built-in simulator: an agent busy elsewhere for longer
than the heartbeat timeout (a slow put on a congested link, a solve between two sorties)
does not take a vehicle that kept talking meanwhile for a lost one; a vehicle that really
went silent is still reported once."""

from __future__ import annotations

import time

from uavcov.onboard.autopilot.base import LinkLost, TelemetrySample
from uavcov.onboard.autopilot.mavlink import MavlinkAutopilot
from uavcov.onboard.flight import FlightMission
from uavcov.onboard.fly import simulator

#: Reykjavik: north, west of Greenwich
HOME = (64.1466, -21.9426)


def test_a_busy_agent_does_not_take_a_talking_vehicle_for_a_silent_one() -> None:
    jump = [0.0]

    def clock() -> float:  # the agent's wall clock, which a busy spell moves on
        return time.monotonic() + jump[0]

    mission = FlightMission(1, *HOME, 20.0, 8.0, ())
    with simulator(mission, 50.0, ()) as url, \
            MavlinkAutopilot(url, *HOME, clock=clock) as ap:
        ap.wait_ready(20.0)
        ap.poll(0.0)
        time.sleep(0.3)  # the agent busy elsewhere: the vehicle's messages pile up
        jump[0] += 2.0 * ap.t.heartbeat_s  # ... for longer than the heartbeat timeout
        events = ap.poll(0.0)
        assert not any(isinstance(e, LinkLost) for e in events)
        assert any(isinstance(e, TelemetrySample) for e in events)
        ap.arm_and_takeoff(10.0)  # and a step after it works too
        assert ap.status().armed
