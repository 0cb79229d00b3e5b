"""Showing the progress of long work (the shells' side of :mod:`.planning.progress`).

A :class:`ProgressView` is a :data:`~.planning.progress.ProgressFn`: give it to
:func:`~.planning.lloyd.mesh`, a GA or :func:`~uavcov.ground.planner.plan_mission` and it
shows, once a run has lasted ``delay_s`` (short work shows nothing):

* on a terminal, a tqdm bar on stderr (count, total, rate, the run's figures);
* otherwise, every ``interval_s``, a status line through the given logger (so it takes
  the process's log format, JSON included), e.g. ``mesh: Lloyd iteration 40/200, 1.3
  it/s, shift 0.80 m, 412 PoIs``, with the numbers as structured fields.

A run whose count goes back down is a new run (the coverage search meshes several PoI
counts, the planner solves one tour per cluster). When a shown run ends (at the next run
or :meth:`ProgressView.close`) one summary line is logged: what was done, in how long.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any, TextIO

__all__ = ["ProgressView", "format_stats"]

#: Display names of the ``n_*`` counts.
_COUNT_NAMES = {"pois": "PoIs", "nodes": "nodes"}


def format_stats(stats: Mapping[str, float]) -> str:
    """``{"shift_m": 0.8, "best_m": 14210.0, "n_pois": 412}`` -> ``shift 0.80 m, best
    14.21 km, 412 PoIs``: metres (``_m``, km from 1000 m), seconds (``_s``), counts
    (``n_``); non-finite values are left out."""
    parts = []
    for key, value in stats.items():
        if not math.isfinite(value):
            continue
        if key.startswith("n_"):
            parts.append(f"{int(value)} {_COUNT_NAMES.get(key[2:], key[2:])}")
        elif key.endswith("_m"):
            name = key[:-2]
            parts.append(f"{name} {value / 1000:.2f} km" if abs(value) >= 1000
                         else f"{name} {value:.2f} m")
        elif key.endswith("_s"):
            parts.append(f"{key[:-2]} {value:.1f} s")
        else:
            parts.append(f"{key} {value:g}")
    return ", ".join(parts)


def _rate(per_s: float) -> str:
    return f"{per_s:.1f}" if per_s < 100 else f"{per_s:.0f}"


@dataclass
class _Run:
    """One run: its first call (time, count), its last, and what was shown of it."""

    t0_s: float
    done0: int
    done: int
    total: int | None
    stats: Mapping[str, float]
    last_s: float
    shown: bool = False
    next_line_s: float = 0.0


class ProgressView:
    """Renders progress callbacks (module docstring). ``label`` names the work
    (``mesh``, ``route UAV 3``), ``noun`` its unit of count (``Lloyd iteration``,
    ``generation``), ``unit`` the rate's (``it``, ``gen``). ``tty``: draw a bar (default:
    whether ``stream``, stderr by default, is a terminal). ``clock``: monotonic seconds.
    """

    def __init__(self, label: str, noun: str, *, logger: logging.Logger, unit: str = "it",
                 tty: bool | None = None, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic, delay_s: float = 1.0,
                 interval_s: float = 2.0) -> None:
        self.label, self.noun, self.unit = label, noun, unit
        self._log = logger
        self._stream = stream if stream is not None else sys.stderr
        self._tty = self._stream.isatty() if tty is None else tty
        self._clock = clock
        self._delay_s, self._interval_s = delay_s, interval_s
        self._run: _Run | None = None
        self._bar: Any = None  # a tqdm bar while one is shown

    # ---- the callback -----------------------------------------------------------------

    def __call__(self, done: int, total: int | None, stats: Mapping[str, float]) -> None:
        now = self._clock()
        run = self._run
        if run is None or done < run.done:
            self._end_run()
            run = self._run = _Run(t0_s=now, done0=done, done=done, total=total,
                                   stats=stats, last_s=now)
        run.done, run.total, run.stats, run.last_s = done, total, stats, now
        if now - run.t0_s < self._delay_s:
            return
        run.shown = True
        if self._tty:
            self._draw(run)
        elif now >= run.next_line_s:
            run.next_line_s = now + self._interval_s
            self._line(run, now)

    def close(self) -> None:
        """End the current run (its summary line if it was shown)."""
        self._end_run()

    def __enter__(self) -> ProgressView:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # ---- rendering ----------------------------------------------------------------------

    def _count(self, run: _Run) -> str:
        return f"{run.done}/{run.total}" if run.total is not None else f"{run.done}"

    def _per_s(self, run: _Run, now: float) -> float:
        return (run.done - run.done0) / (now - run.t0_s) if now > run.t0_s else 0.0

    def _line(self, run: _Run, now: float) -> None:
        per_s = self._per_s(run, now)
        stats = format_stats(run.stats)
        text = (f"{self.label}: {self.noun} {self._count(run)}, {_rate(per_s)} "
                f"{self.unit}/s" + (f", {stats}" if stats else ""))
        self._log.info(text, extra={"progress": self.label, "done": run.done,
                                    "total": run.total, "rate_per_s": round(per_s, 2),
                                    **{k: v for k, v in run.stats.items()
                                       if math.isfinite(v)}})

    def _draw(self, run: _Run) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=run.total, initial=run.done, desc=self.label,
                             unit=self.unit, file=self._stream, leave=False,
                             dynamic_ncols=True, mininterval=0.2,
                             postfix=format_stats(run.stats))
            return
        self._bar.set_postfix_str(format_stats(run.stats), refresh=False)
        self._bar.update(run.done - self._bar.n)  # redrawn at most every 0.2 s

    def _end_run(self) -> None:
        run, self._run = self._run, None
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if run is None or not run.shown:
            return
        seconds = run.last_s - run.t0_s
        stats = format_stats(run.stats)
        self._log.info(
            f"{self.label}: {run.done} {self.noun}s in {seconds:.1f} s "
            f"({_rate(self._per_s(run, run.last_s))} {self.unit}/s)"
            + (f", {stats}" if stats else ""),
            extra={"progress": self.label, "done": run.done, "total": run.total,
                   "seconds": round(seconds, 3)})
