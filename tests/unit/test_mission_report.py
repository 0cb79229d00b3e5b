"""``ground-station report``: the record reader and the report, on a state folder that a
real ground station (on the in-memory bus) recorded while scripted agents flew: UAV 2
fails half-way, its PoIs are re-planned onto UAV 1, which visits only one of them."""

from __future__ import annotations

import io
import json
import re
import shutil
import tempfile
import threading
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.image import imread
from shapely.geometry import Polygon

from uavcov.common.bus import MemoryNetwork
from uavcov.common.errors import InputError
from uavcov.common.footprint import parse_footprint
from uavcov.common.geometry import EnuFrame
from uavcov.common.keys import KeySpace
from uavcov.common.mission import (
    AllocationSettings,
    MeshSettings,
    Mission,
    NoFlyZone,
    RoutingSettings,
    UavSpec,
)
from uavcov.common.schema import Assignment, Progress, Telemetry, Tour, decode_as, encode
from uavcov.ground import cli
from uavcov.ground.mission_record import load_record
from uavcov.ground.mission_report import (
    FIGURE_DPI,
    figure_size_in,
    report_markdown,
    uav_rows,
    write_mission_report,
)
from uavcov.ground.plan_files import write_plan_outputs
from uavcov.ground.planner import plan_mission
from uavcov.ground.station import StationOptions, run_station

KEYS = KeySpace("rep")


class _Agent:
    """A scripted agent: a tour per assignment revision, telemetry over its PoIs, and
    progress. ``fail_after``: visit that many PoIs, then report a failure. Otherwise,
    after its own PoIs, wait for a re-plan (revision 1), visit its first new PoI only,
    and end ``done``."""

    def __init__(self, net: MemoryNetwork, uav: int, fail_after: int | None) -> None:
        self.bus = net.session()
        self.uav = uav
        self.fail_after = fail_after
        self.revisions: dict[int, Assignment] = {}
        self.replanned = threading.Event()
        self.seq = 0
        self.t_s = 0.0
        self.visited: list[int] = []
        self.bus.subscribe(KEYS.assignment(uav), self._on_assignment)
        self.token = self.bus.declare_alive(KEYS.alive_uav(uav))

    def _on_assignment(self, key: str, payload: bytes) -> None:
        a = decode_as(payload, Assignment, key)
        if a.revision in self.revisions:
            return  # re-sent on join
        self.revisions[a.revision] = a
        if a.revision == 0:
            threading.Thread(target=self._fly, args=(a,), daemon=True).start()
        else:
            self.replanned.set()

    def _progress(self, a: Assignment, state: str, event: str = "state",
                  message: str = "") -> None:
        self.seq += 1
        self.bus.put(KEYS.progress(self.uav), encode(Progress(
            uav=self.uav, mission_id=a.mission_id, revision=a.revision, seq=self.seq,
            event=event, state=state, poi_id=None, visited=tuple(self.visited),
            message=message, t_s=self.t_s, sent_unix_s=1.0)))

    def _tour(self, a: Assignment, length_m: float) -> None:
        self.bus.put(KEYS.tour(self.uav), encode(Tour(
            uav=a.uav, mission_id=a.mission_id, revision=a.revision, poi_order=a.poi_ids,
            path_enu_m=(a.pad_enu_m, *a.pois_enu_m, a.pad_enu_m), length_m=length_m,
            flight_time_s=length_m / 10.0, solve_s=0.01 * a.uav, generations=50,
            history_m=(length_m * 1.2, length_m))))

    def _visit(self, a: Assignment, ids: tuple[int, ...], battery_pct: float) -> None:
        frame = EnuFrame(a.origin_lat_deg, a.origin_lon_deg)
        where = dict(zip(a.poi_ids, a.pois_enu_m, strict=True))
        for i in ids:
            self.t_s += 1.0
            self.visited.append(i)
            lat, lon, _ = frame.to_geodetic([where[i]])[0]
            self.bus.put(KEYS.telemetry(self.uav), encode(Telemetry(
                uav=a.uav, mission=a.mission, mission_id=a.mission_id, t_s=self.t_s,
                lat_deg=float(lat), lon_deg=float(lon), alt_m=a.altitude_m,
                vel_enu_mps=(0.0, 0.0, 0.0), pos_std_m=0.2, vel_std_mps=0.1, mode="AUTO",
                armed=True, battery_pct=battery_pct, current_seq=len(self.visited),
                visited=tuple(self.visited), sent_unix_s=1.0)))

    def _fly(self, a: Assignment) -> None:
        self._progress(a, "solving")
        self._tour(a, 1000.0 * a.uav)
        self._progress(a, "flying")
        if self.fail_after is not None:
            self._visit(a, a.poi_ids[:self.fail_after], 70.0)
            self._progress(a, "failed", "failed", "autopilot: motor failure")
            return
        self._visit(a, a.poi_ids, 80.0)
        if not self.replanned.wait(10.0):
            self._progress(a, "done")  # no re-plan came: the test fails on the report
            return
        b = self.revisions[1]
        self._tour(b, 700.0)
        new = tuple(i for i in b.poi_ids if i not in self.visited)
        self._visit(b, new[:1], 60.0)
        self._progress(b, "done")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The state folder of the mission in the module docstring (plan files included, as
    `ground-station start` writes them)."""
    mission = Mission(
        name="rep", source="rep.toml", frame=EnuFrame(45.0, 5.0),
        area=Polygon([(0, 0), (600, 0), (600, 400), (0, 400)]),
        no_fly=(NoFlyZone("mast", Polygon([(-100, 100), (-60, 100), (-60, 140), (-100, 140)])),),
        base_m=(-30.0, -30.0), footprint=parse_footprint("circle:90"),
        mesh=MeshSettings(pois=12), allocation=AllocationSettings(mode="kmeans"),
        fleet=tuple(UavSpec(i, 10.0, 900.0, 30.0) for i in (1, 2)), seed=1,
        routing=RoutingSettings(ga="paper"))
    plan = plan_mission(mission)
    state = tmp_path_factory.mktemp("mission") / "state"
    write_plan_outputs(plan, state, figure=None)
    net = MemoryNetwork()
    agents: list[_Agent] = []

    def on_ready() -> None:
        agents.extend([_Agent(net, 1, None), _Agent(net, 2, 2)])

    status = run_station(plan, net.session(), StationOptions(
        state_dir=state, namespace="rep", timeout_s=20.0, status_interval_s=5.0,
        figure=False), on_ready=on_ready, out=io.StringIO())
    assert status == 1  # incomplete: UAV 1 left all but one re-planned PoI unvisited
    return state


@pytest.fixture
def report(recorded: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((recorded / "report.json").read_text())
    return doc


def _copy(recorded: Path, tmp_path: Path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(recorded, out)
    return out


def _table(md: str, heading: str) -> list[list[str]]:
    """The body rows of the first table under ``## heading``, cells stripped."""
    section = md.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("|")]
    return [[c.strip() for c in r.strip("|").split("|")] for r in rows[2:]]


# ---- the reader ---------------------------------------------------------------------------


def test_the_record_holds_every_revision_tour_track_and_visit(recorded: Path,
                                                              report: dict[str, Any]) -> None:
    rec = load_record(recorded)

    assert rec.mission == "rep"
    assert rec.mission_id == report["mission_id"]
    assert rec.state == "failed"
    assert rec.uav_ids == (1, 2)
    assert [a.revision for a in rec.assignments[1]] == [0, 1]
    assert [t.revision for t in rec.tours[1]] == [0, 1]
    assert rec.tours[1][-1].history_m.tolist() == [840.0, 700.0]
    telemetry = (recorded / "telemetry.jsonl").read_text().splitlines()
    assert sum(t.t_s.shape[0] for t in rec.tracks.values()) == len(telemetry)
    assert len(rec.visited_by()) == report["pois_visited"]
    assert rec.static is not None
    assert rec.static.region_m is not None
    assert rec.static.region_m.area == pytest.approx(600 * 400, rel=1e-6)
    assert len(rec.static.poi_ids) == report["pois"] == 12
    assert rec.static.footprint == "circle:90"
    (zone,) = rec.static.no_fly
    assert zone.name == "mast"
    assert zone.polygon.area == pytest.approx(40 * 40, rel=1e-6)
    (rp,) = rec.replans()
    assert rp.from_uav == 2
    assert set(rp.moved) == {1}
    assert rec.state_spans()[1][-1].state == "done"
    assert rec.state_spans()[2][-1].state == "failed"
    states = [s.state for s in rec.state_spans()[1]]  # the ones that lasted a millisecond
    order = ["not joined", "waiting", "solving", "flying", "done"]
    assert states == sorted(states, key=order.index)
    assert states[0] == "not joined"
    assert not rec.warnings
    assert rec.sources == ("assignments.jsonl", "events.jsonl", "mission.db", "plan.geojson",
                           "plan.json", "progress.jsonl", "report.json", "telemetry.jsonl",
                           "tours.jsonl")


def test_the_flown_distance_of_each_track_is_the_ground_s(recorded: Path,
                                                         report: dict[str, Any]) -> None:
    rec = load_record(recorded)
    for row in report["uavs"]:
        assert rec.tracks[row["uav"]].flown_m == pytest.approx(row["flown_distance_m"],
                                                               abs=0.1)


def test_unknown_fields_and_files_of_newer_recordings_are_ignored(recorded: Path,
                                                                 tmp_path: Path) -> None:
    state = _copy(recorded, tmp_path)
    tours = [json.loads(line) for line in (state / "tours.jsonl").open()]
    (state / "tours.jsonl").write_text(
        "".join(json.dumps({**t, "rx_unix_s": 1.0e9, "future": [1]}) + "\n" for t in tours))
    (state / "views.jsonl").write_text('{"anything": true}\n')

    rec = load_record(state)

    assert "views.jsonl" not in rec.sources

    assert [t.rx_unix_s for t in rec.tours[1]] == [1.0e9, 1.0e9]


def test_a_truncated_last_line_is_skipped_with_a_warning(recorded: Path,
                                                         tmp_path: Path) -> None:
    state = _copy(recorded, tmp_path)
    lines = (state / "telemetry.jsonl").read_text().splitlines()
    with (state / "telemetry.jsonl").open("a") as f:
        f.write(lines[-1][:40])  # the ground was writing it

    rec = load_record(state)

    assert sum(t.t_s.shape[0] for t in rec.tracks.values()) == len(lines)
    (warning,) = rec.warnings
    assert f"telemetry.jsonl line {len(lines) + 1}: truncated last line skipped" in warning


def test_a_running_mission_is_reported_from_its_records(recorded: Path, tmp_path: Path,
                                                        report: dict[str, Any]) -> None:
    """No report.json and no end event yet: the rows are computed, and agree with what
    the ground station reported at the end."""
    state = _copy(recorded, tmp_path)
    (state / "report.json").unlink()
    events = (state / "events.jsonl").read_text().splitlines()
    assert json.loads(events[-1])["kind"] == "mission_ended"
    (state / "events.jsonl").write_text("\n".join(events[:-1]) + "\n")

    rec = load_record(state)
    rows = {r.uav: r for r in uav_rows(rec)}

    assert rec.state == "running"
    assert rec.ended_unix_s is None
    for want in report["uavs"]:
        got = rows[want["uav"]]
        assert (got.state, got.pois_assigned, got.pois_visited, got.revision) == (
            want["state"], want["pois_assigned"], want["pois_visited"], want["revision"])
        assert got.planned_tour_m == pytest.approx(want["planned_tour_m"])
        assert got.flown_m == pytest.approx(want["flown_distance_m"], abs=0.1)
        assert got.battery_end_pct == want["battery_end_pct"]
    assert "running (no end recorded" in report_markdown(rec)


def test_without_the_jsonl_files_mission_db_gives_the_assignments_tours_and_events(
        recorded: Path, tmp_path: Path, report: dict[str, Any]) -> None:
    state = _copy(recorded, tmp_path)
    for path in state.glob("*.jsonl"):
        path.unlink()

    rec = load_record(state)

    assert rec.sources == ("mission.db", "plan.geojson", "plan.json", "report.json")
    assert rec.mission_id == report["mission_id"]
    assert [a.revision for a in rec.assignments[1]] == [0, 1]
    assert [t.revision for t in rec.tours[1]] == [0, 1]
    assert rec.state == "failed"
    assert [rp.from_uav for rp in rec.replans()] == [2]
    assert all(rec.tracks[u].t_s.shape[0] > 0 for u in (1, 2))
    assert "| Final state | failed |" in report_markdown(rec)


# ---- bad input ----------------------------------------------------------------------------


def test_a_missing_state_folder_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="state folder: does not exist"):
        load_record(tmp_path / "nowhere")


def test_a_folder_without_recorded_files_is_not_a_state_folder(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello\n")
    with pytest.raises(InputError, match="holds no recorded mission"):
        load_record(tmp_path)


def test_a_corrupt_line_is_named_by_file_and_line_number(recorded: Path,
                                                          tmp_path: Path) -> None:
    state = _copy(recorded, tmp_path)
    lines = (state / "telemetry.jsonl").read_text().splitlines()
    lines[2] = lines[2][:30]
    (state / "telemetry.jsonl").write_text("\n".join(lines) + "\n")

    with pytest.raises(InputError) as err:
        load_record(state)

    assert err.value.source == str(state / "telemetry.jsonl")
    assert err.value.field == "line 3"
    assert "is not valid JSON" in err.value.problem


@pytest.mark.parametrize(("field", "value", "problem"), [
    ("t_s", None, "missing"), ("uav", "two", '"two" is not an integer'),
    ("kind", 7, "7 is not a string")])
def test_a_missing_or_wrong_field_is_named_with_its_line(
        recorded: Path, tmp_path: Path, field: str, value: object, problem: str) -> None:
    state = _copy(recorded, tmp_path)
    lines = (state / "events.jsonl").read_text().splitlines()
    doc = json.loads(lines[1])
    if value is None:
        del doc[field]
    else:
        doc[field] = value
    lines[1] = json.dumps(doc)
    (state / "events.jsonl").write_text("\n".join(lines) + "\n")

    with pytest.raises(InputError) as err:
        load_record(state)

    assert str(err.value) == f"{state / 'events.jsonl'}: line 2: {field}: {problem}"


_JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                     lambda inner: st.lists(inner, max_size=4)
                     | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=12)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=st.sampled_from(["events", "telemetry", "tours", "progress", "assignments"]),
       line=st.one_of(st.binary(max_size=60),
                      _JSON.map(lambda v: json.dumps(v).encode()),
                      st.dictionaries(st.sampled_from(
                          ["t_s", "kind", "uav", "text", "revision", "poi_ids", "pois_enu_m",
                           "poi_order", "path_enu_m", "length_m", "lat_deg", "lon_deg",
                           "alt_m", "seq", "event", "state", "history_m", "visited"]),
                          _JSON, max_size=10).map(lambda v: json.dumps(v).encode())))
def test_any_bad_line_is_an_input_error_never_a_crash(recorded: Path, stream: str,
                                                      line: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        state = _copy(recorded, Path(tmp))
        path = state / f"{stream}.jsonl"
        lines = path.read_bytes().splitlines()
        path.write_bytes(b"\n".join([lines[0], line, *lines[1:]]) + b"\n")
        error: InputError | None = None
        try:
            report_markdown(load_record(state))
        except InputError as exc:
            error = exc
        assert error is None or f"{stream}.jsonl" in str(error)


# ---- the report ---------------------------------------------------------------------------


def test_the_figure_is_a_png_of_the_documented_size(recorded: Path, tmp_path: Path) -> None:
    png, md = write_mission_report(recorded, tmp_path / "out")

    assert (png.name, md.name) == ("mission-report.png", "mission-report.md")
    img = imread(png)
    width_in, height_in = figure_size_in(2)
    assert img.shape[:2] == (round(height_in * FIGURE_DPI), round(width_in * FIGURE_DPI))
    assert img[..., :3].std() > 0.05  # not blank
    assert "](../out/mission-report.png)" not in md.read_text()
    assert "![tours, coverage and timeline](mission-report.png)" in md.read_text()


def test_the_markdown_numbers_are_report_json_s(recorded: Path, tmp_path: Path,
                                                report: dict[str, Any]) -> None:
    _, md_path = write_mission_report(recorded, tmp_path)
    md = md_path.read_text()

    assert f"| Mission id | `{report['mission_id']}` |" in md
    assert f"| Duration | {report['duration_s']:.1f} s" in md
    assert "| Final state | failed |" in md
    assert re.search(rf"\| Coverage \| {report['pois_visited']} of {report['pois']} PoIs ", md)
    rows = {int(r[0]): r for r in _table(md, "UAVs")}
    for want in report["uavs"]:
        _, state, rev, assigned, visited, planned, flown, solve, batt = rows[want["uav"]]
        assert (state, int(rev), int(assigned), int(visited)) == (
            want["state"], want["revision"], want["pois_assigned"], want["pois_visited"])
        assert planned == f"{want['planned_tour_m'] / 1000:.2f}"
        assert flown == f"{want['flown_distance_m'] / 1000:.2f}"
        assert solve == f"{want['ga_solve_s']:.3f}"
        assert batt == f"{want['battery_end_pct']:.0f}"


def test_the_markdown_lists_the_replan_and_the_failure(recorded: Path,
                                                       report: dict[str, Any]) -> None:
    md = report_markdown(load_record(recorded))

    ((at, why, moved, left),) = _table(md, "Re-plans")
    (rp,) = report["replans"]
    assert at == f"{rp['at_s']:.1f}"
    assert why == "UAV 2: abort: autopilot: motor failure"
    assert moved.startswith(f"{len(rp['moved']['1'])} to UAV 1 (")
    assert left == "-"
    problems = _table(md, "Warnings, failures and losses")
    assert ["2", "failed", "UAV 2: autopilot: motor failure"] in [p[1:] for p in problems]
    assert any(p[2] == "uav_lost" for p in problems)


def test_a_mission_without_a_camera_has_no_camera_row_photo_column_or_section(
        recorded: Path, tmp_path: Path) -> None:
    md = report_markdown(load_record(recorded))
    # a recording from before the camera existed: no camera member in plan.json, no
    # camera fields in report.json
    state = _copy(recorded, tmp_path)
    plan = json.loads((state / "plan.json").read_text())
    assert plan["mission"].pop("camera") is None
    (state / "plan.json").write_text(json.dumps(plan))
    doc = json.loads((state / "report.json").read_text())
    for key in ("camera", "captures", "pois_captured", "uncaptured"):
        doc.pop(key)
    (state / "report.json").write_text(json.dumps(doc))
    old = load_record(state)

    assert old.camera is None
    assert old.photos == ()
    assert report_markdown(old).replace(str(state), "X") == md.replace(str(recorded), "X")
    assert "| Camera |" not in md
    assert "| Photos |" not in md
    assert "## Photos" not in md
    assert "photographed" not in md
    header = md.split("## UAVs\n\n", 1)[1].splitlines()[0]
    assert header == ("| UAV | state | revision | PoIs assigned | PoIs visited | planned tour "
                      "(km) | flown (km) | GA solve (s) | battery at end (%) |")


# ---- the command line ---------------------------------------------------------------------


def test_the_report_command_writes_both_files_and_says_so(
        recorded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["report", str(recorded), "--out", str(tmp_path / "r")]) == 0

    out = capsys.readouterr().out
    assert f"wrote {tmp_path / 'r' / 'mission-report.png'}" in out
    assert f"wrote {tmp_path / 'r' / 'mission-report.md'}" in out


def test_the_report_command_exits_2_with_one_line_on_bad_input(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["report", str(tmp_path / "nowhere")]) == 2

    err = capsys.readouterr().err
    assert err == (f"ground-station: error: {tmp_path / 'nowhere'}: state folder: "
                   "does not exist\n")
