"""Issue 17's targets for the sortie split, checked on bench/bench_sorties.py's JSON
(``pytest -m bench``): splitting every share of a 2,000-PoI plan adds no more than 20 % to
planning it, and over the benchmark's cases the split's missions (flights and battery
swaps) are at least 10 % shorter than the naive cut of the same tours (one ratio, the
mission times summed; each case never slower, two known to stay above 0.90 per case),
every sortie within its battery.

Heavy (a minute or two): excluded from the default suite by the ``bench`` marker.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "bench_sorties.py"


@pytest.fixture(scope="module")
def report() -> dict[str, Any]:
    run = subprocess.run([sys.executable, str(BENCH)], check=True, capture_output=True,
                         text=True, timeout=1800)
    doc: dict[str, Any] = json.loads(run.stdout)
    return doc


@pytest.mark.bench
def test_the_split_adds_at_most_a_fifth_to_planning_2000_pois(report: dict[str, Any]) -> None:
    overhead = report["overhead"]
    assert overhead["pois"] == 2000
    assert overhead["target"] == 0.2
    # CPU time: the split and the planning are both single-threaded, and the CPU time of
    # the process does not count what other work on a shared machine takes from it
    assert overhead["sorties_over_plain_cpu"] <= 0.2, overhead


@pytest.mark.bench
def test_the_cases_fly_their_missions_at_least_ten_percent_faster_than_the_naive_cut(
        report: dict[str, Any]) -> None:
    assert report["target_ratio"] == 0.90
    cases = report["cases"]
    assert len(cases) >= 8
    for case in cases:
        assert case["naive_sorties"] >= 3, case  # the cases are long missions
        assert case["ratio"] < 1.0, case  # never slower than the naive cut
    # the issue's one ratio in one run: the cases' mission times summed
    assert report["ratio_all"] <= 0.90, report["ratio_all"]
    # per case, docs/sorties.md: two miss 0.90 (0.926 and 0.904), each within a few per
    # cent of what any split of its share can reach; a regression beyond that shows here
    short = {c["case"]: round(c["ratio"], 3) for c in cases if c["ratio"] > 0.90}
    assert set(short) <= {"scenario2-uav2-base", "scenario2-uav2-middle-camera"}, short
    assert all(r <= 0.93 for r in short.values()), short


@pytest.mark.bench
def test_every_sortie_fits_its_battery(report: dict[str, Any]) -> None:
    for case in report["cases"]:
        assert case["max_energy_wh"] <= case["usable_wh"], case
