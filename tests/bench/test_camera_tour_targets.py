"""Issue 15's performance targets for a camera mission, checked on
bench/bench_camera_tour.py's JSON (``pytest -m bench``): scenario 2 with a camera plans in
under 2 s wall, and every UAV's estimated tour time is within 5 % of its simulated flight.

Heavy (about a minute): excluded from the default suite by the ``bench`` marker.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "bench_camera_tour.py"


@pytest.fixture(scope="module")
def report() -> dict[str, Any]:
    run = subprocess.run([sys.executable, str(BENCH)], check=True, capture_output=True,
                         text=True, timeout=1800)
    doc: dict[str, Any] = json.loads(run.stdout)
    return doc


@pytest.mark.bench
def test_scenario_two_with_a_camera_plans_in_under_two_seconds(report: dict[str, Any]) -> None:
    planning = report["planning"]
    assert planning["camera_median_wall_s"] < planning["target_wall_s"] == 2.0, planning


@pytest.mark.bench
def test_every_tour_estimate_is_within_five_percent_of_its_simulated_flight(
        report: dict[str, Any]) -> None:
    flights = report["flights"]
    assert flights["target_tolerance"] == 0.05
    assert len(flights["uavs"]) == 4
    for row in flights["uavs"]:
        assert abs(row["ratio"] - 1.0) <= 0.05, row
        assert row["photos"] == row["pois"], row  # the flight was the camera mission


@pytest.mark.bench
def test_the_old_estimate_misses_the_stops(report: dict[str, Any]) -> None:
    # the reference: tour length / speed + the hold per PoI is short of every flight
    for row in report["flights"]["uavs"]:
        assert row["old_estimate_s"] < row["estimated_s"], row
        assert row["old_ratio"] < 1.0, row
