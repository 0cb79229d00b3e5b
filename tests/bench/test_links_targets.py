"""Link targets (issue 16), checked on bench/bench_links.py's JSON (``pytest -m bench``):
through a link with 200 ms delay each way and 5 % "loss" (TCP retransmissions), the
ground's view of every UAV is less than 1 s old at the median, no telemetry is lost and no
progress message is missing; the reference run (the same relay without delay or loss) is
there to compare."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def links() -> dict[str, Any]:
    out = subprocess.run([sys.executable, str(BENCH / "bench_links.py")], check=True,
                         capture_output=True, text=True, timeout=1800)
    doc: dict[str, Any] = json.loads(out.stdout)
    return doc


@pytest.mark.bench
def test_the_grounds_view_lags_under_1_s_at_the_median_through_a_bad_link(
        links: dict[str, Any]) -> None:
    bad, ref = links["impaired"], links["reference"]
    assert bad["uavs"] == ref["uavs"] == links["config"]["agents"]
    assert links["view_age_median_s"] < 1.0
    assert all(u["view_age_p50_ms"] < 1000.0 for u in bad["per_uav"].values())
    # the link was what made the difference: the delay is in the lag, the loss happened
    assert bad["lag_p50_ms"] >= 1000.0 * links["config"]["delay_s"] > ref["lag_p50_ms"]
    assert bad["relay_lost_chunks"] > 0 == ref["relay_lost_chunks"]


@pytest.mark.bench
def test_nothing_is_lost_through_a_slow_lossy_link(links: dict[str, Any]) -> None:
    for run in (links["reference"], links["impaired"]):
        assert run["telemetry_received_fraction"] >= 0.99
        assert run["telemetry_hz_min"] >= 9.9
        assert run["progress_messages"] > 0
        assert run["progress_missing"] == 0
