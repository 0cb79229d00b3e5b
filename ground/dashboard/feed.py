"""The sources a dashboard server reads: the live mission, or a recorded one.

* :class:`LiveFeed`: the ground station's thread :meth:`~LiveFeed.push` es a frame a few
  times a second; the web server's readers take what they have not seen
  (:meth:`~LiveFeed.since`, under a lock) and are woken on each push. Operator commands go
  the other way, through the ``submit`` function the station gives it.
* :class:`RecordedMission`: the frames of a state folder's ``dashboard.jsonl``, folded up
  to any time of the slider (:meth:`~RecordedMission.at`).
* :class:`FrameRecorder`: writes ``dashboard.jsonl`` (the map, then one frame a second).
"""

from __future__ import annotations

import bisect
import json
import threading
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import IO, Any

from uavcov.common.errors import InputError

from ..fleet_commands import CommandRequest, CommandResult
from .frames import Cursor, DashboardModel

__all__ = ["DASHBOARD_RECORD", "FrameRecorder", "LiveFeed", "RecordedMission"]

#: The dashboard's record in the state folder.
DASHBOARD_RECORD = "dashboard.jsonl"


class LiveFeed:
    """The live mission's frames, shared between the station's thread and the web's."""

    def __init__(self, static: dict[str, Any],
                 submit: Callable[[CommandRequest], None] | None = None) -> None:
        self.static = static
        self._model = DashboardModel(static)
        self._lock = threading.Lock()
        self._listeners: list[Callable[[], None]] = []
        self._submit = submit
        self.serial = 0  # frames pushed so far
        self.build_cpu_s = 0.0  # CPU the station's thread spent building them (s)

    def push(self, frame: dict[str, Any], build_cpu_s: float = 0.0) -> None:
        """A new frame (the station's thread; ``build_cpu_s``: the CPU seconds it took to
        build, for the stats); every listener is called after."""
        with self._lock:
            self._model.apply(frame)
            self.serial += 1
            self.build_cpu_s += build_cpu_s
            listeners = list(self._listeners)
        for wake in listeners:
            wake()

    def since(self, cursor: Cursor) -> tuple[dict[str, Any], Cursor]:
        """The frame that brings ``cursor`` up to date (see DashboardModel.since)."""
        with self._lock:
            return self._model.since(cursor)

    def listen(self, wake: Callable[[], None]) -> Callable[[], None]:
        """Call ``wake()`` (from the station's thread) after each push; returns the
        function that stops it."""
        with self._lock:
            self._listeners.append(wake)

        def stop() -> None:
            with self._lock:
                if wake in self._listeners:
                    self._listeners.remove(wake)
        return stop

    @property
    def accepts_commands(self) -> bool:
        return self._submit is not None

    def command(self, command: str, uavs: tuple[int, ...] | None,
                source: str) -> Future[CommandResult]:
        """Hand an operator command to the station; the future completes with its result
        (on the station's thread)."""
        if self._submit is None:
            raise RuntimeError("this dashboard takes no commands")
        fut: Future[CommandResult] = Future()
        self._submit(CommandRequest(command, uavs, done=fut.set_result, source=source))
        return fut


class FrameRecorder:
    """``dashboard.jsonl``: the map once per ground station run, then a frame every
    ``every_s`` wall seconds with everything new since the last one."""

    def __init__(self, path: Path, feed: LiveFeed, every_s: float = 1.0) -> None:
        self.path = path
        self.every_s = every_s
        self._feed = feed
        self._cursor = Cursor()
        self._next_s = 0.0
        self._file: IO[str] = path.open("a", encoding="utf-8")
        self._file.write(json.dumps({"kind": "static", **feed.static}) + "\n")

    def maybe_write(self, now_s: float, *, force: bool = False) -> None:
        if not force and now_s < self._next_s:
            return
        self._next_s = now_s + self.every_s
        frame, self._cursor = self._feed.since(self._cursor)
        self._file.write(json.dumps({"kind": "frame", **frame}) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class RecordedMission:
    """A state folder's recorded dashboard frames (``dashboard.jsonl``)."""

    def __init__(self, static: dict[str, Any], frames: list[dict[str, Any]]) -> None:
        if not frames:
            raise ValueError("a recorded mission needs at least one frame")
        self.static = static
        self.frames = frames
        self.times = [float(f["t"]) for f in frames]

    @property
    def t_start(self) -> float:
        return self.times[0]

    @property
    def t_end(self) -> float:
        return self.times[-1]

    def at(self, t: float) -> tuple[dict[str, Any], int]:
        """The full state at wall time ``t`` (the frames up to it, folded) and the index
        of the first frame after it."""
        k = bisect.bisect_right(self.times, t)
        model = DashboardModel(self.static)
        for frame in self.frames[:max(1, k)]:
            model.apply(frame)
        full, _ = model.since(Cursor())
        return full, max(1, k)

    @classmethod
    def load(cls, state_dir: Path) -> RecordedMission:
        """Read ``state_dir/dashboard.jsonl``; InputError naming the file and line. A
        truncated last line (a mission still writing) is left out."""
        path = state_dir / DASHBOARD_RECORD
        if not state_dir.is_dir():
            raise InputError(str(state_dir), "STATE_DIR", "no such folder")
        if not path.is_file():
            raise InputError(str(path), "file", "missing: this folder holds no recorded "
                                                "dashboard (missions recorded by uavcov "
                                                "with the dashboard frames have one)")
        static: dict[str, Any] | None = None
        frames: list[dict[str, Any]] = []
        lines = path.read_text(encoding="utf-8").splitlines()
        for no, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                doc = json.loads(line)
            except json.JSONDecodeError as exc:
                if no == len(lines):
                    break  # being written
                raise InputError(f"{path}:{no}", "line", f"not JSON ({exc.msg})") from None
            kind = doc.get("kind") if isinstance(doc, dict) else None
            if kind == "static":
                static = static or doc
            elif kind == "frame":
                if not isinstance(doc.get("t"), int | float):
                    raise InputError(f"{path}:{no}", "t", "missing or not a number")
                frames.append(doc)
            else:
                raise InputError(f"{path}:{no}", "kind", f"{kind!r} is neither 'static' nor "
                                                         "'frame'")
        if static is None:
            raise InputError(str(path), "static", "no map line (kind 'static')")
        if not frames:
            raise InputError(str(path), "frame", "no frame recorded yet")
        return cls(static, frames)
