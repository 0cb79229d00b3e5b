"""Routing and allocation targets, checked on the benchmarks' JSON (``pytest -m bench``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _run(script: str) -> dict[str, Any]:
    out = subprocess.run([sys.executable, str(BENCH / script)], check=True,
                         capture_output=True, text=True, timeout=3600)
    doc: dict[str, Any] = json.loads(out.stdout)
    return doc


@pytest.fixture(scope="module")
def tsp() -> dict[str, Any]:
    pytest.importorskip("elkai")
    return _run("bench_tsp.py")


@pytest.fixture(scope="module")
def allocation() -> dict[str, Any]:
    return _run("bench_allocation.py")


@pytest.mark.bench
def test_small_tours_are_optimal_in_milliseconds(tsp: dict[str, Any]) -> None:
    for row in tsp["small_tours"]:
        assert row["optimum_found_fraction"] >= 0.99, row
        assert row["median_ms"] <= 5.0, row


@pytest.mark.bench
def test_paper_ga_reproduces_the_paper(tsp: dict[str, Any]) -> None:
    row = next(r for r in tsp["small_tours"] if r["nodes"] == 21)
    assert 11.0 <= row["paper_ga_median_gap_pct"] <= 15.0


@pytest.mark.bench
def test_large_tours_reach_lkh_quality(tsp: dict[str, Any]) -> None:
    for row in tsp["tsplib"]:
        limit = 0.1 if row["nodes"] <= 100 else 0.3
        assert row["mean_gap_pct"] <= limit, row
    for row in tsp["random"]:
        limit = 0.1 if row["nodes"] <= 100 else 0.3 if row["nodes"] <= 300 else 0.5
        assert row["mean_gap_vs_lkh_pct"] <= limit, row


@pytest.mark.bench
def test_makespan_allocation_shortens_the_longest_tour(allocation: dict[str, Any]) -> None:
    assert allocation["mean_shorter_pct"] >= 8.0
