"""Flight benchmark: the agent and the built-in simulator against issue 4's budgets.

Prints one JSON object; every figure carries its budget and ``ratio`` (figure / budget for
a ceiling, budget / figure for a floor, so a ratio <= 1 is within budget for both):

* ``plan``: the 1-UAV, 20-PoI mission flown (planned with ``ground-station plan``; its
  tour is sized to 3.5-4.5 km);
* ``cpu_1x``: ``uav-agent fly --speedup 1`` on the built-in simulator; CPU (utime +
  stime from /proc, or psutil if installed) of the agent and its simulator child together
  over a fixed wall window that starts when the mission is started (AUTO), as % of one
  core, against 15 %; the ground phase (connected -> AUTO) is reported beside it. The
  agent is then stopped with SIGINT (it sends RTL and stops its simulator);
* ``speedup_50x``: the whole tour at ``--speedup 50``, median of ``--repeats`` (3) runs by
  wall time (every run's wall time in ``runs_wall_s``): wall seconds from starting the
  agent to its exit 0, against 10 s, and the simulated seconds per wall second achieved
  (the simulator's own clock at its end over that wall time, start-up included), against
  50; ``keeps_up`` beside them: the simulator's lateness (how many wall ms after its due
  time its loop serviced a scheduled stream message: p99 and max, from its ``uav-sim
  stopped`` log line) against one 10 Hz interval at 50x (2 ms), and the cruise wall time
  (AUTO -> every PoI visited) against the ideal (that path at cruise speed / 50);
  ``wall_floor_s`` is the simulated flight time / 50, the wall time of a perfect 50x run;
* ``speedup_50x_12mps``: the same tour and figures with the UAV at 12 m/s (the plan's
  ``speed_mps`` and the simulator's ``--speed-mps``; a typical survey speed): issue 4's
  "4 km tour in under 10 s wall at 50x" needs a flight of under 500 simulated s, which
  10 m/s cruise cannot reach once the climb to 40 m, the corners (2.5 m/s^2) and the
  ArduCopter-like landing (1.5 m/s, 0.5 m/s below 10 m) are added (its floor is
  reported), and 12 m/s does;
* ``filter_step``: :meth:`PositionFilter.update` (position and velocity fused, as the
  agent does) over 10,000 samples of a noisy 10 Hz track, mean microseconds, against
  200 us;
* ``telemetry``: with ``fly --telemetry FILE``, records per vehicle second while airborne
  (armed, above 1 m) in the 50x flight, against 10 Hz; without it, the simulator's
  GLOBAL_POSITION_INT stream measured with raw pymavlink over 5 vehicle seconds (this
  stream is measured in every run as ``sim_position_stream``).

Runs outside the test suite (``python bench/bench_flight.py``, with uavcov importable).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import select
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

from uavcov.onboard.fly import stop_process

CPU_BUDGET_PCT = 15.0
WALL_BUDGET_S = 10.0
SPEEDUP = 50.0
FILTER_BUDGET_US = 200.0
TELEMETRY_BUDGET_HZ = 10.0
TOUR_RANGE_M = (3500.0, 4500.0)

#: The integration test's mission (tests/integration/test_fly.py) scaled by 1.35, so the
#: tour is about 3.9 km instead of 2.9 km; 20 PoIs, the paper's GA, one UAV at 10 m/s.
MISSION_TOML = """\
version = 1
name = "bench-flight-20"
seed = 3

[frame]
coordinates = "local"
origin_lat_deg = 45.0
origin_lon_deg = 7.6

[region]
outer = [[0.0, 0.0], [810.0, 0.0], [810.0, 675.0], [0.0, 675.0]]

[[no_fly]]
name = "mast"
polygon = [[337.5, 270.0], [445.5, 270.0], [445.5, 378.0], [337.5, 378.0]]

[base]
position = [-67.5, -67.5]

[sensor]
footprint = "circle:95"

[meshing]
pois = 20
max_iterations = 30

[routing]
ga = "paper"

[[uav]]
id = 1
speed_mps = 10.0
endurance_s = 1500.0
altitude_m = 40.0
"""

SIM_STOPPED = re.compile(r"uav-sim stopped.*sim_s=([0-9.]+)")
SIM_LATE = re.compile(r"uav-sim stopped.*late_p99_ms=([0-9.]+) late_max_ms=([0-9.]+)"
                      r" late_events=([0-9]+)")
FAST_SPEED_MPS = 12.0
#: one interval of a 10 Hz stream at 50x, wall ms: a loop later than that drops behind
LATE_BUDGET_MS = 1000.0 / 10.0 / SPEEDUP
_EARTH_RADIUS_M = 6_371_008.8


def _ceiling(value: float, budget: float) -> float:
    return round(value / budget, 3)


def _floor(value: float, budget: float) -> float:
    return round(budget / value, 3) if value > 0 else float("inf")


# ----------------------------------------------------------------------------- processes


class Agent:
    """A running ``uav-agent`` whose stdout lines are collected with their wall times."""

    def __init__(self, args: list[str], cwd: Path, stderr: IO[bytes]) -> None:
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "uavcov.onboard", *args], cwd=cwd,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=stderr, text=True)
        self.lines: list[tuple[float, str]] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append((time.monotonic() - self.started, line.rstrip("\n")))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_line(self, words: str, timeout_s: float) -> float:
        """Wall seconds since start at which a stdout line containing ``words`` came."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for t, line in self.lines:
                    if words in line:
                        return t
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    raise RuntimeError(f"agent: no {words!r} line in {timeout_s:.0f} s; "
                                       f"output: {[ln for _, ln in self.lines][-5:]}")
                self._cond.wait(min(left, 0.5))

    def line_time(self, words: str) -> float | None:
        with self._cond:
            return next((t for t, line in self.lines if words in line), None)

    def finish(self, timeout_s: float) -> int:
        rc = self.proc.wait(timeout=timeout_s)
        self._reader.join(timeout=5)
        return rc

    def stop(self) -> int:
        """SIGINT (the agent sends RTL and stops its simulator), SIGTERM, then SIGKILL."""
        for sig, wait_s in ((signal.SIGINT, 15.0), (signal.SIGTERM, 5.0),
                            (signal.SIGKILL, 5.0)):
            if self.proc.poll() is not None:
                break
            self.proc.send_signal(sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=wait_s)
        return self.finish(5.0)


def _children(pid: int) -> list[int]:
    """Direct children of ``pid`` (the agent's simulator), from /proc."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rpartition(")")[2].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


_TICK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float | None:
    """utime + stime of ``pid`` in seconds (psutil if installed, else /proc); None if gone."""
    try:
        import psutil  # type: ignore[import-untyped, unused-ignore]

        try:
            t = psutil.Process(pid).cpu_times()
            return float(t.user + t.system)
        except psutil.Error:
            return None
    except ImportError:
        pass
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return None
    # after the command name: state is field 3, utime 14 and stime 15 (1-based, man proc)
    return (int(fields[11]) + int(fields[12])) / _TICK


def _tree_cpu_s(pids: list[int]) -> dict[int, float]:
    return {pid: cpu for pid in pids if (cpu := _cpu_s(pid)) is not None}


def _help_has_telemetry() -> bool:
    r = subprocess.run([sys.executable, "-m", "uavcov.onboard", "--id", "1", "fly", "--help"],
                       capture_output=True, text=True, timeout=60, check=False)
    return "--telemetry" in r.stdout


# ----------------------------------------------------------------------------- the plan


def make_plan(folder: Path) -> dict[str, Any]:
    (folder / "mission.toml").write_text(MISSION_TOML, encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "uavcov.ground", "plan", "mission.toml",
                        "--out", "out"], cwd=folder, capture_output=True, text=True,
                       timeout=300, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"ground-station plan failed ({r.returncode}): {r.stderr}")
    plan = folder / "out" / "plan.json"
    doc = json.loads(plan.read_text(encoding="utf-8"))
    uav = doc["uavs"][0]
    length = float(uav["tour"]["length_m"])
    lo, hi = TOUR_RANGE_M
    return {"path": str(plan), "uavs": len(doc["uavs"]), "pois": len(uav["poi_ids"]),
            "waypoints": len(uav["tour"]["waypoints"]), "tour_length_m": round(length, 1),
            "tour_length_in_range": lo <= length <= hi, "range_m": list(TOUR_RANGE_M),
            "speed_mps": float(uav["speed_mps"]), "altitude_m": float(uav["altitude_m"]),
            "cruise_m": round(length - _last_leg_m(doc), 1)}


def _last_leg_m(doc: dict[str, Any]) -> float:
    """Length of the tour's last leg, last waypoint -> base (m, haversine): flown after
    the last PoI, so outside the cruise (AUTO -> every PoI) window."""
    base = doc["mission"]["base"]
    last = doc["uavs"][0]["tour"]["waypoints"][-1]
    la1, lo1, la2, lo2 = map(math.radians, (base["lat_deg"], base["lon_deg"],
                                            last["lat_deg"], last["lon_deg"]))
    h = math.sin((la2 - la1) / 2) ** 2 + \
        math.cos(la1) * math.cos(la2) * math.sin((lo2 - lo1) / 2) ** 2
    return 2 * _EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(h)))


def plan_at_speed(plan: Path, speed_mps: float) -> Path:
    """A copy of ``plan`` whose UAV flies at ``speed_mps`` (the same tour)."""
    doc = json.loads(plan.read_text(encoding="utf-8"))
    doc["uavs"][0]["speed_mps"] = speed_mps
    out = plan.with_name(f"plan-{speed_mps:g}mps.json")
    out.write_text(json.dumps(doc), encoding="utf-8")
    return out


# ----------------------------------------------------------------------------- telemetry


def _telemetry_rate(path: Path) -> dict[str, Any]:
    """Records per vehicle second while airborne (armed and above 1 m) in a JSON Lines file."""
    records = []
    for line in path.read_text(encoding="utf-8").splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            rec = json.loads(line)
            if isinstance(rec, dict):
                records.append(rec)
    times = [float(r["t_s"]) for r in records
             if r.get("armed") is True and float(r.get("alt_m", 0.0)) > 1.0 and "t_s" in r]
    out: dict[str, Any] = {"records": len(records), "airborne_records": len(times)}
    if len(times) < 2 or times[-1] <= times[0]:
        out["error"] = "fewer than 2 airborne records"
        return out
    span = times[-1] - times[0]
    gaps = np.diff(np.asarray(times))
    out.update(airborne_vehicle_s=round(span, 2),
               hz=round((len(times) - 1) / span, 2),
               max_gap_vehicle_s=round(float(gaps.max()), 3),
               armed_vehicle_s=round(max(float(r["t_s"]) for r in records if r.get("armed"))
                                     - min(float(r["t_s"]) for r in records
                                           if r.get("armed")), 2))
    return out


def sim_position_stream(vehicle_s: float = 5.0, speedup: float = 1.0) -> dict[str, Any]:
    """GLOBAL_POSITION_INT per vehicle second from a fresh simulator, with raw pymavlink,
    after asking for 10 Hz with MAV_CMD_SET_MESSAGE_INTERVAL (as the agent does)."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    ml: Any = mavutil.mavlink
    proc = subprocess.Popen(
        [sys.executable, "-m", "uavcov.onboard.sim", "--listen", "udp:127.0.0.1:0",
         "--speedup", repr(speedup), "--log-level", "warning"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
    conn: Any = None
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], 20.0)
        if not ready:
            raise RuntimeError("simulator: no ready line in 20 s")
        url = str(json.loads(proc.stdout.readline())["listen"])
        host_port = url.partition(":")[2]
        conn = mavutil.mavlink_connection(f"udpout:{host_port}", source_system=255,
                                          source_component=190)
        conn.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        if hb is None:
            raise RuntimeError("simulator: no HEARTBEAT")
        target = (hb.get_srcSystem(), hb.get_srcComponent())
        conn.mav.command_long_send(*target, ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e5, 0, 0, 0, 0, 0)
        conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
        stamps: list[float] = []
        last_hb = time.monotonic()
        wall_limit = time.monotonic() + vehicle_s / speedup + 10.0
        while time.monotonic() < wall_limit:
            if time.monotonic() - last_hb >= 1.0:
                last_hb = time.monotonic()
                conn.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
            if msg is None:
                continue
            t = msg.time_boot_ms / 1000.0
            stamps.append(t)
            if t - stamps[0] >= vehicle_s:
                break
    finally:
        if conn is not None:
            conn.close()
        stop_process(proc)
    # the first message may come before the interval took effect: skip it
    stamps = stamps[1:]
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
    hz = (len(stamps) - 1) / span if span > 0 else 0.0
    return {"speedup": speedup, "vehicle_s": round(span, 2), "messages": len(stamps),
            "hz": round(hz, 2), "budget_hz": TELEMETRY_BUDGET_HZ,
            "ratio": _floor(hz, TELEMETRY_BUDGET_HZ)}


# ----------------------------------------------------------------------------- flights


def cpu_1x(plan: Path, window_s: float, telemetry: Path | None) -> dict[str, Any]:
    extra = ["--telemetry", str(telemetry)] if telemetry is not None else []
    with tempfile.TemporaryFile() as err:
        agent = Agent(["--id", "1", "fly", str(plan), "--speedup", "1", *extra],
                      plan.parent, err)
        try:
            agent.wait_line("connected to", 60)
            sims = _children(agent.proc.pid)
            pids = [agent.proc.pid, *sims]
            at_connect = _tree_cpu_s(pids), time.monotonic()
            agent.wait_line("mission started (AUTO)", 180)
            at_auto = _tree_cpu_s(pids), time.monotonic()
            time.sleep(window_s)
            at_end = _tree_cpu_s(pids), time.monotonic()
            seen = [line for _, line in agent.lines]
        finally:
            rc = agent.stop()
        err.seek(0)
        tail = err.read().decode(errors="replace").splitlines()[-3:]

    def pct(a: tuple[dict[int, float], float], b: tuple[dict[int, float], float]) -> float:
        cpu = sum(b[0].get(p, a[0].get(p, 0.0)) - a[0].get(p, 0.0) for p in pids)
        return 100.0 * cpu / (b[1] - a[1])

    def per_process(a: tuple[dict[int, float], float],
                    b: tuple[dict[int, float], float]) -> dict[str, float]:
        names = {agent.proc.pid: "agent"} | {p: f"simulator_{p}" for p in sims}
        return {names[p]: round(100.0 * (b[0].get(p, 0.0) - a[0].get(p, 0.0))
                                / (b[1] - a[1]), 2) for p in pids}

    cruise = pct(at_auto, at_end)
    return {
        "cpu_pct_of_one_core": round(cruise, 2), "budget_pct": CPU_BUDGET_PCT,
        "ratio": _ceiling(cruise, CPU_BUDGET_PCT),
        "window": "AUTO (cruise) for a fixed wall window",
        "window_wall_s": round(at_end[1] - at_auto[1], 2),
        "per_process_pct": per_process(at_auto, at_end),
        "ground_phase_cpu_pct": round(pct(at_connect, at_auto), 2),
        "ground_phase_wall_s": round(at_auto[1] - at_connect[1], 2),
        "simulator_found": bool(sims),
        "pois_visited_in_window": sum("visited: id" in ln for ln in seen),
        "stopped_with": "SIGINT", "exit_status_after_stop": rc, "stderr_tail": tail,
    }


def fly_50x(plan: Path, telemetry: Path | None, timeout_s: float, *, cruise_m: float,
            speed_mps: float, sim_speed_mps: float | None = None) -> dict[str, Any]:
    """The whole tour at 50x; ``sim_speed_mps`` sets the simulator's cruise speed (its
    default, 10 m/s, when None)."""
    extra = ["--telemetry", str(telemetry)] if telemetry is not None else []
    if sim_speed_mps is not None:
        extra.append(f"--sim-arg=--speed-mps={sim_speed_mps!r}")
    with tempfile.TemporaryFile() as err:
        agent = Agent(["--id", "1", "fly", str(plan), "--speedup", repr(SPEEDUP),
                       "--timeout", repr(timeout_s), "--sim-arg=--log-level=info", *extra],
                      plan.parent, err)
        try:
            rc = agent.finish(timeout_s + 30.0)
        except subprocess.TimeoutExpired:
            rc = agent.stop()
        wall = time.monotonic() - agent.started
        err.seek(0)
        stderr = err.read().decode(errors="replace")
    stopped = SIM_STOPPED.findall(stderr)
    sim_s = float(stopped[-1]) if stopped else None
    lines = [ln for _, ln in agent.lines]
    phases = {name: agent.line_time(words) for name, words in (
        ("simulator_ready", "simulator ready"), ("connected", "connected to"),
        ("uploaded", "uploaded mission"), ("ready_to_arm", "ready to arm"),
        ("armed", "armed, taking off"), ("took_off", "took off"),
        ("auto", "mission started (AUTO)"), ("every_poi", "every PoI visited"),
        ("landed", "landed and disarmed"))}
    achieved = sim_s / wall if sim_s is not None else None
    out: dict[str, Any] = {
        "exit_status": rc, "wall_s": round(wall, 2), "budget_wall_s": WALL_BUDGET_S,
        "ratio_wall": _ceiling(wall, WALL_BUDGET_S),
        "simulated_s": sim_s,
        # the least wall time any agent could fly this flight in at exactly 50x
        "wall_floor_s": None if sim_s is None else round(sim_s / SPEEDUP, 2),
        "sim_s_per_wall_s": None if achieved is None else round(achieved, 2),
        "budget_speedup": SPEEDUP,
        "ratio_speedup": None if achieved is None else _floor(achieved, SPEEDUP),
        "wall_at_s": {k: None if v is None else round(v, 2) for k, v in phases.items()},
        "pois_visited": sum("visited: id" in ln for ln in lines),
        "last_line": lines[-1] if lines else None,
    }
    ready, landed = phases["simulator_ready"], phases["landed"]
    if sim_s is not None and ready is not None:
        # the speedup the simulator held while running, start-ups excluded: its clock runs
        # from its ready line (UDP) to its stop, and the agent reads that line once its own
        # imports are done, up to a few tenths of a second later (so this can exceed 50)
        out["sim_s_per_wall_s_while_running"] = round(sim_s / (wall - ready), 2)
    if phases["armed"] is not None and landed is not None:
        out["wall_armed_to_landed_s"] = round(landed - phases["armed"], 2)
    out["keeps_up"] = _keeps_up(stderr, phases, cruise_m, speed_mps)
    if rc != 0:
        out["stderr_tail"] = stderr.splitlines()[-5:]
    return out


def fly_50x_median(repeats: int, **kwargs: Any) -> dict[str, Any]:
    """:func:`fly_50x` ``repeats`` times: the figures of the median run (by wall time),
    with every run's wall time beside them (a 2-core machine's noise is tenths of a s)."""
    runs = [fly_50x(**kwargs) for _ in range(repeats)]
    runs.sort(key=lambda r: r["wall_s"])
    median = dict(runs[len(runs) // 2])
    median["runs_wall_s"] = [r["wall_s"] for r in runs]
    median["runs_failed"] = sum(r["exit_status"] != 0 for r in runs)
    return median


def _keeps_up(stderr: str, phases: dict[str, float | None], cruise_m: float,
              speed_mps: float) -> dict[str, Any]:
    """The simulator's lateness behind its wall-clock schedule, and the cruise wall time."""
    out: dict[str, Any] = {}
    late = SIM_LATE.findall(stderr)
    if late:
        p99, worst, events = float(late[-1][0]), float(late[-1][1]), int(late[-1][2])
        out.update(sim_late_p99_ms=p99, sim_late_max_ms=worst, sim_late_events=events,
                   budget_late_ms=LATE_BUDGET_MS,
                   ratio_late_p99=_ceiling(p99, LATE_BUDGET_MS))
    else:
        out["sim_late"] = "no late_p99_ms in the simulator's stop line"
    auto, every = phases["auto"], phases["every_poi"]
    ideal = cruise_m / speed_mps / SPEEDUP
    out.update(cruise_m=cruise_m, speed_mps=speed_mps, cruise_ideal_wall_s=round(ideal, 2))
    if auto is not None and every is not None:
        wall = every - auto
        out.update(cruise_wall_s=round(wall, 2), ratio_cruise=_ceiling(wall, ideal))
    return out


# ----------------------------------------------------------------------------- the filter


def filter_step(samples: int = 10_000) -> dict[str, Any]:
    from uavcov.onboard.estimation import DEFAULT_SETTINGS, FilterSettings, PositionFilter

    settings: FilterSettings = DEFAULT_SETTINGS
    with contextlib.suppress(ImportError):
        from uavcov.onboard.fly import telemetry_filter

        settings = telemetry_filter()
    rng = np.random.default_rng(1)
    t = np.arange(samples) * 0.1 + rng.uniform(-0.01, 0.01, samples)
    heading = np.cumsum(rng.normal(0.0, 0.05, samples))
    vel = np.stack([10 * np.cos(heading), 10 * np.sin(heading), np.zeros(samples)], axis=1)
    pos = np.cumsum(vel * 0.1, axis=0) + np.array([0.0, 0.0, 40.0])
    z_pos = pos + rng.normal(0.0, 0.5, pos.shape)
    z_vel = vel + rng.normal(0.0, 0.3, vel.shape)
    pos_l, vel_l = z_pos.tolist(), z_vel.tolist()

    def run(with_velocity: bool) -> list[float]:
        f = PositionFilter(settings)
        times = []
        for k in range(samples):
            t0 = time.perf_counter_ns()
            f.update(float(t[k]), pos_l[k], vel_l[k] if with_velocity else None)
            times.append((time.perf_counter_ns() - t0) / 1000.0)
        return times[1:]  # the first call initialises

    run(True)  # warm-up
    both, pos_only = run(True), run(False)
    mean = statistics.fmean(both)
    return {"samples": samples, "fused": "position + velocity (as the agent)",
            "mean_us": round(mean, 1), "median_us": round(statistics.median(both), 1),
            "p99_us": round(float(np.percentile(both, 99)), 1),
            "budget_us": FILTER_BUDGET_US, "ratio": _ceiling(mean, FILTER_BUDGET_US),
            "position_only_mean_us": round(statistics.fmean(pos_only), 1)}


# ----------------------------------------------------------------------------- main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--window", type=float, default=20.0,
                    help="CPU window at 1x, wall seconds (20)")
    ap.add_argument("--skip-1x", action="store_true", help="leave out the 1x CPU run")
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs of each 50x flight; the median is reported (3)")
    args = ap.parse_args()
    started = time.monotonic()
    result: dict[str, Any] = {"bench": "flight", "python": sys.version.split()[0],
                              "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="bench-flight-") as tmp:
        folder = Path(tmp)
        result["plan"] = make_plan(folder)
        plan = Path(result["plan"]["path"])
        has_telemetry = _help_has_telemetry()
        result["fly_has_telemetry_flag"] = has_telemetry
        tel_50 = folder / "telemetry-50x.jsonl" if has_telemetry else None
        tel_1 = folder / "telemetry-1x.jsonl" if has_telemetry else None
        cruise_m = float(result["plan"]["cruise_m"])
        result["speedup_50x"] = fly_50x_median(
            args.repeats, plan=plan, telemetry=tel_50, timeout_s=120.0, cruise_m=cruise_m,
            speed_mps=float(result["plan"]["speed_mps"]))
        tel_fast = folder / "telemetry-50x-12mps.jsonl" if has_telemetry else None
        result["speedup_50x_12mps"] = fly_50x_median(
            args.repeats, plan=plan_at_speed(plan, FAST_SPEED_MPS), telemetry=tel_fast,
            timeout_s=120.0, cruise_m=cruise_m, speed_mps=FAST_SPEED_MPS,
            sim_speed_mps=FAST_SPEED_MPS)
        if not args.skip_1x:
            result["cpu_1x"] = cpu_1x(plan, args.window, tel_1)
        result["filter_step"] = filter_step()
        stream = sim_position_stream()
        result["sim_position_stream"] = stream
        if tel_50 is not None and tel_50.exists():
            rate = _telemetry_rate(tel_50)
            tel: dict[str, Any] = {"source": "uav-agent fly --telemetry, 50x flight", **rate}
            if "hz" in rate:
                tel.update(budget_hz=TELEMETRY_BUDGET_HZ,
                           ratio=_floor(rate["hz"], TELEMETRY_BUDGET_HZ))
            if tel_1 is not None and tel_1.exists():
                tel["at_1x"] = _telemetry_rate(tel_1)
            result["telemetry"] = tel
        else:
            result["telemetry"] = {"source": "simulator GLOBAL_POSITION_INT, raw pymavlink "
                                             "(fly has no --telemetry)", **stream}
    result["plan"].pop("path")
    result["bench_wall_s"] = round(time.monotonic() - started, 1)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
