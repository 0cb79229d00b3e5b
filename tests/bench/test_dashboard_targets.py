"""Issue 7's dashboard targets, checked on bench/bench_dashboard.py's JSON (``pytest -m
bench``): with 50 UAVs at 10 Hz telemetry the page applies every frame in under 50 ms and
the ground station's web side takes under 10 % of its CPU."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def dashboard() -> dict[str, Any]:
    out = subprocess.run([sys.executable, str(BENCH / "bench_dashboard.py")],
                         capture_output=True, text=True, timeout=1800, check=False)
    assert out.returncode == 0, out.stderr[-4000:]
    doc: dict[str, Any] = json.loads(out.stdout)
    return doc


@pytest.mark.bench
def test_the_load_is_50_uavs_at_10_hz_with_frames_reaching_the_page(
        dashboard: dict[str, Any]) -> None:
    assert dashboard["agents"] == 50
    assert dashboard["telemetry_hz_per_uav"] >= 9.5
    assert dashboard["page_frames_per_s"] >= 3.0


@pytest.mark.bench
def test_every_frame_is_applied_in_the_browser_in_under_50_ms(
        dashboard: dict[str, Any]) -> None:
    assert dashboard["apply_ms_max"] < dashboard["budget_apply_ms"] == 50.0


@pytest.mark.bench
def test_the_web_side_takes_under_10_percent_of_the_ground_cpu(
        dashboard: dict[str, Any]) -> None:
    assert dashboard["web_cpu_share"] < dashboard["budget_web_cpu_share"] == 0.10
