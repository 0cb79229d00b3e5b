"""Processes for the fleet integration tests: a child process whose stdout lines are
collected (wait for one with a deadline), a small two-UAV mission, and the commands that
start a ground station or an agent on loopback."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

SPEEDUP = "60"
MISSION_TOML = """\
version = 1
name = "fleet-small"
seed = 5

[frame]
coordinates = "local"
origin_lat_deg = 45.0
origin_lon_deg = 7.6

[region]
outer = [[0.0, 0.0], [500.0, 0.0], [500.0, 400.0], [0.0, 400.0]]

[[no_fly]]
name = "mast"
polygon = [[200.0, 150.0], [260.0, 150.0], [260.0, 210.0], [200.0, 210.0]]

[base]
position = [-40.0, -40.0]

[sensor]
footprint = "circle:70"

[meshing]
pois = 12
max_iterations = 30

[routing]
ga = "paper"

[[uav]]
id = 1
speed_mps = 10.0
endurance_s = 1500.0
altitude_m = 30.0

[[uav]]
id = 2
speed_mps = 10.0
endurance_s = 1500.0
altitude_m = 30.0
"""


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
          speedup: str = SPEEDUP) -> Proc:
    p = Proc(["-m", "uavcov.onboard", "--id", str(uav), "--connect",
              f"tcp/127.0.0.1:{port}", "--speedup", speedup, "--timeout", "150"],
             tmp_path, tmp_path / f"agent-{uav}.err")
    procs.append(p)
    return p
