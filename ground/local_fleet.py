"""The local fleet: one ``uav-agent`` process per UAV (each starts its own built-in
simulated quadcopter), connected to this ground station over loopback Zenoh.

Agents are started with :mod:`subprocess` (fork + exec), never by forking this process,
which has a Zenoh session open. Their output goes to ``agents/uav-<id>.log`` under the
state folder, their on-disk outboxes (what they could not deliver while out of contact) to
``agents/store/``; :meth:`LocalFleet.stop` ends them (SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from uavcov.common.argv import option
from uavcov.common.errors import InputError
from uavcov.common.mission import EnergySettings

__all__ = ["AUTOPILOTS", "LocalFleet", "autopilot_list", "free_loopback_port",
           "simulator_args"]

#: the built-in simulator's personalities (``uav-sim --autopilot``)
AUTOPILOTS = ("ardupilot", "px4")


def autopilot_list(text: str) -> tuple[str, ...]:
    """``--autopilot``'s comma-separated personalities; InputError naming a bad one."""
    names = tuple(n.strip().lower() for n in text.split(","))
    for name in names:
        if name not in AUTOPILOTS:
            raise InputError("command line", "--autopilot",
                             f"{name!r} is not an autopilot: expected "
                             f"{' or '.join(AUTOPILOTS)}, or a comma-separated list of them")
    return names


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def simulator_args(energy: EnergySettings | None, swap_after_s: float | None) -> list[str]:
    """The agents' ``--sim-arg`` flags that make their built-in simulators drain their
    batteries by the mission's energy model, in its wind (docs/energy.md, "The
    simulator's battery"), and swap a landed UAV's battery after ``swap_after_s``
    simulated seconds (None: never; the operator's ``battery-swapped`` then)."""
    out: list[str] = []
    if energy is not None:
        from uavcov.common.planning.energy import wind_enu_mps

        m = energy.model
        east, north = (float(v) for v in wind_enu_mps(m))
        for flag, value in (("battery-wh", m.battery_wh), ("p-hover-w", m.p_hover_w),
                            ("p-cruise-w", m.p_cruise_w), ("cruise-mps", m.cruise_mps),
                            ("climb-j-per-m", m.climb_j_per_m),
                            ("descent-fraction", m.descent_fraction)):
            out.append(option("sim-arg", option(flag, f"{value:.9g}")))
        out.append(option("sim-arg", option("wind", f"{east:.6g},{north:.6g}")))
    if swap_after_s is not None:
        out.append(option("sim-arg", option("swap-after-s", f"{swap_after_s:g}")))
    return out


@dataclass
class LocalFleet:
    """Agents for ``uav_ids`` connecting to ``connect`` (a Zenoh endpoint)."""

    uav_ids: Sequence[int]
    connect: str
    log_dir: Path
    namespace: str = "uavcov"
    speedup: float = 1.0
    extra_args: Sequence[str] = ()
    #: the simulators' personalities, dealt out to ``uav_ids`` in turn (() = ArduPilot)
    autopilots: Sequence[str] = ()
    procs: dict[int, subprocess.Popen[bytes]] = field(default_factory=dict)

    def autopilot(self, uav: int) -> str:
        """The personality of UAV ``uav``'s simulator."""
        if not self.autopilots:
            return AUTOPILOTS[0]
        return self.autopilots[list(self.uav_ids).index(uav) % len(self.autopilots)]

    def command(self, uav: int) -> list[str]:
        """The agent's argv (every value ``--name=value``, see :mod:`uavcov.common.argv`)."""
        return [sys.executable, "-m", "uavcov.onboard", option("id", uav),
                option("connect", self.connect), option("namespace", self.namespace),
                option("speedup", f"{self.speedup:g}"), option("log-format", "json"),
                option("store-dir", self.log_dir / "store"), *self.extra_args,
                *self._personality_args(uav)]

    def _personality_args(self, uav: int) -> list[str]:
        """``--sim-arg=--autopilot=NAME`` unless UAV ``uav``'s is the default, ArduPilot."""
        name = self.autopilot(uav)
        return [] if name == AUTOPILOTS[0] else [option("sim-arg", option("autopilot", name))]

    def start(self) -> None:
        """Start every agent (returns at once; readiness is their liveliness token)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for uav in self.uav_ids:
            with (self.log_dir / f"uav-{uav}.log").open("wb") as logf:
                self.procs[uav] = subprocess.Popen(self.command(uav), stdin=subprocess.DEVNULL,
                                                   stdout=logf, stderr=subprocess.STDOUT)

    def exit_statuses(self) -> dict[int, int | None]:
        """Each agent's exit status, None while it runs."""
        return {uav: p.poll() for uav, p in self.procs.items()}

    def stop(self, grace_s: float = 10.0) -> dict[int, int]:
        """Wait up to ``grace_s`` for the agents to exit on their own, then terminate
        (and kill) the rest; their exit statuses."""
        import time

        deadline = time.monotonic() + grace_s
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        return {uav: int(p.returncode) for uav, p in self.procs.items()}
