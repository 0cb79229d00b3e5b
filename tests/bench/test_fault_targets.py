"""Issue 6's fault targets, checked on bench/bench_faults.py's JSON (``pytest -m bench``).

* A lost UAV is detected in under 2 s (killed) / lease + 1 s (frozen), and the re-plan is
  published within 1 s after that, for 80 PoIs and 4 UAVs (every run, not only the median).
* Persistence costs under 5 % of the ground station's CPU at 50 agents x 10 Hz telemetry.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def faults() -> dict[str, Any]:
    out = subprocess.run([sys.executable, str(BENCH / "bench_faults.py")],
                         capture_output=True, text=True, timeout=3600, check=False)
    assert out.returncode == 0, out.stderr[-4000:]
    doc: dict[str, Any] = json.loads(out.stdout)
    return doc


def _check_loss(loss: dict[str, Any]) -> None:
    assert len(loss["runs"]) >= 3
    for run in loss["runs"]:
        assert run["recipients"], run  # somebody took the lost UAV's PoIs
        assert run["received_by_subscriber"] == len(run["recipients"]), run
        assert run["detect_s"] < loss["budget_detect_s"], run
        assert run["publish_after_detect_s"] is not None, run
        assert run["publish_after_detect_s"] < 1.0, run


@pytest.mark.bench
def test_a_killed_uav_is_detected_within_2_s_and_replanned_within_1_s(
        faults: dict[str, Any]) -> None:
    loss = faults["loss_kill"]
    assert loss["budget_detect_s"] == 2.0
    _check_loss(loss)


@pytest.mark.bench
def test_a_frozen_uav_is_detected_within_lease_plus_1_s_and_replanned_within_1_s(
        faults: dict[str, Any]) -> None:
    loss = faults["loss_freeze"]
    assert loss["budget_detect_s"] == loss["lease_ms"] / 1000.0 + 1.0
    _check_loss(loss)


@pytest.mark.bench
def test_a_frozen_agent_is_given_up_by_its_lease(faults: dict[str, Any]) -> None:
    """The freeze runs measure the lease, not the (longer) telemetry timeout."""
    loss = faults["loss_freeze"]
    assert loss["lease_ms"] / 1000.0 + 1.0 < loss["telemetry_timeout_s"]
    for run in loss["runs"]:
        assert run["mechanism"] == "liveliness", run
        assert run["detect_s"] >= 0.8 * loss["lease_ms"] / 1000.0, run  # it was frozen


@pytest.mark.bench
def test_persistence_costs_under_5_percent_of_the_ground_cpu(faults: dict[str, Any]) -> None:
    cpu = faults["persistence_cpu"]
    assert cpu["uavs"] == 50
    assert cpu["telemetry_hz"] == 10.0
    assert cpu["persistence_share"] < 0.05
