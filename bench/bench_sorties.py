"""Sortie benchmark (issue 17): what the split costs the planner, and what it saves in the air.

Prints one JSON object, every figure beside a reference measured in the same run:

* ``overhead``: the paper's scenario 2 meshed into 2,000 PoIs (uavcov's default enhanced GA
  instead of the scenario's paper GA, which cannot route 500-PoI shares; the endurance
  raised so that the plain plan is not refused) is planned with
  ``ground.planner.plan_mission`` (``plain_s``, the reference); then
  :func:`~uavcov.common.planning.sorties.solve_sorties` splits every UAV's share into
  sorties exactly as the planner calls it, with the planned tour as ``giant_order``
  (``sorties_s``, the sum over the shares). Target: ``sorties_over_plain`` <= 0.2, in
  wall time and in this process's CPU time (``_cpu``: the same on a quiet machine, and
  steadier on a shared one, every stage being single-threaded);
* ``cases``: ``solve_sorties``'s mission time (the sorties' flight times plus a battery
  swap between two) against :func:`~uavcov.common.planning.sorties.naive_sorties`, the
  issue's reference (the same giant tour flown in order and cut where the battery runs
  out), on the scenario's shares from its base (outside the region) and from a pad in
  the middle of the share, with and without wind, with and without a camera hold; and on
  a 1 km square lattice of PoIs from a pad at its edge and at its centre. A Mavic 2-like
  quadcopter (docs/energy.md) with a smaller battery, so that every case takes 3 or more
  sorties. Target: ``ratio_all`` (the cases' mission times summed, ours over the naive
  cut's) <= 0.90; each case's ``ratio`` is reported too (docs/sorties.md).

Deterministic (the scenario's seed; the GA's tours; the lattice's fixed jitter), but for
the wall times.

Run: ``python bench/bench_sorties.py [--quick]`` (--quick: a 500-PoI scenario, a smoke run).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Point

from uavcov.common.mission import Mission, RoutingSettings
from uavcov.common.mission_file import load_mission
from uavcov.common.planning.energy import EnergyModel
from uavcov.common.planning.routing import solve_route
from uavcov.common.planning.sorties import SortiePlan, naive_sorties, solve_sorties
from uavcov.common.planning.tsp_kernels import warm_up
from uavcov.ground.plan_model import Plan
from uavcov.ground.planner import plan_mission

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_2 = ROOT / "ground" / "scenarios" / "paper_scenario_2.toml"
TARGET_OVERHEAD = 0.2
TARGET_RATIO = 0.90
SWAP_S = 120.0
HOLD_S = 2.0
ALT_M = 50.0
SPEED_MPS = 6.94  # the Mavic 2's measured cruise (25 km/h)


def mavic(battery_wh: float, wind_mps: float = 0.0) -> EnergyModel:
    """The Mavic 2 Pro of docs/energy.md with a ``battery_wh`` battery, in a wind from
    the west-south-west."""
    return EnergyModel(battery_wh=battery_wh, p_hover_w=122.7, p_cruise_w=114.8,
                       cruise_mps=6.94, reserve_fraction=0.25, climb_j_per_m=48.0,
                       descent_fraction=0.85, wind_mps=wind_mps, wind_from_deg=250.0)


def scenario(pois: int) -> Mission:
    """Scenario 2 meshed into ``pois`` PoIs, default routing, no endurance limit."""
    mission = load_mission(SCENARIO_2)
    return dataclasses.replace(
        mission, mesh=dataclasses.replace(mission.mesh, pois=pois), routing=RoutingSettings(),
        fleet=tuple(dataclasses.replace(u, endurance_s=1e7) for u in mission.fleet))


def _share_args(plan: Plan, j: int) -> dict[str, Any]:
    share = plan.shares[j]
    ids = list(share.poi_ids)
    return {"pois_m": plan.pois_m[ids], "poi_ids": ids,
            "no_fly": [z.polygon for z in plan.mission.no_fly],
            "routing": plan.mission.routing, "giant_order": share.tour.poi_order}


def bench_overhead(pois: int) -> tuple[dict[str, Any], Plan]:
    """Plain planning against the sortie split of every share, wall seconds."""
    mission = scenario(pois)
    t0, c0 = time.perf_counter(), time.process_time()
    plan = plan_mission(mission)
    plain_s, plain_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    rows = []
    t1, c1 = time.perf_counter(), time.process_time()
    for j in range(len(plan.shares)):
        args = _share_args(plan, j)
        s = solve_sorties(mission.base_m, rng=np.random.default_rng(j), model=mavic(40.0),
                          swap_s=SWAP_S, speed_mps=SPEED_MPS, alt_m=ALT_M, hold_s=None,
                          **args)
        rows.append({"uav": plan.shares[j].uav.id, "pois": len(args["poi_ids"]),
                     "sorties": s.count, "solve_s": s.solve_s})
    sorties_s, sorties_cpu_s = time.perf_counter() - t1, time.process_time() - c1
    return {"scenario": "paper-scenario-2", "pois": pois, "plain_s": plain_s,
            "plain_cpu_s": plain_cpu_s, "plain_timings_s": plan.timings_s,
            "sorties_s": sorties_s, "sorties_cpu_s": sorties_cpu_s,
            "sorties_over_plain": sorties_s / plain_s,
            "sorties_over_plain_cpu": sorties_cpu_s / plain_cpu_s, "shares": rows,
            "target": TARGET_OVERHEAD}, plan


def _compare(name: str, pad: Any, args: dict[str, Any], model: EnergyModel,
             hold_s: float | None) -> dict[str, Any]:
    kw: dict[str, Any] = {"model": model, "swap_s": SWAP_S, "speed_mps": SPEED_MPS,
                          "alt_m": ALT_M, "hold_s": hold_s, **args}
    ours: SortiePlan = solve_sorties(pad, rng=np.random.default_rng(0), **kw)
    naive: SortiePlan = naive_sorties(pad, rng=np.random.default_rng(0), **kw)
    return {"case": name, "pois": len(args["poi_ids"]), "battery_wh": model.battery_wh,
            "wind_mps": model.wind_mps, "hold_s": hold_s,
            "pad_m": [round(float(pad[0]), 1), round(float(pad[1]), 1)],
            "sorties": ours.count, "naive_sorties": naive.count,
            "mission_s": ours.mission_s, "naive_mission_s": naive.mission_s,
            "ratio": ours.mission_s / naive.mission_s, "solve_s": ours.solve_s,
            "max_energy_wh": max(ours.energy_wh), "usable_wh": model.usable_wh}


def _middle_pad(plan: Plan, j: int) -> tuple[float, float]:
    """The share's PoI nearest its centroid (a pad inside the share, off the no-fly zones)."""
    share = plan.shares[j]
    pts = plan.pois_m[list(share.poi_ids)]
    k = int(np.argmin(np.hypot(*(pts - np.asarray(share.centroid_m)).T)))
    pad = pts[k] + 1.0
    zones = [z.polygon for z in plan.mission.no_fly]
    if any(z.contains(Point(pad)) for z in zones):
        pad = pts[k]
    return float(pad[0]), float(pad[1])


def lattice() -> np.ndarray:
    """625 PoIs, 40 m apart on a 1 km square, jittered 3 m (fixed seed)."""
    xs, ys = np.meshgrid(np.arange(20.0, 1000.0, 40.0), np.arange(20.0, 1000.0, 40.0))
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    out: np.ndarray = pts + np.random.default_rng(1).normal(0.0, 3.0, pts.shape)
    return out


def bench_cases(plan: Plan, quick: bool) -> list[dict[str, Any]]:
    """solve_sorties against naive_sorties, case by case."""
    base = plan.mission.base_m
    rows = []
    # scenario 2's shares: from the base (outside the region) and from a pad inside
    for j in range(1 if quick else 2):
        args = _share_args(plan, j)
        uav = plan.shares[j].uav.id
        rows.append(_compare(f"scenario2-uav{uav}-base", base, args, mavic(40.0), None))
        rows.append(_compare(f"scenario2-uav{uav}-base-camera-wind4", base, args,
                             mavic(40.0, 4.0), HOLD_S))
        middle = _middle_pad(plan, j)
        rows.append(_compare(f"scenario2-uav{uav}-middle-camera", middle, args, mavic(30.0),
                             HOLD_S))
        rows.append(_compare(f"scenario2-uav{uav}-middle-wind3", middle, args,
                             mavic(20.0, 3.0), None))
    pts = lattice()
    ids = list(range(pts.shape[0]))
    for pad_name, pad in (("edge", (500.0, -50.0)), ("centre", (500.0, 500.0)),
                          ("off-side", (-200.0, 500.0))):
        tour = solve_route(pad, pts, ids, [], RoutingSettings(), np.random.default_rng(0))
        args = {"pois_m": pts, "poi_ids": ids, "no_fly": [], "routing": RoutingSettings(),
                "giant_order": tour.poi_order}
        for hold_s, wind in ((HOLD_S, 0.0), (None, 4.0)):
            tag = ("camera" if hold_s else "plain") + (f"-wind{wind:g}" if wind else "")
            rows.append(_compare(f"lattice-{pad_name}-{tag}", pad, args, mavic(30.0, wind),
                                 hold_s))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="500 PoIs, fewer cases")
    args = parser.parse_args()
    warm_up()
    overhead, plan = bench_overhead(500 if args.quick else 2000)
    cases = bench_cases(plan, args.quick)
    ratios = [c["ratio"] for c in cases]
    # the one ratio over the benchmark's cases: every case's mission time, summed
    ratio_all = sum(c["mission_s"] for c in cases) / sum(c["naive_mission_s"] for c in cases)
    report = {"benchmark": "sorties", "overhead": overhead,
              "cases": cases, "ratio_all": ratio_all, "ratio_max": max(ratios),
              "ratio_min": min(ratios), "target_ratio": TARGET_RATIO}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
