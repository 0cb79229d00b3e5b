"""Progress of long work: the pure algorithms call their injected callback with increasing
counts (and give the same answer with or without it); ProgressView shows nothing for short
work, a status line every interval without a terminal, a tqdm bar on one; and
``ground-station plan`` prints a status line while meshing when stderr is not a terminal."""

from __future__ import annotations

import io
import json
import logging
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from uavcov.common.planning.lloyd import mesh
from uavcov.common.planning.progress import ProgressFn
from uavcov.common.planning.tsp_ga import PAPER_PROGRESS_EVERY, solve_enhanced, solve_paper
from uavcov.common.planning.voronoi import Domain
from uavcov.common.progress_view import ProgressView, format_stats
from uavcov.ground import cli

Call = tuple[int, int | None, dict[str, float]]


def recorder() -> tuple[list[Call], ProgressFn]:
    calls: list[Call] = []

    def progress(done: int, total: int | None, stats: Mapping[str, float]) -> None:
        calls.append((done, total, dict(stats)))

    return calls, progress


def cities(n: int, seed: int = 0) -> np.ndarray:
    xy = np.random.default_rng(seed).uniform(0, 5000, size=(n, 2))
    return np.asarray(np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)))


# ---- the algorithms ----------------------------------------------------------------------


@pytest.mark.parametrize("method", ["lloyd", "lbfgs"])
def test_meshing_reports_every_voronoi_evaluation_in_order(method: str) -> None:
    domain = Domain(Polygon([(0, 0), (800, 0), (800, 500), (0, 500)]))
    calls, progress = recorder()

    result = mesh(domain, 40, np.random.default_rng(3), method=method,  # type: ignore[arg-type]
                  max_iterations=300, progress=progress)

    assert [c[0] for c in calls] == list(range(1, result.iterations + 1))
    assert {c[1] for c in calls} == {300}
    assert all(set(c[2]) == {"shift_m", "n_pois"} and c[2]["n_pois"] == 40 for c in calls)
    assert calls[-1][2]["shift_m"] == pytest.approx(result.max_move_m)


def test_meshing_gives_the_same_pois_with_or_without_a_callback() -> None:
    domain = Domain(Polygon([(0, 0), (800, 0), (800, 500), (0, 500)]))
    _, progress = recorder()
    plain = mesh(domain, 30, np.random.default_rng(5), max_iterations=200)
    followed = mesh(domain, 30, np.random.default_rng(5), max_iterations=200,
                    progress=progress)
    assert np.array_equal(plain.pois_m, followed.pois_m)


def test_the_paper_ga_reports_every_block_of_generations_and_its_best_length() -> None:
    dist = cities(30)
    calls, progress = recorder()

    result = solve_paper(dist, np.random.default_rng(1), population=40, generations=420,
                         progress=progress)

    counts = [c[0] for c in calls]
    assert counts == [*range(PAPER_PROGRESS_EVERY, 420, PAPER_PROGRESS_EVERY), 420]
    assert {c[1] for c in calls} == {420}
    best = [c[2]["best_m"] for c in calls]
    assert best == sorted(best, reverse=True)
    assert best[-1] == pytest.approx(result.length)
    assert np.array_equal(result.order, solve_paper(dist, np.random.default_rng(1),
                                                    population=40, generations=420).order)


def test_the_enhanced_ga_reports_increasing_generations_with_an_open_total() -> None:
    dist = cities(120, seed=2)
    calls, progress = recorder()

    result = solve_enhanced(dist, np.random.default_rng(4), progress=progress)

    counts = [c[0] for c in calls]
    assert counts == sorted(set(counts))
    assert counts[-1] == result.generations
    assert {c[1] for c in calls} == {None}
    assert calls[-1][2]["best_m"] == pytest.approx(result.length)
    assert calls[-1][2]["n_nodes"] == 120


# ---- the view ----------------------------------------------------------------------------


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


@pytest.fixture
def lines() -> tuple[logging.Logger, list[logging.LogRecord]]:
    logger = logging.getLogger("test.progress")
    logger.propagate = False
    logger.setLevel(logging.INFO)
    records: list[logging.LogRecord] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record)

    logger.handlers[:] = [Keep()]
    return logger, records


def test_work_shorter_than_the_delay_shows_nothing(
        lines: tuple[logging.Logger, list[logging.LogRecord]]) -> None:
    logger, records = lines
    clock = FakeClock()
    stream = io.StringIO()
    for tty in (False, True):
        with ProgressView("mesh", "iteration", logger=logger, tty=tty, stream=stream,
                          clock=clock) as view:
            for k in range(1, 90):
                clock.now_s += 0.01  # 0.9 s in all
                view(k, 100, {"shift_m": 1.0})
    assert records == []
    assert stream.getvalue() == ""


def test_without_a_terminal_a_status_line_comes_every_interval_then_a_summary(
        lines: tuple[logging.Logger, list[logging.LogRecord]]) -> None:
    logger, records = lines
    clock = FakeClock()
    with ProgressView("route UAV 3", "generation", unit="gen", logger=logger, tty=False,
                      clock=clock) as view:
        for k in range(0, 5001, 125):  # 125 generations every 0.125 s: 5 s
            view(k, None, {"best_m": 20_000.0 - k, "n_nodes": 83})
            clock.now_s += 0.125

    texts = [r.getMessage() for r in records]
    # at 1 s (the delay), then every 2 s: 1, 3 and 5 s; then the summary
    assert texts[:3] == [
        "route UAV 3: generation 1000, 1000 gen/s, best 19.00 km, 83 nodes",
        "route UAV 3: generation 3000, 1000 gen/s, best 17.00 km, 83 nodes",
        "route UAV 3: generation 5000, 1000 gen/s, best 15.00 km, 83 nodes"]
    assert texts[3] == ("route UAV 3: 5000 generations in 5.0 s (1000 gen/s), best 15.00 km,"
                        " 83 nodes")
    assert len(texts) == 4
    assert records[0].__dict__["done"] == 1000
    assert records[0].__dict__["best_m"] == 19_000.0


def test_a_count_going_down_starts_a_new_run_with_its_own_summary(
        lines: tuple[logging.Logger, list[logging.LogRecord]]) -> None:
    logger, records = lines
    clock = FakeClock()
    view = ProgressView("mesh", "Lloyd iteration", logger=logger, tty=False, clock=clock)
    for run, n in enumerate((400, 436)):
        for k in range(1, 31):
            view(k, 1000, {"shift_m": 1.0 / k, "n_pois": n})
            clock.now_s += 0.0625 * (run + 1)
    view.close()

    summaries = [r.getMessage() for r in records if " in " in r.getMessage()]
    assert summaries == [
        "mesh: 30 Lloyd iterations in 1.8 s (16.0 it/s), shift 0.03 m, 400 PoIs",
        "mesh: 30 Lloyd iterations in 3.6 s (8.0 it/s), shift 0.03 m, 436 PoIs"]


def test_on_a_terminal_a_tqdm_bar_is_drawn(
        lines: tuple[logging.Logger, list[logging.LogRecord]]) -> None:
    logger, _ = lines
    clock = FakeClock()
    stream = io.StringIO()
    with ProgressView("mesh", "iteration", logger=logger, tty=True, stream=stream,
                      clock=clock) as view:
        for k in range(1, 201):
            clock.now_s += 0.01
            view(k, 200, {"shift_m": 0.5, "n_pois": 80})
    out = stream.getvalue()
    assert re.search(r"mesh: +\d+%.*\| *\d+/200", out), out
    assert "shift 0.50 m, 80 PoIs" in out


def test_stats_are_shown_with_their_units() -> None:
    assert format_stats({"shift_m": 0.8, "best_m": 14_210.0, "n_pois": 412.0,
                         "solve_s": 2.25, "ratio": 0.5, "gap_m": float("inf")}) == (
        "shift 0.80 m, best 14.21 km, 412 PoIs, solve 2.2 s, ratio 0.5")


# ---- the command line --------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["text", "json"])
def test_planning_prints_meshing_status_lines_on_a_non_terminal_stderr(
        fmt: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    area = Path(__file__).resolve().parents[2] / "examples" / "field.geojson"
    status = cli.main(["--log-format", fmt, "plan", "--area", str(area), "--uavs", "2",
                       "--footprint", "circle:60", "--pois", "300", "--method", "lloyd",
                       "--max-iterations", "500", "--tolerance-m", "0.001",
                       "--endurance-s", "6000", "--no-figure", "--out", str(tmp_path)])

    assert status == 0
    err = capsys.readouterr().err
    if fmt == "text":
        assert re.search(r"mesh: Lloyd iteration \d+/500, [\d.]+ it/s, shift [\d.]+ m, "
                         r"300 PoIs", err), err
        assert re.search(r"mesh: 500 Lloyd iterations in [\d.]+ s", err), err
    else:
        docs = [json.loads(line) for line in err.splitlines()]
        status_lines = [d for d in docs if d.get("progress") == "mesh" and "rate_per_s" in d]
        assert status_lines, err
        assert status_lines[0]["total"] == 500
        assert 0 < status_lines[0]["done"] < 500
        assert status_lines[0]["n_pois"] == 300
