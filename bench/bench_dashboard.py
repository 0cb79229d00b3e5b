"""Dashboard benchmark: 50 UAVs at 10 Hz telemetry, the live page in headless Chromium.

Prints one JSON object; every figure carries its budget and ``ratio`` (figure / budget,
<= 1 is within budget):

* ``web_cpu_share``: of the ground station's CPU over ``--window`` wall seconds of
  flight, the share spent on the web side (building the dashboard frames on the
  station's thread, plus the whole web-server thread: encoding, the event streams),
  from the ground's own ``/api/stats``; the reference is the same process's CPU over
  the same window (budget 10 %). ``--clients`` pages are connected.
* ``apply_ms``: in the browser, the time to apply each frame (fold + redraw of every
  layer that changed + the side panels), p50 / p99 / max over the window (budget 50 ms
  each); beside it ``first_draw_ms``, the page's first full draw (a load, not an update).
* the load itself, so that the figures above are read against it: telemetry messages
  per UAV per wall second received by the ground (10 Hz) and frames per second the page
  applied.

* the machine's noise, as the reference of the apply times: in the same page, a timer
  every 10 ms records how late it fires (p99 / max, ms) over the window: a frame's apply
  time includes any such stall of the browser's main thread.

``--agents`` (50) real ``uav-agent`` processes with their simulators at speedup 1 fly the
synthetic mission of bench_fleet (one UAV per 10 PoIs). In the field the agents run on
the UAVs, not beside the ground station; here 100 agent and simulator processes share
the 2 cores with the ground and the browser, so they run at ``--agents-nice`` (10): the
ground and the browser get the CPU first, as on a machine of their own. Runs outside the
test suite: ``python bench/bench_dashboard.py [--agents 50] [--window 20] [--clients 1]
[--agents-nice 10]``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "integration"))

from bench_fleet import Proc, _agents, _wait_until, fleet_mission, ratio, stop_all
from browser_support import chromium, page_model

from uavcov.ground.local_fleet import free_loopback_port

CPU_SHARE_BUDGET = 0.10
APPLY_BUDGET_MS = 50.0


def _stats(url: str) -> dict[str, Any]:
    with urllib.request.urlopen(url + "api/stats", timeout=10) as resp:
        doc: dict[str, Any] = json.loads(resp.read())
        return doc


_PROBE_JS = """
const late = [];
let due = performance.now() + 10;
window.uavcovProbe = late;
setInterval(() => { const now = performance.now(); late.push(now - due); due = now + 10; }, 10);
"""


def bench(n: int, window_s: float, clients: int, work: Path,
          agents_nice: int = 10) -> dict[str, Any]:
    mission = work / "mission.toml"
    fleet_mission(n, mission)
    port, http = free_loopback_port(), free_loopback_port()
    url = f"http://127.0.0.1:{http}/"
    agents = _agents(n, port, work, 1.0, nice=agents_nice)
    gs: Proc | None = None
    try:
        with (work / "ground.log").open("wb") as log:
            gs = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
                       f"tcp/127.0.0.1:{port}", "--state-dir", str(work / "state"),
                       "--no-figure", "--takeoff-stagger", "0", "--altitude-separation",
                       "1", "--status-interval", "5", "--http", f"127.0.0.1:{http}"],
                      work, log)
            gs.wait_count("dashboard: ", 1, 120.0)
            gs.wait_count("-> flying", n, 300.0)
            with contextlib.ExitStack() as stack:
                drivers = [stack.enter_context(chromium()) for _ in range(clients)]
                for d in drivers:
                    d.get(url)
                deadline = time.monotonic() + 60.0
                while not all(page_model(d).get("frames", 0) > 4 for d in drivers):
                    if time.monotonic() > deadline:
                        raise RuntimeError("the page shows no frames")
                    time.sleep(0.2)  # polling the page: a condition check
                for d in drivers:
                    d.execute_script("window.uavcov.stats.applyMs = [];"
                                     "window.uavcov.stats.frames = 0;" + _PROBE_JS)
                s0, t0 = _stats(url), time.time()
                _wait_until(gs, t0 + window_s)
                s1, t1 = _stats(url), time.time()
                pages = [page_model(d) for d in drivers]
                probe = np.array([ms for d in drivers
                                  for ms in d.execute_script("return window.uavcovProbe;")],
                                 dtype=float)
    finally:
        if gs is not None:
            gs.stop()
        stop_all(agents)
    web = (s1["frame_build_cpu_s"] - s0["frame_build_cpu_s"]) + \
        (s1["web_thread_cpu_s"] - s0["web_thread_cpu_s"])
    total = s1["process_cpu_s"] - s0["process_cpu_s"]
    share = web / total if total > 0 else float("nan")
    applied = np.array([ms for p in pages for ms in p["applyMs"]], dtype=float)
    rows = [json.loads(line) for line in (work / "state" / "telemetry.jsonl").open()]
    in_window = [r for r in rows if t0 <= r["rx_unix_s"] <= t1]
    hz = len(in_window) / max(1, len({r["uav"] for r in in_window})) / (t1 - t0)
    return {
        "agents": n, "agents_nice": agents_nice, "window_s": round(t1 - t0, 2),
        "clients": clients,
        "telemetry_hz_per_uav": round(hz, 2),
        "ground_cpu_s": round(total, 3), "web_cpu_s": round(web, 3),
        "frame_build_cpu_s": round(s1["frame_build_cpu_s"] - s0["frame_build_cpu_s"], 3),
        "frames_pushed_per_s": round((s1["frames"] - s0["frames"]) / (t1 - t0), 2),
        "web_cpu_share": round(share, 4), "budget_web_cpu_share": CPU_SHARE_BUDGET,
        "ratio_web_cpu_share": ratio(share, CPU_SHARE_BUDGET),
        "page_frames_per_s": round(sum(p["frames"] for p in pages) / clients / (t1 - t0), 2),
        "apply_ms_p50": round(float(np.percentile(applied, 50)), 2),
        "apply_ms_p99": round(float(np.percentile(applied, 99)), 2),
        "apply_ms_max": round(float(applied.max()), 2), "budget_apply_ms": APPLY_BUDGET_MS,
        "first_draw_ms": round(max(ms for p in pages for ms in p["resetMs"]), 2),
        "ratio_apply_max": ratio(float(applied.max()), APPLY_BUDGET_MS),
        "page_timer_late_ms_p99": round(float(np.percentile(probe, 99)), 2),
        "page_timer_late_ms_max": round(float(probe.max()), 2),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=50)
    p.add_argument("--window", type=float, default=20.0, help="measured window, wall s")
    p.add_argument("--clients", type=int, default=1, help="browser pages connected")
    p.add_argument("--agents-nice", type=int, default=10,
                   help="niceness of the agents and their simulators (10)")
    p.add_argument("--keep", type=Path, help="keep the run's folder here")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="uavcov-bench-dash-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        print(json.dumps(bench(args.agents, args.window, args.clients, work,
                               args.agents_nice), indent=2))


if __name__ == "__main__":
    main()
