"""What differs between autopilots on one MAVLink link: the internal :class:`Dialect` protocol.

The MAVLink adapter (:mod:`.mavlink`) is the link and the protocol every autopilot speaks
alike: the connection, the heartbeats both ways, the receive pump, stream requests,
``COMMAND_LONG`` with retries and the mission upload / verify / download transfer. What an
autopilot does its own way is a :class:`Dialect` (:mod:`.ardupilot`, :mod:`.px4`), chosen
from ``HEARTBEAT.autopilot`` of the vehicle's first heartbeat, never from a user flag:

* its flight modes: how ``custom_mode`` is named, how a mode is set;
* where the port's items stand on the wire (``home_items``: ArduPilot keeps its home at
  seq 0, PX4 has none), and how TAKEOFF / RTL items are encoded;
* the start (ArduCopter: GUIDED, arm, ``MAV_CMD_NAV_TAKEOFF``; PX4: arm,
  ``MAV_CMD_MISSION_START``), the pause and the return modes;
* the fence switch (ArduPilot ``MAV_CMD_DO_FENCE_ENABLE``; PX4 the ``GF_ACTION``
  parameter);
* the streams it is asked for.

A dialect does its I/O only through the small :class:`Link` the adapter hands it. No
pymavlink here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Protocol

from .base import MissionItem, VehicleEvent, VehicleStatus
from .mavlink_items import WireItem

__all__ = ["Dialect", "Link", "port_seq", "wire_seq"]


class Link(Protocol):
    """What a dialect may use of the MAVLink adapter. Every call raises
    :class:`~.base.AutopilotError` naming ``step`` (and the link, if it is lost)."""

    def command(self, step: str, command: int, *params: float) -> None:
        """COMMAND_LONG until ACKed; raises naming the MAV_RESULT and the vehicle's words."""

    def send_command(self, command: int, *params: float) -> None:
        """One COMMAND_LONG, no ACK awaited (the link may be down)."""

    def send_set_mode(self, custom_mode: int) -> None:
        """The SET_MODE message (the older way to set a custom mode), no answer awaited."""

    def confirm(self, step: str, done: Callable[[], bool], why: str) -> None:
        """Receive until ``done()`` (HEARTBEAT confirmation); raises with ``why`` after
        the confirm timeout."""

    def status(self) -> VehicleStatus:
        """Armed, mode and landed state as last reported."""

    def read_param(self, step: str, name: str) -> float | None:
        """The value of parameter ``name`` (PARAM_REQUEST_READ -> PARAM_VALUE, the raw
        float as sent), None when the vehicle did not answer."""

    def report(self, event: VehicleEvent) -> None:
        """Give ``event`` to the next :meth:`~.base.Autopilot.poll`."""


class Dialect(Protocol):
    """One autopilot's ways (see the module docstring)."""

    #: "ArduPilot", "PX4": logs and messages
    name: str
    #: wire items before the port's ``items[0]``: the port's seq k is wire seq
    #: ``k - 1 + home_items``
    home_items: int
    #: the modes the port's steps select (as :meth:`mode_name` names them)
    mission_mode: str
    hold_mode: str
    return_modes: tuple[str, str]  # the return, and the landing if it is refused
    #: message id -> rate (Hz) asked for with MAV_CMD_SET_MESSAGE_INTERVAL
    streams_hz: Mapping[int, float]
    #: how often the agent's own GCS HEARTBEAT goes out (s)
    gcs_heartbeat_s: float

    def mode_name(self, custom_mode: int) -> str:
        """HEARTBEAT.custom_mode as the autopilot names the mode."""

    def mission_wire(self, items: Sequence[MissionItem],
                     position: tuple[float, float]) -> list[WireItem]:
        """The mission as uploaded: ``home_items`` items, then one per item;
        ``position`` (lat_deg, lon_deg) is the vehicle's latest (or home)."""

    def set_mode(self, link: Link, mode: str) -> None:
        """Select ``mode`` and confirm it by HEARTBEAT; raises naming ``set mode MODE``."""

    def send_mode_blind(self, link: Link, mode: str) -> None:
        """Ask once for ``mode``, nothing awaited (a silent link)."""

    def arm_and_takeoff(self, link: Link, alt_m: float) -> None:
        """Arm and take off towards ``alt_m`` (see :meth:`.base.Autopilot.arm_and_takeoff`)."""

    def enable_fence(self, link: Link, enabled: bool) -> None:
        """Switch the uploaded fence on or off, or say that the vehicle will not enforce
        it."""


def port_seq(dialect: Dialect, wire: int) -> int:
    """The port's seq of wire seq ``wire`` (ArduPilot: the same; PX4: + 1)."""
    return wire + 1 - dialect.home_items


def wire_seq(dialect: Dialect, port: int) -> int:
    """The wire seq of the port's seq ``port`` (ArduPilot: the same; PX4: - 1)."""
    return port - 1 + dialect.home_items
