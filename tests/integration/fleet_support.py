"""Processes for the fleet integration tests: a child process whose stdout lines are
collected (wait for one with a deadline), a small two-UAV mission, and the commands that
start a ground station or an agent on loopback."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uavcov.common.argv import option

SPEEDUP = "60"


def mission_toml(name: str, *, seed: int, outer_m: tuple[float, float],
                 base_m: tuple[float, float], footprint_m: float, pois: int, uavs: int,
                 no_fly: tuple[tuple[float, float, float, float], ...] = (),
                 origin: tuple[float, float] = (-33.45, -70.66), speed_mps: float = 10.0,
                 endurance_s: float = 1500.0, altitude_m: float = 30.0) -> str:
    """A mission file: the rectangle (0, 0)-``outer_m`` (m, local frame at ``origin``
    lat/lon deg), rectangular no-fly zones (e0, n0, e1, n1), the base at ``base_m``, a
    circular footprint of radius ``footprint_m``, ``uavs`` identical UAVs 1..N. The
    default origin is Santiago de Chile (south and west: every sign negative); tests that
    start their own vehicles pick other places, so the suite flies all over the globe."""
    w, h = outer_m
    zones = "".join(
        f'[[no_fly]]\nname = "zone-{k}"\n'
        f"polygon = [[{e0}, {n0}], [{e1}, {n0}], [{e1}, {n1}], [{e0}, {n1}]]\n\n"
        for k, (e0, n0, e1, n1) in enumerate(no_fly, start=1))
    fleet = "".join(f"[[uav]]\nid = {i}\nspeed_mps = {speed_mps}\n"
                    f"endurance_s = {endurance_s}\naltitude_m = {altitude_m}\n\n"
                    for i in range(1, uavs + 1))
    return (f'version = 1\nname = "{name}"\nseed = {seed}\n\n'
            f'[frame]\ncoordinates = "local"\norigin_lat_deg = {origin[0]}\n'
            f"origin_lon_deg = {origin[1]}\n\n"
            f"[region]\nouter = [[0.0, 0.0], [{w}, 0.0], [{w}, {h}], [0.0, {h}]]\n\n"
            f"{zones}[base]\nposition = [{base_m[0]}, {base_m[1]}]\n\n"
            f'[sensor]\nfootprint = "circle:{footprint_m:g}"\n\n'
            f"[meshing]\npois = {pois}\nmax_iterations = 30\n\n"
            f'[routing]\nga = "paper"\n\n{fleet}')


#: the small two-UAV mission most fleet tests fly: 12 PoIs around a no-fly "mast"
MISSION_TOML = mission_toml("fleet-small", seed=5, outer_m=(500.0, 400.0),
                            base_m=(-40.0, -40.0), footprint_m=70.0, pois=12, uavs=2,
                            no_fly=((200.0, 150.0, 260.0, 210.0),))


class Proc:
    """A child process whose stdout lines are collected; ``wait_for`` a line with a deadline."""

    def __init__(self, args: list[str], cwd: Path, log: Path) -> None:
        self._log = log.open("wb")
        # its own process group: killing it (killpg) takes its simulator child along
        self.proc = subprocess.Popen([sys.executable, "-u", *args], cwd=cwd,
                                     start_new_session=True,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=self._log, text=True)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, pred: Callable[[str], bool], timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if pred(line):
                        return line
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and seen == len(self.lines)):
                    raise AssertionError("no such line; output so far:\n" +
                                         "\n".join(self.lines))
                self._cond.wait(min(left, 0.5))

    def finish(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            output = "\n".join(self.lines)
            raise AssertionError(f"did not finish in time; output:\n{output}") from None

    def kill_group(self) -> None:
        """SIGKILL the process and its children (an agent and its simulator: a UAV lost)."""
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        """Terminate (then kill) the process, then anything left in its group."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self._log.close()


def ground(procs: list[Proc], tmp_path: Path, mission: Path, port: int,
           *extra: str) -> Proc:
    p = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
              f"tcp/127.0.0.1:{port}", "--state-dir", str(tmp_path / "state"),
              "--timeout", "150", "--no-figure", "--status-interval", "2", *extra],
             tmp_path, tmp_path / "ground.err")
    procs.append(p)
    return p


def agent(procs: list[Proc], tmp_path: Path, uav: int, port: int,
          speedup: str = SPEEDUP, autopilot: str = "ardupilot") -> Proc:
    """UAV ``uav``'s agent with its built-in simulator of that ``autopilot`` personality."""
    personality = [] if autopilot == "ardupilot" else [
        option("sim-arg", option("autopilot", autopilot))]
    p = Proc(["-m", "uavcov.onboard", "--id", str(uav), "--connect",
              f"tcp/127.0.0.1:{port}", "--speedup", speedup, "--timeout", "150",
              *personality],
             tmp_path, tmp_path / f"agent-{uav}.err")
    procs.append(p)
    return p


def wait_for_file_line(path: Path, pred: Callable[[str], bool], timeout_s: float,
                       alive: Callable[[], bool] = lambda: True) -> str:
    """The first line of the file at ``path`` (a child's stderr log, still being written)
    satisfying ``pred``; AssertionError with the file's text after ``timeout_s`` or once
    ``alive()`` is False and no such line came."""
    deadline = time.monotonic() + timeout_s
    done = 0  # complete lines already checked
    while True:
        text = path.read_text(encoding="utf-8", errors="replace") if path.exists() else ""
        lines = text.split("\n")[:-1]  # the last one may be half written
        for line in lines[done:]:
            if pred(line):
                return line
        done = len(lines)
        running = alive()
        if time.monotonic() > deadline or not running:
            raise AssertionError(f"no such line in {path}:\n{text}")
        time.sleep(0.02)  # polling a file: a condition check, not a readiness sleep


def uav_sim(procs: list[Proc], tmp_path: Path, name: str, home: tuple[float, float],
            speedup: str, *extra: str) -> tuple[Proc, str]:
    """A separately started ``uav-sim`` (a vehicle that outlives its agent) at ``home``
    (lat_deg, lon_deg); its MAVLink URL once it printed its ready line."""
    p = Proc(["-m", "uavcov.onboard.sim", option("listen", "udp:127.0.0.1:0"),
              option("speedup", speedup), option("home", f"{home[0]},{home[1]},0"), *extra],
             tmp_path, tmp_path / f"{name}.err")
    procs.append(p)
    ready = p.wait_for(lambda line: line.startswith("{"), 30)
    return p, str(json.loads(ready)["listen"])


def report(tmp_path: Path) -> dict[str, Any]:
    """The ground's report.json in ``tmp_path / "state"``."""
    doc: dict[str, Any] = json.loads((tmp_path / "state" / "report.json").read_text())
    return doc


def assert_small_mission_complete(tmp_path: Path, gs: Proc,
                                  agents: list[Proc]) -> dict[str, Any]:
    """The ground and every agent exit 0 and :data:`MISSION_TOML`'s 12 PoIs were all
    visited, each UAV ``done`` with every PoI it was given; the report."""
    assert gs.finish(150) == 0, "\n".join(gs.lines)
    doc = report(tmp_path)
    assert doc["complete"]
    assert doc["pois_visited"] == doc["pois"] == 12
    for row in doc["uavs"]:
        assert row["state"] == "done"
        assert row["pois_visited"] == row["pois_assigned"] > 0
    for p in agents:
        assert p.finish(30) == 0, "\n".join(p.lines)
    return doc
