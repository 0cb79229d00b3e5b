"""Link benchmark: the ground's view of each UAV through a slow, lossy link (issue 16).

A real ``ground-station start`` and ``--agents`` (3) real ``uav-agent`` processes with
their simulators at ``--speedup`` (1), the agents connected through the link cutter of
tests/integration/link_relay.py instead of the ground's port, twice in the same run:

* ``reference``: the relay without delay or loss;
* ``impaired``: ``--delay`` (0.2 s) on every chunk each way and ``--loss`` (5 %) of the
  chunks held ``--penalty`` (0.2 s, Linux's minimum TCP retransmission timeout) longer,
  with everything behind them on that connection (on TCP a lost segment is sent again,
  not lost: see link_relay.py).

Over ``--window`` wall seconds of flight (starting 2 s after the last UAV took off) it
reads the ground's own record (state/telemetry.jsonl, progress.jsonl):

* ``lag``: per telemetry message, the ground's receive time (``rx_unix_s``, stamped in its
  Zenoh callback) minus the agent's ``sent_unix_s`` (stamped as it puts the message). Both
  processes read the same host clock, so no clock offset enters; vehicle time would not do
  (the simulator's clock starts at its own boot, and in the field the vehicle's clock is not
  the ground's), and what happens before the put (MAVLink, the filter) is the agent's, not
  the link's;
* ``view_age``: the age of the ground's newest position of each UAV, sampled every 10 ms
  of the window: the lag plus the 0 to 0.1 s between two telemetry samples, and what a dropped
  or held-up sample adds. The target is on it: every UAV's median under 1 s;
* telemetry received against sent (the agents' 10 Hz vehicle-time sequence: a gap is a
  message that never arrived), and the progress messages missing from each agent's
  ``seq`` 1, 2, … over the whole run (reliable: none may be missing).

Prints one JSON object: ``reference`` and ``impaired`` with p50/p95 (ms), the target
``view_age_median_s`` (the worst UAV's, budget 1 s, ``ratio`` = figure / budget) and the
difference to the reference. ``python bench/bench_links.py [--agents 3] [--window 30]``;
``--keep DIR`` keeps the runs' folders.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "integration"))

from bench_fleet import Proc, _agents, _wait_until, fleet_mission, ratio, stop_all
from link_relay import LinkRelay

from uavcov.ground.local_fleet import free_loopback_port

VIEW_BUDGET_S = 1.0
TELEMETRY_PERIOD_S = 0.1
VIEW_STEP_S = 0.01


def _pct(values: np.ndarray, q: float) -> float:
    return round(float(np.percentile(values, q)), 1)


def _fly(n: int, speedup: float, window_s: float, delay_s: float, loss: float,
         penalty_s: float, seed: int, run_dir: Path) -> dict[str, Any]:
    """One fleet through the relay; the figures of its window."""
    run_dir.mkdir(parents=True)
    mission = run_dir / "mission.toml"
    fleet_mission(n, mission)
    port = free_loopback_port()
    state = run_dir / "state"
    with LinkRelay(port, seed=seed) as relay:
        relay.set_delay(delay_s)
        relay.set_loss(loss, penalty_s=penalty_s)
        agents = _agents(n, relay.port, run_dir, speedup)
        gs: Proc | None = None
        try:
            with (run_dir / "ground.log").open("wb") as ground_log:
                gs = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
                           f"tcp/127.0.0.1:{port}", "--state-dir", str(state),
                           "--no-figure", "--takeoff-stagger", "0",
                           "--altitude-separation", "1", "--status-interval", "1"],
                          run_dir, ground_log)
                t_tours = gs.wait_count(" tour: ", n, 300.0) - gs.t0
                t_fly = gs.wait_count("-> flying", n, 300.0)
                offset = time.time() - time.monotonic()
                window = (t_fly + 2.0 + offset, t_fly + 2.0 + window_s + offset)
                _wait_until(gs, window[1])
        finally:
            if gs is not None:
                gs.stop()
            stop_all(agents)
        stats = relay.stats()
    out = _figures(state, window)
    out.update({"tours_back_s": round(t_tours, 2), "relay_chunks": stats.chunks,
                "relay_lost_chunks": stats.lost_chunks,
                "relay_lost_fraction": round(stats.lost_chunks / max(1, stats.chunks), 4)})
    return out


def _figures(state: Path, window: tuple[float, float]) -> dict[str, Any]:
    rows = [json.loads(line) for line in (state / "telemetry.jsonl").open()]
    by_uav: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        by_uav.setdefault(int(r["uav"]), []).append(r)
    lags: list[float] = []
    ages: list[float] = []
    per_uav: dict[str, dict[str, Any]] = {}
    received = lost = 0
    instants = np.arange(window[0], window[1], VIEW_STEP_S)
    for uav, msgs in sorted(by_uav.items()):
        msgs.sort(key=lambda m: m["rx_unix_s"])
        rx = np.array([m["rx_unix_s"] for m in msgs])
        sent = np.array([m["sent_unix_s"] for m in msgs])
        inside = (rx >= window[0]) & (rx <= window[1])
        lag = rx[inside] - sent[inside]
        newest = np.maximum.accumulate(sent)  # the newest position the ground holds
        idx = np.searchsorted(rx, instants, side="right") - 1
        age = instants[idx >= 0] - newest[idx[idx >= 0]]
        ts = np.sort(np.array([m["t_s"] for m, keep in zip(msgs, inside, strict=True)
                               if keep]))
        missing = int(np.sum(np.maximum(0, np.round(np.diff(ts) / TELEMETRY_PERIOD_S) - 1)))
        received += len(ts)
        lost += missing
        lags += list(lag)
        ages += list(age)
        per_uav[str(uav)] = {
            "lag_p50_ms": _pct(1000.0 * lag, 50), "view_age_p50_ms": _pct(1000.0 * age, 50),
            "telemetry_received": len(ts), "telemetry_missing": missing,
            "telemetry_hz": round(len(ts) / (window[1] - window[0]), 2)}
    lag_ms, age_ms = 1000.0 * np.array(lags), 1000.0 * np.array(ages)
    progress_missing = _progress_missing(state / "progress.jsonl")
    return {
        "uavs": len(by_uav),
        "lag_p50_ms": _pct(lag_ms, 50), "lag_p95_ms": _pct(lag_ms, 95),
        "lag_max_ms": round(float(lag_ms.max()), 1),
        "view_age_p50_ms": _pct(age_ms, 50), "view_age_p95_ms": _pct(age_ms, 95),
        "view_age_median_s": round(max(u["view_age_p50_ms"] for u in per_uav.values())
                                   / 1000.0, 3),
        "telemetry_received": received, "telemetry_sent": received + lost,
        "telemetry_received_fraction": round(received / max(1, received + lost), 4),
        "telemetry_hz_min": min(u["telemetry_hz"] for u in per_uav.values()),
        "progress_messages": progress_missing[0], "progress_missing": progress_missing[1],
        "per_uav": per_uav,
    }


def _progress_missing(path: Path) -> tuple[int, int]:
    """Progress messages received, and those missing from each agent's seq 1, 2, ..."""
    seqs: dict[int, set[int]] = {}
    for line in path.open():
        r = json.loads(line)
        seqs.setdefault(int(r["uav"]), set()).add(int(r["seq"]))
    return (sum(len(s) for s in seqs.values()),
            sum(max(s) - len(s) for s in seqs.values()))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=3)
    p.add_argument("--speedup", type=float, default=1.0)
    p.add_argument("--window", type=float, default=30.0, help="telemetry window, wall s")
    p.add_argument("--delay", type=float, default=0.2, help="s, each way")
    p.add_argument("--loss", type=float, default=0.05, help="fraction of chunks")
    p.add_argument("--penalty", type=float, default=0.2, help="s a lost chunk waits more")
    p.add_argument("--seed", type=int, default=16)
    p.add_argument("--keep", type=Path, help="keep the runs' folders here")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-links-") as tmp:
        work = Path(tmp) if args.keep is None else args.keep
        work.mkdir(parents=True, exist_ok=True)
        ref = _fly(args.agents, args.speedup, args.window, 0.0, 0.0, args.penalty,
                   args.seed, work / "reference")
        bad = _fly(args.agents, args.speedup, args.window, args.delay, args.loss,
                   args.penalty, args.seed, work / "impaired")
    out = {
        "bench": "links", "cpus": os.cpu_count(),
        "config": {"agents": args.agents, "speedup": args.speedup, "window_s": args.window,
                   "delay_s": args.delay, "loss": args.loss, "penalty_s": args.penalty,
                   "seed": args.seed},
        "reference": ref, "impaired": bad,
        "view_age_median_s": bad["view_age_median_s"], "budget_s": VIEW_BUDGET_S,
        "ratio": ratio(bad["view_age_median_s"], VIEW_BUDGET_S),
        "impaired_minus_reference": {
            "lag_p50_ms": round(bad["lag_p50_ms"] - ref["lag_p50_ms"], 1),
            "lag_p95_ms": round(bad["lag_p95_ms"] - ref["lag_p95_ms"], 1),
            "view_age_p50_ms": round(bad["view_age_p50_ms"] - ref["view_age_p50_ms"], 1),
            "view_age_p95_ms": round(bad["view_age_p95_ms"] - ref["view_age_p95_ms"], 1)},
        "telemetry_rate_ratio": round(bad["telemetry_received_fraction"]
                                      / max(1e-9, ref["telemetry_received_fraction"]), 4),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
