"""Fly a written plan locally: one ``uav-agent fly`` process per UAV, each with its own
built-in simulated quadcopter, all at once (the shell of ``ground-station demo``).

Until the Zenoh ground station exists, this is the fullest local mission: the agents
upload their tours over MAVLink to separate simulator processes and fly them; the ground
side only starts them, waits, and summarises what each one reported.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

__all__ = ["UavFlight", "fly_plan_locally"]


@dataclass(frozen=True)
class UavFlight:
    """How one UAV's flight ended: exit status (0 = every PoI reached, landed, disarmed),
    PoIs in its tour, wall seconds, and the agent's log file."""

    uav: int
    exit_status: int
    pois: int
    seconds: float
    log: Path


def fly_plan_locally(plan_json: Path, *, speedup: float, timeout_s: float) -> list[UavFlight]:
    """Start ``uav-agent --id N fly plan.json`` for every UAV of the plan and wait for all.

    Each agent's output goes to ``uav-N.flight.log`` beside the plan. An agent still
    running after ``timeout_s`` is terminated (status -1).
    """
    doc = json.loads(plan_json.read_text(encoding="utf-8"))
    out_dir = plan_json.parent
    started: list[tuple[int, int, subprocess.Popen[bytes], Path, float]] = []
    try:
        for uav in doc["uavs"]:
            log_path = out_dir / f"uav-{uav['id']}.flight.log"
            with log_path.open("wb") as log:
                cmd = [sys.executable, "-m", "uavcov.onboard", "--id", str(uav["id"]), "fly",
                       str(plan_json), "--speedup", f"{speedup:g}",
                       "--timeout", f"{timeout_s:g}"]
                proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
            started.append((int(uav["id"]), len(uav["poi_ids"]), proc, log_path,
                            time.monotonic()))
        deadline = time.monotonic() + timeout_s + 30.0

        def finish(entry: tuple[int, int, subprocess.Popen[bytes], Path, float]) -> UavFlight:
            uav_id, pois, proc, log_path, t0 = entry
            try:
                status = proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.terminate()
                proc.wait(timeout=10)
                status = -1
            return UavFlight(uav_id, status, pois, time.monotonic() - t0, log_path)

        # One waiting thread per agent, so that each flight's own end time is recorded.
        with ThreadPoolExecutor(max_workers=max(1, len(started))) as pool:
            return list(pool.map(finish, started))
    finally:
        for _, _, proc, _, _ in started:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
