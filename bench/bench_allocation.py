"""Allocation benchmark: the longest tour with makespan-aware allocation vs plain K-means.

For 80 and 400 PoIs meshed in the paper's scenario region (base at (1 km, 1 km)) and
4-20 UAVs, prints JSON with the longest GA tour under plain K-means (the paper's mode,
the reference) and under ``makespan`` allocation, measured in the same run, and the
out-and-back floor (twice the farthest PoI's distance from the base), a lower bound on
the longest tour that the optimum reaches once there are enough UAVs.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import statistics
import sys
import time
from typing import Any

import numpy as np
from shapely.geometry import Polygon

from uavcov.common.planning.allocation import plain_kmeans
from uavcov.common.planning.lloyd import mesh
from uavcov.common.planning.makespan import balance_makespan, solve_cluster_tours
from uavcov.common.planning.tsp_ga import solve_enhanced
from uavcov.common.planning.tsp_kernels import warm_up
from uavcov.common.planning.voronoi import Domain

REGION = Polygon([(1200, 150), (2850, 250), (2900, 1100), (2450, 1250), (2800, 1850),
                  (1500, 1850), (1150, 1300), (1500, 900)])
BASE = np.array([1000.0, 1000.0])


def run(pois: list[int], fleets: list[int]) -> list[dict[str, Any]]:
    rows = []
    for n in pois:
        z = mesh(Domain(REGION), n, np.random.default_rng(0)).pois_m
        nodes = np.vstack([BASE, z])
        diff = nodes[:, None, :] - nodes[None, :, :]
        dist = np.hypot(diff[..., 0], diff[..., 1])
        floor = 2.0 * float(dist[0, 1:].max())
        single = solve_enhanced(dist, np.random.default_rng(0)).length
        angles = np.arctan2(z[:, 1] - BASE[1], z[:, 0] - BASE[0])
        for k in fleets:
            labels = plain_kmeans(z, k, seed=0).labels
            tours, _ = solve_cluster_tours(dist, labels, k, np.random.default_rng(0))
            plain = max(t.length for t in tours)
            t0 = time.perf_counter()
            ours = balance_makespan(dist, labels, np.full(k, 10.0), np.full(k, np.inf),
                                    np.random.default_rng(0), angles_rad=angles)
            seconds = time.perf_counter() - t0
            longest = float(ours.times_s.max()) * 10.0
            rows.append({
                "pois": n, "uavs": k, "kmeans_longest_m": plain, "makespan_longest_m": longest,
                "shorter_pct": 100.0 * (1.0 - longest / plain), "floor_m": floor,
                "above_floor_pct": 100.0 * (longest / floor - 1),
                "split_bound_m": single / k,
                "seconds": seconds,
            })
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run")
    args = parser.parse_args()
    warm_up()
    rows = run([80], [4, 12]) if args.quick else run([80, 400], [4, 8, 12, 16, 20])
    print(json.dumps({
        "benchmark": "allocation",
        "cases": rows,
        "mean_shorter_pct": statistics.fmean(r["shorter_pct"] for r in rows),
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
