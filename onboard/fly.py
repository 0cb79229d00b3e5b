"""``uav-agent --id N fly DIR/plan.json``: fly one UAV's tour, alone (the I/O shell).

Without ``--mavlink`` it starts the built-in simulator (``python -m uavcov.onboard.sim``)
as a child process on a free loopback UDP port, with its home at the plan's base, waits
for its ``{"ready": true, ...}`` line and connects to it; with ``--mavlink URL`` it flies
the autopilot there (``tcp:127.0.0.1:5760`` for ArduPilot SITL). The decisions are
:class:`~uavcov.onboard.flight.FlightCore`'s; this module only runs the autopilot calls it
asks for and prints their progress, one line each, on stdout.

With ``--telemetry FILE`` it writes one JSON line per accepted position sample: the
:class:`~uavcov.onboard.telemetry.TelemetryRecord` (``to_dict()``), filtered in the local
ENU frame of the plan's base with :func:`telemetry_filter`.

Start-up: the simulator child is started first, once the command line and the plan are
checked; the agent imports pymavlink while it boots, and for ``--telemetry`` builds the
filter (filterpy/scipy, about 0.5 s) on a thread of its own meanwhile
(:class:`DeferredTracker`), so the flight does not wait for it. This module imports none
of them at its top.

The networked agent passes ``commands`` (the ground's and the operator's: landing
clearance, rtl, pause, resume); ``fly`` alone has none.

Exit status: 0 when every PoI of the tour was reached and the vehicle is landed and
disarmed, 1 on a flight failure (the last line names the step and the vehicle's answer),
2 on bad input.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import select
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from uavcov.common.argv import option
from uavcov.common.errors import InputError

from .autopilot.base import Autopilot, AutopilotError, FlightMode, VehicleEvent, flight_mode
from .autopilot.readiness import READY_TIMEOUT_S
from .flight import Action, FlightCore, FlightLimits, FlightMission, Outcome, mission_from_plan

if TYPE_CHECKING:  # imported where used: they load numpy, filterpy/scipy, pyproj
    from .estimation import FilterSettings
    from .telemetry import TelemetryRecord, TelemetryTracker

__all__ = ["DeferredTracker", "FlyOptions", "fly", "run_fly", "simulator", "stop_process",
           "telemetry_filter"]

#: wall seconds the simulator may take to print its ready line
SIM_START_S = 20.0
#: the built-in simulator's boot phase (simulated s, its ``--boot-s``) when the agent
#: starts it: like ArduCopter's, short
SIM_BOOT_S = 2.0
#: the built-in simulator's cap on each stream, messages per wall second (its
#: ``--max-wall-hz``): a vehicle streams position at 10 Hz of its own time, 400 per wall s
#: at 40x, which costs the agent a Kalman step and a put each (four such agents saturated
#: two cores); capped, a fast-time fleet runs on a small machine. No cap up to 5x.
SIM_MAX_WALL_HZ = 50.0

log = logging.getLogger("uavcov.onboard.flight")


def telemetry_filter() -> FilterSettings:
    """Filter tuning of the published telemetry: position fixes of 0.5 m 1-sigma per axis
    (the built-in simulator's GPS noise; an autopilot's GLOBAL_POSITION_INT is its own EKF
    output, no noisier), velocity 0.5 m/s, manoeuvres of 2 m/s^2."""
    from .estimation import FilterSettings

    return FilterSettings(accel_std_mps2=2.0, pos_std_m=0.5, vel_std_mps=0.5)


class DeferredTracker:
    """A :class:`~uavcov.onboard.telemetry.TelemetryTracker` that ``build`` makes on a
    background thread, so that its filter's filterpy/scipy import (about 0.5 s) does not
    hold up the connection and take-off. Events observed before it is ready are kept and
    replayed to it, in their order, once it is: no sample is lost."""

    def __init__(self, build: Callable[[], TelemetryTracker]) -> None:
        self._tracker: TelemetryTracker | None = None
        self._error: Exception | None = None
        self._pending: list[tuple[VehicleEvent, tuple[int, ...]]] = []
        self._thread = threading.Thread(target=self._build, args=(build,),
                                        name="tracker-build", daemon=True)
        self._thread.start()

    def _build(self, build: Callable[[], TelemetryTracker]) -> None:
        try:
            self._tracker = build()
        except Exception as exc:  # noqa: BLE001 - re-raised on the flight thread by observe()
            self._error = exc

    def wait(self, timeout_s: float | None = None) -> None:
        """Block until the tracker is built (or ``timeout_s`` has passed)."""
        self._thread.join(timeout_s)

    def observe(self, event: VehicleEvent,
                visited: Sequence[int] = ()) -> list[TelemetryRecord]:
        """The records of ``event`` and of any events kept back (in order); none while
        the tracker is still being built. Re-raises the build's error."""
        self._pending.append((event, tuple(visited)))
        if self._thread.is_alive():
            return []
        if self._error is not None:
            raise self._error
        assert self._tracker is not None
        records = [self._tracker.observe(ev, vis) for ev, vis in self._pending]
        self._pending.clear()
        return [r for r in records if r is not None]


@dataclass(frozen=True)
class FlyOptions:
    """``plan``: plan.json; ``mavlink``: autopilot URL, None = start the simulator;
    ``speedup``: vehicle seconds per wall second; ``timeout_s``: wall limit of the whole
    flight (None: the flight's own limits only); ``sim_args``: extra simulator flags;
    ``telemetry``: JSON Lines file for the filtered telemetry records, None = none;
    ``ready_timeout_s``: wall seconds to wait for a booting vehicle, to take the mission
    and again to be ready to arm; ``sortie``: which sortie (1, 2, ...) of a share flown
    in sorties to fly (None: the UAV's one flight)."""

    uav_id: int
    plan: Path
    mavlink: str | None = None
    speedup: float = 1.0
    timeout_s: float | None = None
    sim_args: tuple[str, ...] = ()
    telemetry: Path | None = None
    ready_timeout_s: float = READY_TIMEOUT_S
    sortie: int | None = None


def fly(core: FlightCore, autopilot: Autopilot, clock: Callable[[], float],
        emit: Callable[[str], None], *, ready_timeout_s: float = READY_TIMEOUT_S,
        poll_s: float = 0.2, deadline: Callable[[], bool] = lambda: False,
        tracker: DeferredTracker | None = None,
        publish: Callable[[TelemetryRecord], None] = lambda _record: None,
        landing_cleared: Callable[[], bool] = lambda: False,
        amend: Callable[[], FlightMission | None] = lambda: None,
        commands: Callable[[], list[str]] = list,
        recheck: Callable[[FlightMission], FlightMission | None] = lambda _m: None) \
        -> Outcome:
    """Run ``core``'s actions on ``autopilot`` until it has an outcome. ``clock`` gives the
    vehicle time (s) the core reasons in; ``deadline()`` True aborts (RTL, then fail), so
    does Ctrl-C. With a ``tracker``, every vehicle event also goes to it (after the core,
    so a record's ``visited`` includes that event) and each record it makes to
    ``publish``. ``landing_cleared()`` True while the core holds over home grants it the
    landing (the ground's clearance, for a ``hold_for_clearance`` mission). ``amend()``,
    asked while the core can take a new mission in the air, may return one (a re-plan):
    it is uploaded, the vehicle is sent to its item 1, and the core flies it on; if that
    fails the vehicle goes home. ``recheck(uploaded)``, asked once the upload is stored and
    the vehicle's newest telemetry is in, may return a replacement (its first leg from
    where the vehicle is now would cross a no-fly zone: the vehicle flew on during the
    solve and upload), uploaded instead before the vehicle is sent to item 1.
    ``commands()``, called at each turn of the loop, applies the commands received
    meanwhile to ``core`` (:meth:`FlightCore.command`) and returns their progress lines;
    the core's PAUSE is ``autopilot.pause()`` (BRAKE; PX4 AUTO.LOITER) and its
    RESUME_MISSION ``autopilot.start_mission()`` (AUTO); a RETAKE_PHOTO is
    ``autopilot.set_current(core.retake_seq)`` (back to that PoI, in AUTO), and the
    SKIP_AHEAD after it ``autopilot.set_current(core.skip_seq)`` (on from where it was)."""
    try:
        return _fly_loop(core, autopilot, clock, emit, ready_timeout_s, poll_s, deadline,
                         tracker, publish, landing_cleared, amend, commands, recheck)
    except KeyboardInterrupt:
        with contextlib.suppress(AutopilotError):
            autopilot.return_to_launch()
        emit("flight failed: interrupted (RTL sent)")
        return Outcome(False, "interrupted (RTL sent)", core.visited_poi_ids)


def _fly_loop(core: FlightCore, autopilot: Autopilot, clock: Callable[[], float],
              emit: Callable[[str], None], ready_timeout_s: float, poll_s: float,
              deadline: Callable[[], bool], tracker: DeferredTracker | None,
              publish: Callable[[TelemetryRecord], None],
              landing_cleared: Callable[[], bool],
              amend: Callable[[], FlightMission | None],
              commands: Callable[[], list[str]],
              recheck: Callable[[FlightMission], FlightMission | None]) -> Outcome:
    while core.outcome is None:
        for line in commands():
            emit(line)
        if core.outcome is not None:  # recalled before take-off
            break
        mission = core.mission
        if core.holding and landing_cleared():
            for line in core.grant_landing(clock()):
                emit(line)
        if core.amendable:
            new = amend()
            if new is not None:
                try:
                    started = time.monotonic()
                    try:
                        autopilot.upload_mission(new.items)
                    except AutopilotError as first:  # a busy link: one more go
                        emit(f"warning: re-plan upload failed ({first}); trying again")
                        autopilot.upload_mission(new.items)
                    # what the vehicle said until now is about the old mission (items
                    # reached during the upload): the core sees it before the swap
                    lines = _observe(core, autopilot.poll(0.0), clock(), tracker, publish)
                    again = recheck(new)
                    if again is not None:
                        new = again
                        autopilot.upload_mission(new.items)
                        lines += _observe(core, autopilot.poll(0.0), clock(), tracker,
                                          publish)
                    uploaded = time.monotonic()
                    autopilot.set_current(1)
                    if flight_mode(autopilot.status().mode) is FlightMode.HOLD:
                        autopilot.start_mission()  # PX4 loiters once its mission is done
                    log.info("re-plan uploaded in flight", extra={
                        "upload_s": round(uploaded - started, 3),
                        "set_current_s": round(time.monotonic() - uploaded, 3)})
                    lines += _observe(core, autopilot.poll(0.0), clock(), tracker, publish)
                    if core.amendable:
                        lines += core.replace_mission(new, clock())
                except AutopilotError as exc:
                    lines = core.amend_failed(exc, clock())
                for line in lines:
                    emit(line)
                continue
        action = core.next_action()
        if deadline():
            with contextlib.suppress(AutopilotError):
                autopilot.return_to_launch()
            emit("flight failed: timeout: the flight did not end in time (RTL sent)")
            return Outcome(False, "timeout: the flight did not end in time (RTL sent)",
                           core.visited_poi_ids)
        try:
            if action is Action.POLL:
                for line in _observe(core, autopilot.poll(poll_s), clock(), tracker, publish):
                    emit(line)
                continue
            if action is Action.UPLOAD_MISSION:
                autopilot.upload_mission(mission.items)
            elif action is Action.UPLOAD_FENCE:
                autopilot.upload_fence(mission.fence)
            elif action is Action.ENABLE_FENCE:
                autopilot.enable_fence(True)
            elif action is Action.WAIT_READY:
                autopilot.wait_ready(ready_timeout_s)
            elif action is Action.ARM_AND_TAKEOFF:
                autopilot.arm_and_takeoff(mission.takeoff_alt_m)
            elif action in (Action.START_MISSION, Action.RESUME_MISSION):
                autopilot.start_mission()
            elif action is Action.PAUSE:
                autopilot.pause()
            elif action is Action.RETAKE_PHOTO:
                autopilot.set_current(core.retake_seq)
            elif action is Action.SKIP_AHEAD:
                autopilot.set_current(core.skip_seq)
            elif action is Action.RETURN_TO_LAUNCH:
                autopilot.return_to_launch()
            lines = core.succeeded(action, clock())
        except AutopilotError as exc:
            lines = core.failed(action, exc, clock())
        for line in lines:
            emit(line)
    return core.outcome


def _observe(core: FlightCore, events: list[VehicleEvent], now_s: float,
             tracker: DeferredTracker | None,
             publish: Callable[[TelemetryRecord], None]) -> list[str]:
    """``core.observe(events, now_s)``, feeding ``tracker`` event by event on the way."""
    if tracker is None:
        return core.observe(events, now_s)
    lines: list[str] = []
    for ev in events:
        if core.outcome is not None:
            break
        lines += core.observe([ev], now_s, check_timeouts=False)
        for record in tracker.observe(ev, core.visited_poi_ids):
            publish(record)
    return lines + core.observe([], now_s)


def _read_ready_line(proc: subprocess.Popen[bytes], timeout_s: float) -> dict[str, object]:
    """The simulator's first stdout line, parsed; AutopilotError if it exits or is silent."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    buf = b""
    deadline = time.monotonic() + timeout_s
    while b"\n" not in buf:
        left = deadline - time.monotonic()
        if left <= 0:
            raise AutopilotError("start simulator", f"no ready line in {timeout_s:.0f} s")
        readable, _, _ = select.select([fd], [], [], left)
        if readable:
            chunk = os.read(fd, 4096)
            if not chunk:
                raise AutopilotError("start simulator",
                                     f"it exited with status {proc.wait()} before it was ready")
            buf += chunk
    try:
        doc = json.loads(buf.split(b"\n", 1)[0])
    except json.JSONDecodeError as exc:
        raise AutopilotError("start simulator", f"bad ready line: {exc}") from None
    if not isinstance(doc, dict) or doc.get("ready") is not True or "listen" not in doc:
        raise AutopilotError("start simulator", f"unexpected ready line {doc!r}")
    return doc


def simulator_command(mission: FlightMission, speedup: float,
                      extra_args: tuple[str, ...] = ()) -> list[str]:
    """The built-in simulator's argv at the mission's home (every value ``--name=value``),
    booting for :data:`SIM_BOOT_S` as a vehicle does, no stream above
    :data:`SIM_MAX_WALL_HZ` (``extra_args`` may set another ``--boot-s`` or
    ``--max-wall-hz``: the last one counts)."""
    home = f"{mission.home_lat_deg!r},{mission.home_lon_deg!r},0"
    return [sys.executable, "-m", "uavcov.onboard.sim", option("listen", "udp:127.0.0.1:0"),
            option("speedup", float(speedup)), option("home", home),
            option("boot-s", SIM_BOOT_S), option("log-level", "warning"),
            option("parent-pid", os.getpid()), option("max-wall-hz", SIM_MAX_WALL_HZ),
            *extra_args]


@contextlib.contextmanager
def simulator(mission: FlightMission, speedup: float, extra_args: tuple[str, ...] = (),
              while_booting: Callable[[], None] = lambda: None) -> Iterator[str]:
    """Run the built-in simulator at the mission's home; yields its URL; always stops it.
    ``while_booting`` runs between starting the child and reading its ready line (the
    caller's own start-up work, in parallel with the simulator's)."""
    cmd = simulator_command(mission, speedup, extra_args)
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
    try:
        while_booting()
        ready = _read_ready_line(proc, SIM_START_S)
        yield str(ready["listen"])
    finally:
        stop_process(proc)


def stop_process(proc: subprocess.Popen[bytes], grace_s: float = 5.0) -> None:
    """Terminate a child process (kill it after ``grace_s``) and close its stdout pipe."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()


def _publisher(stack: contextlib.ExitStack,
               path: Path | None) -> Callable[[TelemetryRecord], None] | None:
    """Writes each record as one JSON line to ``path`` (closed with ``stack``); None for
    no ``path``. InputError if the file cannot be created."""
    if path is None:
        return None
    try:
        out = stack.enter_context(path.open("w", encoding="utf-8", buffering=1))
    except OSError as exc:
        raise InputError("command line", "--telemetry", f"cannot write {path}: {exc}") \
            from None

    def publish(record: TelemetryRecord) -> None:
        out.write(json.dumps(record.to_dict()) + "\n")

    return publish


def run_fly(opts: FlyOptions, out: TextIO = sys.stdout, err: TextIO = sys.stderr,
            limits: FlightLimits | None = None) -> int:
    """The ``fly`` command: 0 all PoIs visited and landed/disarmed, 1 failure (progress
    on ``out``, the failure also as one ``uav-agent: flight failed: ...`` line on ``err``).
    Raises InputError (exit 2) for a bad plan, option or URL."""
    if opts.uav_id < 1:
        raise InputError("command line", "--id", f"{opts.uav_id} is not a UAV id (>= 1)")
    if not opts.speedup > 0:
        raise InputError("command line", "--speedup", f"{opts.speedup} must be positive")
    if opts.timeout_s is not None and not opts.timeout_s > 0:
        raise InputError("command line", "--timeout", f"{opts.timeout_s} must be positive")
    if not opts.ready_timeout_s > 0:
        raise InputError("command line", "--ready-timeout",
                         f"{opts.ready_timeout_s} must be positive")
    try:
        doc = json.loads(opts.plan.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(str(opts.plan), "file", f"cannot read plan: {exc}") from None
    mission = mission_from_plan(doc, opts.uav_id, str(opts.plan), opts.sortie)
    if opts.mavlink is not None:
        from .autopilot.mavlink import pymavlink_device

        pymavlink_device(opts.mavlink)  # a bad URL is bad input (exit 2)

    with contextlib.ExitStack() as files:
        publish = _publisher(files, opts.telemetry)  # before any output: exit 2 is silent
        name = doc["mission"].get("name")
        return _run(opts, mission, limits, out, err,
                    None if publish is None else name if isinstance(name, str) else "",
                    publish or (lambda _record: None))


def _make_tracker(mission: FlightMission, uav_id: int, name: str) -> TelemetryTracker:
    """The telemetry tracker in the ENU frame of the mission's home (imports the filter)."""
    from uavcov.common.geometry import EnuFrame

    from .telemetry import TelemetryTracker

    return TelemetryTracker(EnuFrame(mission.home_lat_deg, mission.home_lon_deg),
                            telemetry_filter(), uav=uav_id, mission=name)


def _run(opts: FlyOptions, mission: FlightMission, limits: FlightLimits | None, out: TextIO,
         err: TextIO, telemetry_mission: str | None,
         publish: Callable[[TelemetryRecord], None]) -> int:
    """Fly; ``telemetry_mission`` is the mission name for the telemetry records, None for
    no telemetry."""
    tracker: DeferredTracker | None = None

    def prepare() -> None:
        """The heavy imports, run while the simulator boots; the filter's go on in a
        :class:`DeferredTracker`'s thread while the flight starts."""
        nonlocal tracker
        if telemetry_mission is not None:
            tracker = DeferredTracker(
                lambda: _make_tracker(mission, opts.uav_id, telemetry_mission))
        from .autopilot import mavlink  # noqa: F401 - loads pymavlink

    def emit(line: str) -> None:
        print(f"uav {opts.uav_id}: {line}", file=out, flush=True)

    started = time.monotonic()

    def clock() -> float:
        return (time.monotonic() - started) * opts.speedup

    def deadline() -> bool:
        return opts.timeout_s is not None and time.monotonic() - started > opts.timeout_s

    emit(f"flying {len(mission.poi_ids)} PoIs ({len(mission.items)} mission items) "
         f"from {mission.home_lat_deg:.6f}, {mission.home_lon_deg:.6f}")
    try:
        with contextlib.ExitStack() as stack:
            url = opts.mavlink
            if url is None:
                url = stack.enter_context(simulator(mission, opts.speedup, opts.sim_args,
                                                    while_booting=prepare))
                emit(f"simulator ready at {url} (speedup {opts.speedup:g})")
            else:
                prepare()
            from .autopilot.mavlink import MavlinkAutopilot, MavlinkTimeouts

            ap = stack.enter_context(MavlinkAutopilot(
                url, mission.home_lat_deg, mission.home_lon_deg,
                timeouts=MavlinkTimeouts(ready_s=opts.ready_timeout_s)))
            emit(f"connected to {url}: {ap.dialect.name}")
            core = FlightCore(mission, limits)
            outcome = fly(core, ap, clock, emit,
                          ready_timeout_s=opts.ready_timeout_s, deadline=deadline,
                          tracker=tracker, publish=publish)
    except AutopilotError as exc:
        emit(f"flight failed: {exc}")
        outcome = Outcome(False, str(exc), ())
        core = None
    if outcome.ok:
        photos = "" if core is None or mission.camera is None else \
            f"{len(core.captured_poi_ids)}/{len(mission.poi_ids)} with a confirmed photo, "
        emit(f"done: {len(outcome.visited_poi_ids)}/{len(mission.poi_ids)} PoIs visited, "
             f"{photos}landed and disarmed")
        return 0
    print(f"uav-agent: flight failed: {outcome.message}", file=err, flush=True)
    return 1
