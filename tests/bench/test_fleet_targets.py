"""Distributed-system and flight targets, checked on the benchmarks' JSON (``pytest -m bench``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _run(script: str, *args: str) -> dict[str, Any]:
    out = subprocess.run([sys.executable, str(BENCH / script), *args], check=True,
                         capture_output=True, text=True, timeout=3600)
    doc: dict[str, Any] = json.loads(out.stdout)
    return doc


@pytest.fixture(scope="module")
def fleet() -> dict[str, Any]:
    return _run("bench_fleet.py")


@pytest.fixture(scope="module")
def flight() -> dict[str, Any]:
    return _run("bench_flight.py")


@pytest.mark.bench
def test_tours_are_back_within_1_5_s_of_the_ground_starting(fleet: dict[str, Any]) -> None:
    assert fleet["start_to_tours"]["median_s"] < 1.5


@pytest.mark.bench
def test_50_agents_get_work_and_stream_10_hz_without_loss(fleet: dict[str, Any]) -> None:
    f = fleet["fleet"]
    assert f["uavs_reporting"] == f["agents"] == 50
    assert f["tours_back_s"] < 15.0
    assert f["telemetry_hz_min"] >= 10.0 * 0.99
    assert f["lost_messages"] == 0
    assert f["latency_p99_ms"] < 20.0


@pytest.mark.bench
def test_agent_and_simulator_are_cheap_and_keep_up(flight: dict[str, Any]) -> None:
    assert flight["cpu_1x"]["cpu_pct_of_one_core"] < 15.0
    assert flight["filter_step"]["mean_us"] < 200.0
    assert flight["telemetry"]["hz"] >= 10.0
    assert flight["speedup_50x"]["exit_status"] == 0
