"""Issue 16's target for the agent's on-disk outbox, checked on bench/bench_outbox.py's
JSON (``pytest -m bench``): a record costs under 1 ms, the store stays bounded without
dropping a progress record, and a catch-up holds the flight loop a few ms per step."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "bench_outbox.py"


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    run = subprocess.run([sys.executable, str(BENCH), "--records", "3000", "--dir",
                          str(tmp_path_factory.mktemp("outbox"))], check=True,
                         capture_output=True, text=True, timeout=600)
    doc: dict[str, Any] = json.loads(run.stdout)
    return doc


@pytest.mark.bench
def test_a_record_costs_under_a_millisecond(report: dict[str, Any]) -> None:
    append = report["append"]
    assert append["target_ms"] == 1.0
    assert append["mean_us"] < 1000.0, append
    assert append["median_us"] < 1000.0, append


@pytest.mark.bench
def test_the_store_stays_bounded_and_keeps_every_progress_record(
        report: dict[str, Any]) -> None:
    bounded = report["bounded"]
    assert bounded["appended"] > bounded["cap"]
    assert bounded["kept"] <= bounded["cap"], bounded
    assert bounded["progress_kept"] == bounded["appended"] // 10, bounded
    assert bounded["mean_us"] < 1000.0, bounded


@pytest.mark.bench
def test_a_catch_up_holds_the_flight_loop_for_a_few_milliseconds_per_step(
        report: dict[str, Any]) -> None:
    catch_up = report["catch_up"]
    assert catch_up["messages_put"] == catch_up["records"] + 1  # 900 points: one message
    assert catch_up["step_median_ms"] < 10.0, catch_up
