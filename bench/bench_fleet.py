"""Fleet benchmark: the Zenoh ground station and agents against issue 5's budgets.

Prints one JSON object; every figure carries its budget and ``ratio`` (figure / budget,
<= 1 is within budget):

* ``start_to_tours``: scenario 2 (4 UAVs, 80 PoIs). 4 ``uav-agent`` processes are started
  first and are up (each logged its first attempt to reach the ground); then
  ``ground-station start`` is started, and the wall time from its launch to the 4th
  "tour" line on its stdout is measured (planning, Zenoh, assignments, onboard GA and
  the tours back included), median of ``--repeats`` runs, against 1.5 s. The same
  machine's ``ground-station plan`` time (planning alone, no network) is the reference.
* ``fleet_50``: ``--agents`` (50) agents with their simulators at speedup 1 on a
  synthetic mission with one UAV per 10 PoIs; wall time from the ground's start to every
  tour back (15 s), then over ``--window`` seconds of flight starting 2 s after the last
  UAV took off (the start-up burst of 50 simulators excluded): telemetry messages per UAV per
  wall second (10 Hz), messages lost (gaps in the agents' 10 Hz vehicle-time sequence)
  and the p99 latency from the agent's ``sent_unix_s`` to the ground's receive time in
  telemetry.jsonl (20 ms). Beside it, the machine's own scheduling noise as a
  reference: :func:`wakeup_probe` run for 10 s before the fleet starts (idle) and, in
  its own process, over the window.

Runs outside the test suite: ``python bench/bench_fleet.py [--agents 50] [--repeats 3]``;
``--keep DIR`` keeps each run's folder (the ground's state folder and ``ground.log``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Any

import numpy as np

from uavcov.ground.local_fleet import free_loopback_port

START_BUDGET_S = 1.5
FLEET_BUDGET_S = 15.0
TELEMETRY_HZ = 10.0
LATENCY_BUDGET_MS = 20.0
PROBE_SLEEP_S = 0.005

SCENARIO = Path(__file__).resolve().parents[1] / "ground" / "scenarios" / \
    "paper_scenario_2.toml"


def ratio(value: float, budget: float) -> float:
    return round(value / budget, 3)


class Proc:
    """A child process in its own process group; its stdout lines are kept with their
    wall arrival times."""

    def __init__(self, args: list[str], cwd: Path, err: IO[bytes] | int,
                 nice: int = 0) -> None:
        self.t0 = time.monotonic()
        niced = ["nice", "-n", str(nice)] if nice else []  # nice execs: the same pid
        self.proc = subprocess.Popen([*niced, sys.executable, "-u", *args], cwd=cwd,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=err, text=True, start_new_session=True)
        self.lines: list[tuple[float, str]] = []
        self.cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self.cond:
                self.lines.append((time.monotonic(), line.rstrip("\n")))
                self.cond.notify_all()
        with self.cond:
            self.cond.notify_all()

    def wait_count(self, needle: str, count: int, timeout_s: float) -> float:
        """Wall time (monotonic) of the ``count``-th line containing ``needle``."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while True:
                hits = [t for t, line in self.lines if needle in line]
                if len(hits) >= count:
                    return hits[count - 1]
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    tail = "\n".join(line for _, line in self.lines[-30:])
                    raise RuntimeError(f"only {len(hits)} of {count} {needle!r} lines:\n{tail}")
                self.cond.wait(min(left, 0.5))

    def stop(self) -> None:
        """SIGTERM its process group; SIGKILL it if still there after 10 s."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


def stop_all(procs: list[Proc]) -> None:
    """SIGTERM every process first, then wait for each (not one after another)."""
    for p in procs:
        if p.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.proc.pid, signal.SIGTERM)
    for p in procs:
        p.stop()


def _agents(n: int, port: int, cwd: Path, speedup: float, nice: int = 0) -> list[Proc]:
    """``n`` agents (at ``nice``, their simulators too), returned once each is up: it
    logged its first attempt to reach the (not yet started) ground router."""
    agents = [Proc(["-m", "uavcov.onboard", "--id", str(i), "--connect",
                    f"tcp/127.0.0.1:{port}", "--speedup", f"{speedup:g}",
                    "--log-format", "json"], cwd, subprocess.STDOUT, nice=nice)
              for i in range(1, n + 1)]
    for a in agents:
        a.wait_count("no zenoh router yet", 1, 60.0 + 2.0 * n)
    return agents


def bench_start_to_tours(repeats: int, work: Path) -> dict[str, Any]:
    walls, plans = [], []
    for r in range(repeats):
        port = free_loopback_port()
        run_dir = work / f"start-{r}"
        run_dir.mkdir()
        agents = _agents(4, port, run_dir, 50.0)
        gs: Proc | None = None
        try:
            gs = Proc(["-m", "uavcov.ground", "start", str(SCENARIO), "--listen",
                       f"tcp/127.0.0.1:{port}", "--state-dir", str(run_dir / "state"),
                       "--no-figure"], run_dir, subprocess.DEVNULL)
            t_last = gs.wait_count(" tour: ", 4, 60.0)
            walls.append(t_last - gs.t0)
        finally:
            if gs is not None:
                gs.stop()
            for a in agents:
                a.stop()
        t0 = time.monotonic()
        subprocess.run([sys.executable, "-m", "uavcov.ground", "plan", str(SCENARIO),
                        "--out", str(run_dir / "plan"), "--no-figure"], check=True,
                       capture_output=True)
        plans.append(time.monotonic() - t0)
    median = statistics.median(walls)
    return {"runs": [round(w, 3) for w in walls], "median_s": round(median, 3),
            "budget_s": START_BUDGET_S, "ratio": ratio(median, START_BUDGET_S),
            "reference_plan_only_median_s": round(statistics.median(plans), 3),
            "network_overhead_ratio": round(median / statistics.median(plans), 3)}


def fleet_mission(n: int, path: Path) -> None:
    side = 300.0 * np.sqrt(n)
    uavs = "\n".join(f"[[uav]]\nid = {i}\nspeed_mps = 8.0\nendurance_s = 3000.0\n"
                     f"altitude_m = 30.0\n" for i in range(1, n + 1))
    path.write_text(f"""version = 1
name = "fleet-{n}"
seed = 1
[frame]
coordinates = "local"
origin_lat_deg = 45.0
origin_lon_deg = 7.6
[region]
outer = [[0.0, 0.0], [{side}, 0.0], [{side}, {side}], [0.0, {side}]]
[base]
position = [{side / 2}, {side / 2}]
[sensor]
footprint = "circle:80"
[meshing]
pois = {10 * n}
max_iterations = 20
[allocation]
mode = "kmeans"
[routing]
ga = "paper"
{uavs}""")


def _fly_fleet(n: int, mission: Path, port: int, state: Path, run_dir: Path,
               window_s: float, agents: list[Proc], ground_log: IO[bytes],
               noise: dict[str, Any]) -> tuple[float, tuple[float, float]]:
    """Start the ground station on the ``agents``' mission; once the steady window has
    passed, the wall s from its start to every tour back and that window (Unix s); the
    :func:`wakeup_probe` figures of a probe process run over the window go to ``noise``.
    Stops every process."""
    gs: Proc | None = None
    try:
        gs = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
                   f"tcp/127.0.0.1:{port}", "--state-dir", str(state), "--no-figure",
                   "--takeoff-stagger", "0", "--altitude-separation", "1",
                   "--status-interval", "1"], run_dir, ground_log)
        t_tours = gs.wait_count(" tour: ", n, 300.0) - gs.t0
        t_fly = gs.wait_count("-> flying", n, 300.0)
        wall_offset = time.time() - time.monotonic()
        # the steady window: every UAV airborne, start-up bursts over
        window = (t_fly + 2.0 + wall_offset, t_fly + 2.0 + window_s + wall_offset)
        _wait_until(gs, window[0])
        probe = subprocess.Popen([sys.executable, __file__, "--probe", repr(window_s)],
                                 stdout=subprocess.PIPE, text=True)
        _wait_until(gs, window[1])
        probe_out, _ = probe.communicate(timeout=window_s + 30.0)
        noise.update(json.loads(probe_out))
    finally:
        if gs is not None:
            gs.stop()
        stop_all(agents)
    return t_tours, window


def _wait_until(proc: Proc, unix_s: float) -> None:
    while time.time() < unix_s:
        with proc.cond:
            proc.cond.wait(min(0.5, max(0.0, unix_s - time.time())))


def wakeup_probe(duration_s: float) -> dict[str, Any]:
    """The machine's scheduling noise: one thread sleeping 5 ms at a time for
    ``duration_s``; how late it wakes (ms): p50, p99, max, and the share of wake-ups later
    than the latency budget. A message from agent to ground needs several such wake-ups
    (the agent's Zenoh tx thread, the ground's rx thread, its Python callback thread)."""
    late: list[float] = []
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        t = time.perf_counter()
        time.sleep(PROBE_SLEEP_S)
        late.append(1000.0 * (time.perf_counter() - t - PROBE_SLEEP_S))
    a = np.array(late)
    return {"wakeups": len(late), "late_p50_ms": round(float(np.percentile(a, 50)), 3),
            "late_p99_ms": round(float(np.percentile(a, 99)), 2),
            "late_max_ms": round(float(a.max()), 1),
            "share_late_over_budget": round(float(np.mean(a > LATENCY_BUDGET_MS)), 4)}


def bench_fleet(n: int, window_s: float, work: Path) -> dict[str, Any]:
    run_dir = work / f"fleet-{n}"
    run_dir.mkdir()
    mission = run_dir / "mission.toml"
    fleet_mission(n, mission)
    idle = wakeup_probe(min(window_s, 10.0))  # the machine before the fleet starts
    port = free_loopback_port()
    agents = _agents(n, port, run_dir, 1.0)
    state = run_dir / "state"
    loaded: dict[str, Any] = {}
    with (run_dir / "ground.log").open("wb") as ground_log:
        t_tours, window = _fly_fleet(n, mission, port, state, run_dir, window_s, agents,
                                     ground_log, loaded)
    rows = [r for r in (json.loads(line) for line in (state / "telemetry.jsonl").open())
            if window[0] <= r["rx_unix_s"] <= window[1]]
    by_uav: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        by_uav.setdefault(r["uav"], []).append(r)
    latencies, rates, lost = [], [], 0
    for msgs in by_uav.values():
        msgs.sort(key=lambda m: m["t_s"])
        ts = np.array([m["t_s"] for m in msgs])
        airborne = ts[-1] - ts[0] if len(ts) > 1 else 0.0
        gaps = np.diff(ts)
        lost += int(np.sum(np.maximum(0, np.round(gaps / 0.1) - 1)))
        rates.append(len(ts) / airborne if airborne > 0 else 0.0)
    for r in rows:
        if "rx_unix_s" in r:
            latencies.append(1000.0 * (r["rx_unix_s"] - r["sent_unix_s"]))
    p99 = float(np.percentile(latencies, 99)) if latencies else float("nan")
    return {
        "agents": n, "tours_back_s": round(t_tours, 2), "budget_tours_s": FLEET_BUDGET_S,
        "ratio_tours": ratio(t_tours, FLEET_BUDGET_S),
        "uavs_reporting": len(by_uav), "messages": len(rows),
        "telemetry_hz_min": round(min(rates), 2) if rates else 0.0,
        "telemetry_hz_median": round(statistics.median(rates), 2) if rates else 0.0,
        "budget_hz": TELEMETRY_HZ, "lost_messages": lost,
        "latency_p50_ms": round(float(np.percentile(latencies, 50)), 2) if latencies else None,
        "latency_p99_ms": round(p99, 2), "budget_latency_ms": LATENCY_BUDGET_MS,
        "ratio_latency": ratio(p99, LATENCY_BUDGET_MS),
        "share_latency_over_budget": round(float(np.mean(np.array(latencies)
                                                         > LATENCY_BUDGET_MS)), 4)
        if latencies else None,
        "wakeup_noise_idle": idle, "wakeup_noise_during_window": loaded,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--agents", type=int, default=50)
    p.add_argument("--window", type=float, default=20.0, help="telemetry window, wall s")
    p.add_argument("--skip-fleet", action="store_true")
    p.add_argument("--skip-start", action="store_true")
    p.add_argument("--keep", type=Path, help="keep the runs' folders here")
    p.add_argument("--probe", type=float, help=argparse.SUPPRESS)  # the wake-up probe child
    args = p.parse_args()
    if args.probe is not None:
        print(json.dumps(wakeup_probe(args.probe)))
        return
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        work = Path(tmp) if args.keep is None else args.keep
        work.mkdir(parents=True, exist_ok=True)
        out: dict[str, Any] = {"bench": "fleet", "cpus": os.cpu_count()}
        if not args.skip_start:
            out["start_to_tours"] = bench_start_to_tours(args.repeats, work)
        if not args.skip_fleet:
            out["fleet"] = bench_fleet(args.agents, args.window, work)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
