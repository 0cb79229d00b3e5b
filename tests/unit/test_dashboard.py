"""The dashboard's pure parts (frames, the model's fold, operator command tracking) and
its web server on loopback (token, origin, bad requests, the event stream)."""

from __future__ import annotations

import json
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from uavcov.common.errors import InputError
from uavcov.common.schema import Assignment, CommandAck, Progress, Telemetry, Tour
from uavcov.ground.dashboard.feed import FrameRecorder, LiveFeed, RecordedMission
from uavcov.ground.dashboard.frames import Cursor, DashboardModel, FrameBuilder
from uavcov.ground.dashboard.server import (
    DashboardServer,
    HttpOptions,
    parse_http_address,
)
from uavcov.ground.fleet_commands import (
    CommandRequest,
    CommandResult,
    CommandTracker,
    parse_request,
)
from uavcov.ground.mission_control import MissionControl


def _assignment(uav: int, pois: list[tuple[int, tuple[float, float]]]) -> Assignment:
    return Assignment(
        uav=uav, mission="m", mission_id="m-1", revision=0, origin_lat_deg=45.0,
        origin_lon_deg=7.6, origin_alt_m=0.0, base_enu_m=(0.0, 0.0),
        pad_enu_m=(5.0 * (uav - 1), 0.0), poi_ids=tuple(i for i, _ in pois),
        pois_enu_m=tuple(p for _, p in pois), no_fly_enu_m=(), altitude_m=30.0,
        speed_mps=10.0, endurance_s=1500.0, takeoff_delay_s=0.0, land_on_clearance=True,
        hold_timeout_s=900.0, ga="paper", population=None, generations=None,
        time_budget_s=None, clearance_m=5.0, seed=1)


def _core() -> MissionControl:
    a = {1: _assignment(1, [(0, (100.0, 0.0)), (1, (200.0, 0.0))]),
         2: _assignment(2, [(2, (0.0, 100.0)), (3, (0.0, 200.0))])}
    core = MissionControl(a, started_s=1000.0)
    for uav in a:
        core.on_alive(uav, True, 1000.0)
    return core


def _telemetry(core: MissionControl, uav: int, e: float, n: float, t_s: float,
               visited: tuple[int, ...] = ()) -> Telemetry:
    lat, lon, _ = core.frame.point_to_geodetic(e, n, 30.0)
    return Telemetry(uav=uav, mission="m", mission_id="m-1", t_s=t_s, lat_deg=lat,
                     lon_deg=lon, alt_m=30.0, vel_enu_mps=(10.0, 0.0, 0.0), pos_std_m=0.4,
                     vel_std_mps=0.1, mode="AUTO", armed=True, battery_pct=90.0,
                     current_seq=2, visited=visited, sent_unix_s=0.0)


def _tour(uav: int, order: tuple[int, ...], path: tuple[tuple[float, float], ...]) -> Tour:
    return Tour(uav=uav, mission_id="m-1", revision=0, poi_order=order, path_enu_m=path,
                length_m=400.0, flight_time_s=40.0, solve_s=0.01, generations=10,
                history_m=(500.0, 450.0, 400.0))


# ---- frames and the model -----------------------------------------------------------


def test_frames_carry_only_what_changed_and_the_model_folds_them_into_the_whole() -> None:
    core = _core()
    builder = FrameBuilder(core)
    model = DashboardModel({"uavs": []})
    core.on_tour(_tour(1, (0, 1), ((0.0, 0.0), (100.0, 0.0), (200.0, 0.0))), 1000.5)
    core.on_telemetry(_telemetry(core, 1, 0.0, 0.0, 10.0), 1001.0)
    f1 = builder.frame(1001.0, [{"kind": "tour_received", "t_s": 1000.5}], "flying")
    assert f1["reset"]
    assert set(f1["tours"]) == {"1"}
    model.apply(f1)
    core.on_telemetry(_telemetry(core, 1, 100.0, 0.0, 20.0, visited=(0,)), 1002.0)
    f2 = builder.frame(1002.0, [{"kind": "poi_visited"}, {"kind": "state"}], "flying")
    assert not f2["reset"]
    assert f2["tours"] == {}
    assert f2["visits"] == [[0, 1, 1002.0]]
    assert [e["kind"] for e in f2["events"]] == ["state"]  # visits are not events
    assert f2["tracks"] == {"1": [[100.0, 0.0]]}
    model.apply(f2)
    view = f2["view"]
    assert view["coverage"] == 0.25
    assert view["visited"] == 1
    assert view["pois"] == 4
    assert view["owners"] == [1, 1, 2, 2]
    uav1 = view["uavs"][0]
    assert uav1["pos"] == [100.0, 0.0]
    assert uav1["heading_deg"] == 90.0
    assert uav1["mode"] == "AUTO"
    assert uav1["battery_pct"] == 90.0
    assert uav1["pos_std_m"] == 0.4
    full, cursor = model.since(Cursor())
    assert full["reset"]
    assert full["tracks"]["1"] == [[0.0, 0.0], [100.0, 0.0]]
    assert len(full["events"]) == 2
    assert full["visits"] == [[0, 1, 1002.0]]
    again, _ = model.since(cursor)
    assert again["events"] == []
    assert again["tracks"] == {}
    assert again["tours"] == {}


def test_a_uav_out_of_contact_shows_how_long_and_none_once_it_is_back() -> None:
    core = _core()
    builder = FrameBuilder(core)
    core.on_telemetry(_telemetry(core, 1, 0.0, 0.0, 10.0), 1001.0)
    core.on_progress(Progress(uav=1, mission_id="m-1", revision=0, seq=1, event="state",
                              state="flying", poi_id=None, visited=(), message="", t_s=10.0,
                              sent_unix_s=0.0), 1001.0)
    assert builder.frame(1001.0, [], "flying")["view"]["uavs"][0]["contact_s"] is None
    core.on_alive(1, False, 1002.0)
    uav1 = builder.frame(1014.5, [], "flying")["view"]["uavs"][0]
    assert uav1["contact_s"] == 12.5
    assert uav1["state"] == "flying"
    assert core.status_rows(1014.5)[0]["state"] == "flying, out of contact 12 s"
    core.on_alive(1, True, 1015.0)
    assert builder.frame(1015.0, [], "flying")["view"]["uavs"][0]["contact_s"] is None


def test_the_eta_follows_the_tour_left_at_the_measured_vehicle_clock_rate() -> None:
    core = _core()
    builder = FrameBuilder(core)
    core.on_tour(_tour(1, (0, 1), ((0.0, 0.0), (100.0, 0.0), (200.0, 0.0))), 1000.0)
    core.on_tour(_tour(2, (2, 3), ((0.0, 0.0), (0.0, 100.0), (0.0, 200.0))), 1000.0)
    for uav in (1, 2):
        core.on_telemetry(_telemetry(core, uav, 0.0, 0.0, 0.0), 1000.0)
    builder.frame(1000.0, [], "flying")
    # 10 vehicle s per wall s (speedup 10): 200 m out to PoI 1 and 200 m back = 40 s
    # of flight = 4 wall s for UAV 1; UAV 2 (its pad at 5 m east) a little more
    for uav in (1, 2):
        core.on_telemetry(_telemetry(core, uav, 0.0, 0.0, 60.0), 1006.0)
    view = builder.frame(1006.0, [], "flying")["view"]
    assert view["uavs"][0]["eta_s"] == pytest.approx(4.0, abs=0.05)
    assert view["eta_s"] == pytest.approx(max(u["eta_s"] for u in view["uavs"]))
    core.paused = True
    assert builder.frame(1007.0, [], "flying")["view"]["eta_s"] is None


def test_a_reset_frame_replaces_tracks_visits_and_tours_but_keeps_events() -> None:
    model = DashboardModel({})
    model.apply({"t": 1, "reset": True, "events": [{"kind": "a"}], "visits": [[0, 1, 1]],
                 "tracks": {"1": [[0, 0]]}, "tours": {"1": {"serial": 1}}})
    model.apply({"t": 2, "reset": True, "events": [{"kind": "b"}], "visits": [],
                 "tracks": {"1": [[5, 5]]}, "tours": {}})
    assert model.tracks == {1: [[5, 5]]}
    assert model.visits == []
    assert model.tours == {}
    assert [e["kind"] for e in model.events] == ["a", "b"]


def test_recorded_frames_replay_to_the_state_at_any_time(tmp_path: Path) -> None:
    feed = LiveFeed({"mission": "m", "uavs": []})
    rec = FrameRecorder(tmp_path / "dashboard.jsonl", feed, every_s=1.0)
    for k in range(5):
        feed.push({"t": 100.0 + k, "reset": k == 0, "view": {"k": k},
                   "events": [{"kind": f"e{k}"}], "visits": [[k, 1, 100.0 + k]],
                   "tracks": {"1": [[k, 0]]}, "tours": {}})
        rec.maybe_write(100.0 + k)
    rec.close()
    mission = RecordedMission.load(tmp_path)
    assert (mission.t_start, mission.t_end) == (100.0, 104.0)
    full, nxt = mission.at(102.5)
    assert full["view"] == {"k": 2}
    assert nxt == 3
    assert full["tracks"]["1"] == [[0, 0], [1, 0], [2, 0]]
    assert [e["kind"] for e in full["events"]] == ["e0", "e1", "e2"]
    assert mission.at(0.0)[0]["view"] == {"k": 0}  # before the start: the first frame


def test_a_corrupt_recording_is_refused_naming_the_file_and_line(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such folder"):
        RecordedMission.load(tmp_path / "nowhere")
    with pytest.raises(InputError, match=r"dashboard\.jsonl.*missing"):
        RecordedMission.load(tmp_path)
    path = tmp_path / "dashboard.jsonl"
    path.write_text('{"kind": "static", "uavs": []}\n{"kind": "frame", "t": 1}\n'
                    '{not json\n{"kind": "frame", "t": 2}\n')
    with pytest.raises(InputError, match=r"dashboard\.jsonl:3.*not JSON"):
        RecordedMission.load(tmp_path)
    path.write_text('{"kind": "static", "uavs": []}\n{"kind": "frame", "t": 1}\n'
                    '{"kind": "frame", "t": 2, "vi')  # still being written: left out
    assert len(RecordedMission.load(tmp_path).frames) == 1
    path.write_text('{"kind": "static"}\n{"kind": "frame"}\n')
    with pytest.raises(InputError, match=r":2.*t: missing"):
        RecordedMission.load(tmp_path)


# ---- operator commands --------------------------------------------------------------


def test_operator_requests_are_checked_field_by_field() -> None:
    fleet = (1, 2, 3)
    assert parse_request({"command": "rtl", "uavs": [2, 2]}, fleet, "x") == ("rtl", (2,))
    assert parse_request({"command": "pause", "all": True}, fleet, "x") == ("pause", None)
    for doc, field in (([], "request"), ({"command": "land", "all": True}, "command"),
                       ({"command": "rtl"}, "uavs"), ({"command": "rtl", "uavs": [9]}, "uavs"),
                       ({"command": "rtl", "uavs": [True]}, "uavs"),
                       ({"command": "rtl", "all": "yes"}, "all"),
                       ({"command": "rtl", "all": True, "uavs": [1]}, "uavs"),
                       ({"command": "rtl", "all": True, "force": 1}, "force")):
        with pytest.raises(InputError) as err:
            parse_request(doc, fleet, "POST /api/command")
        assert err.value.field == field
        assert "POST /api/command" in str(err.value)


def _ack(cmd: Any, accepted: bool = True, message: str = "ok") -> CommandAck:
    return CommandAck(uav=cmd.uav, mission_id=cmd.mission_id, seq=cmd.seq,
                      command=cmd.command, accepted=accepted, message=message,
                      sent_unix_s=0.0)


def test_a_command_is_resent_until_acked_and_completes_with_every_answer() -> None:
    tracker = CommandTracker("m-1", resend_s=1.0, timeout_s=5.0)
    results: list[CommandResult] = []
    req = CommandRequest("pause", None, done=results.append)
    sent, finished = tracker.start(req, {1: None, 2: None, 3: "lost"}, 0.0)
    assert [c.uav for c in sent] == [1, 2]
    assert finished == []
    assert len({c.seq for c in sent}) == 2
    assert tracker.tick(0.5) == ([], [])
    resent, _ = tracker.tick(1.0)
    assert [(c.uav, c.seq) for c in resent] == [(c.uav, c.seq) for c in sent]
    answer, finished = tracker.on_ack(_ack(sent[0]))
    assert answer is not None
    assert answer.accepted
    assert finished == []
    assert tracker.on_ack(_ack(sent[0])) == (None, [])     # a repeated ack: nothing new
    resent, _ = tracker.tick(2.0)
    assert [c.uav for c in resent] == [2]
    _, finished = tracker.on_ack(_ack(sent[1], accepted=False, message="already returning"))
    ((request, result),) = finished
    assert request is req
    assert [(a.uav, a.accepted, a.answered) for a in result.answers] == [
        (1, True, True), (2, False, True), (3, False, False)]
    assert "lost" in result.answers[2].message
    assert not result.ok
    assert tracker.in_flight == 0


def test_a_command_nobody_answers_times_out_and_one_with_no_reachable_uav_ends_at_once() -> None:
    tracker = CommandTracker("m-1", resend_s=1.0, timeout_s=3.0)
    sent, _ = tracker.start(CommandRequest("rtl", (2,)), {1: None, 2: None}, 0.0)
    assert [c.uav for c in sent] == [2]
    _, finished = tracker.tick(3.0)
    ((_, result),) = finished
    assert not result.answers[0].answered
    assert "no answer" in result.answers[0].message
    sent, finished = tracker.start(CommandRequest("rtl", (1,)), {1: "done"}, 4.0)
    assert sent == []
    assert len(finished) == 1
    assert not finished[0][1].ok


def test_a_command_to_a_uav_out_of_contact_is_queued_resent_and_expires() -> None:
    tracker = CommandTracker("m-1", resend_s=1.0, timeout_s=3.0, queue_s=10.0)
    req = CommandRequest("rtl", None)
    sent, finished = tracker.start(req, {1: None, 2: None}, 0.0, frozenset({2}))
    assert sorted(c.uav for c in sent) == [1, 2]  # tried at once: the link may be back
    queued = next(c for c in sent if c.uav == 2)
    _, finished = tracker.on_ack(_ack(next(c for c in sent if c.uav == 1)))
    ((_, result),) = finished  # the request ends: UAV 2's answer is "queued"
    assert result.queued == (2,)
    assert "queued: UAV 2 is out of contact" in result.answers[1].message
    assert tracker.tick_queued(0.5) == ([], [])
    again, expired = tracker.tick_queued(1.0)
    assert [(c.uav, c.seq) for c in again] == [(2, queued.seq)]
    assert expired == []
    # back in contact: its ack is the answer to the queued command
    answer, finished = tracker.on_ack(_ack(queued))
    assert answer is not None
    assert answer.accepted
    assert finished == []
    assert tracker.tick_queued(5.0) == ([], [])
    sent, _ = tracker.start(CommandRequest("pause", (2,)), {2: None}, 6.0, frozenset({2}))
    again, expired = tracker.tick_queued(16.0)
    assert again == []
    assert [(q.uav, q.command) for q in expired] == [(2, "pause")]


def test_recall_moves_the_unvisited_pois_to_the_others_and_ends_the_uav_recalled() -> None:
    core = _core()
    core.on_telemetry(_telemetry(core, 1, 100.0, 0.0, 5.0, visited=(0,)), 1001.0)
    core.outbox.clear()
    events = core.recall(1, 1002.0)
    kinds = [e.kind for e in events]
    assert kinds == ["recalled", "replan"]
    assert core.uavs[1].assignment.poi_ids == (0,)
    assert 1 in core.uavs[2].assignment.poi_ids
    assert core.reachable()[1] == "recalled"
    assert core.reachable()[2] is None
    assert core.recall(1, 1003.0) == []  # once only
    assert {a.uav for a in core.take_outbox()} == {1, 2}


# ---- the web server -----------------------------------------------------------------


@pytest.fixture
def served() -> Iterator[tuple[DashboardServer, list[CommandRequest]]]:
    asked: list[CommandRequest] = []

    def submit(req: CommandRequest) -> None:  # the station: answers on another thread
        asked.append(req)
        threading.Thread(target=req.done, args=(CommandResult(req.command, ()),)).start()

    feed = LiveFeed({"mission": "m", "mission_id": "m-1", "uavs": [{"id": 1}, {"id": 2}]},
                    submit=submit)
    feed.push({"t": 1.0, "reset": True, "view": {"coverage": 0.5}, "events": [],
               "visits": [], "tracks": {}, "tours": {}})
    server = DashboardServer(feed, HttpOptions("127.0.0.1", 0, token="s3cret"))
    server.start()
    yield server, asked
    server.stop()


def _call(url: str, body: dict[str, Any] | None = None, *, token: str | None = "s3cret",
          headers: dict[str, str] | None = None) -> tuple[int, Any]:
    req = urllib.request.Request(url, data=None if body is None else json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json", **(headers or {})})
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=10) as resp:
            raw = resp.read()
            return resp.status, json.loads(raw) if raw.startswith(b"{") else raw
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_the_server_serves_the_page_the_map_and_a_stream_behind_its_token(
        served: tuple[DashboardServer, list[CommandRequest]]) -> None:
    server, _ = served
    base = f"http://127.0.0.1:{server.port}/"
    assert server.url == base + "?token=s3cret"
    status, doc = _call(base + "api/info", token=None)
    assert status == 401
    assert "token" in doc["error"]
    assert _call(base + "api/info", token="wrong")[0] == 401
    status, doc = _call(base + "api/info")
    assert status == 200
    assert doc["mode"] == "live"
    assert doc["commands"]
    assert doc["map"]["mission_id"] == "m-1"
    status, page = _call(base)
    assert status == 200
    assert b"static/app.js" in page
    assert _call(base + "static/app.js")[0] == 200
    with urllib.request.urlopen(base + "api/stream?token=s3cret", timeout=10) as stream:
        assert stream.headers["Content-Type"].startswith("text/event-stream")
        first = stream.readline()
    frame = json.loads(first.decode().removeprefix("data: "))
    assert frame["reset"]
    assert frame["view"] == {"coverage": 0.5}


def test_commands_reach_the_station_and_bad_ones_are_refused_naming_the_field(
        served: tuple[DashboardServer, list[CommandRequest]]) -> None:
    server, asked = served
    url = f"http://127.0.0.1:{server.port}/api/command"
    status, doc = _call(url, {"command": "rtl", "uavs": [2]})
    assert status == 200
    assert doc["command"] == "rtl"
    assert [(r.command, r.uavs) for r in asked] == [("rtl", (2,))]
    status, doc = _call(url, {"command": "rtl", "uavs": [7]})
    assert status == 400
    assert "uavs" in doc["error"]
    assert "7" in doc["error"]
    status, doc = _call(url, {"command": "rtl", "all": True},
                        headers={"Origin": "http://evil.example"})
    assert status == 403
    assert len(asked) == 1  # neither refused request reached the station


def test_http_addresses_and_tokens() -> None:
    assert parse_http_address("127.0.0.1:8080") == ("127.0.0.1", 8080)
    assert parse_http_address("[::1]:0") == ("::1", 0)
    for bad in ("8080", "host:", "host:99999", ":80"):
        with pytest.raises(InputError, match="--http"):
            parse_http_address(bad)
    assert HttpOptions("127.0.0.1", 1).resolved().token is None
    off = HttpOptions("192.0.2.1", 1).resolved()
    assert off.token is not None
    assert len(off.token) >= 20
    assert HttpOptions("192.0.2.1", 1, "mine").resolved().token == "mine"
