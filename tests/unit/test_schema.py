"""common/schema.py: every message kind round-trips; anything else is a SchemaError naming
the key it came on, the field and the value."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavcov.common.errors import InputError
from uavcov.common.schema import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    Assignment,
    AssignmentCamera,
    AssignmentEnergy,
    Capture,
    Command,
    CommandAck,
    Message,
    MissionSummary,
    Progress,
    SchemaError,
    Sortie,
    Telemetry,
    Tour,
    Track,
    decode,
    decode_as,
    encode,
)

KEY = "uavcov/uav/2/telemetry"


def assignment() -> Assignment:
    return Assignment(
        uav=2, mission="scenario 2", mission_id="m-20240501-1", revision=0,
        origin_lat_deg=47.397742, origin_lon_deg=8.545594, origin_alt_m=488.0,
        base_enu_m=(0.0, 0.0), pad_enu_m=(5.0, 0.0), poi_ids=(3, 7, 11),
        pois_enu_m=((10.0, 5.5), (-20.25, 40.0), (100.0, -3.0)),
        no_fly_enu_m=(((50.0, 50.0), (60.0, 50.0), (55.0, 60.0)),), altitude_m=30.0,
        speed_mps=8.0, endurance_s=1200.0, takeoff_delay_s=5.0, land_on_clearance=True,
        hold_timeout_s=600.0, ga="enhanced",
        population=None, generations=200, time_budget_s=0.5, clearance_m=5.0, seed=42)


CAMERA = AssignmentCamera(hold_s=2.0, yaw_deg=90.0, trigger="digicam", altitude_m=60.0,
                          gsd_cm=1.64)


def camera_assignment() -> Assignment:
    return dataclasses.replace(assignment(), camera=CAMERA)


def tour() -> Tour:
    return Tour(uav=2, mission_id="m-20240501-1", revision=1, poi_order=(7, 3, 11),
                path_enu_m=((0.0, 0.0), (-20.25, 40.0), (10.0, 5.5), (100.0, -3.0), (0.0, 0.0)),
                length_m=312.5, flight_time_s=39.1, solve_s=0.012, generations=128,
                history_m=(400.0, 330.0, 312.5))


def telemetry() -> Telemetry:
    return Telemetry(uav=2, mission="scenario 2", mission_id="m-20240501-1", t_s=12.5,
                     lat_deg=47.3978, lon_deg=8.5457, alt_m=29.8, vel_enu_mps=(7.9, -0.2, 0.0),
                     pos_std_m=0.4, vel_std_mps=0.1, mode="AUTO", armed=True, battery_pct=None,
                     current_seq=3, visited=(7,), sent_unix_s=1714550000.25)


def progress() -> Progress:
    return Progress(uav=2, mission_id="m-20240501-1", revision=0, seq=4, event="visited",
                    state="flying", poi_id=7, visited=(7,), message="", t_s=12.5,
                    sent_unix_s=1714550000.5)


def capture() -> Capture:
    return Capture(uav=2, mission_id="m-20240501-1", poi_id=7, image_index=3, t_s=81.25,
                   lat_deg=47.3978, lon_deg=8.5457, alt_m=60.1, roll_deg=0.5, pitch_deg=-1.0,
                   yaw_deg=90.0, distance_m=0.8)


def mission() -> MissionSummary:
    return MissionSummary(mission="scenario 2", mission_id="m-20240501-1", uav_ids=(1, 2, 3, 4),
                          poi_count=80, state="flying", started_unix_s=1714549000.0)


def command() -> Command:
    return Command(uav=2, mission_id="m-20240501-1", seq=3, command="land",
                   sent_unix_s=1714550001.0)


def ack() -> CommandAck:
    return CommandAck(uav=2, mission_id="m-20240501-1", seq=3, command="pause", accepted=False,
                      message="already returning: nothing to pause", sent_unix_s=1714550001.5)


def track() -> Track:
    return Track(uav=2, mission_id="m-20240501-1",
                 points=((81.0, 47.3978, 8.5457, 60.1), (83.0, 47.39785, 8.54575, 60.0)),
                 sent_unix_s=1714550002.0)


ENERGY = AssignmentEnergy(battery_wh=59.29, reserve_fraction=0.25, p_hover_w=122.7,
                          p_cruise_w=114.8, cruise_mps=6.94, climb_j_per_m=48.0,
                          descent_fraction=0.85, wind_mps=3.0, wind_from_deg=315.0, swap_s=180.0)


def energy_assignment() -> Assignment:
    return dataclasses.replace(assignment(), energy=ENERGY)


def sortie_tour() -> Tour:
    return dataclasses.replace(tour(), sorties=((7,), (3, 11)), sortie_energy_wh=(12.5, 30.25))


def sortie() -> Sortie:
    return Sortie(uav=2, mission_id="m-20240501-1", revision=0, index=2, state="done",
                  poi_ids=(3, 11), visited=(3, 11), predicted_wh=30.25, used_wh=28.9,
                  start_t_s=400.0, end_t_s=650.5, sent_unix_s=1714550003.0)


MESSAGES: list[Message] = [assignment(), camera_assignment(), energy_assignment(), tour(),
                           sortie_tour(), telemetry(), progress(), capture(), track(), sortie(),
                           mission(), command(), ack()]
_VARIANTS = {id(m): name for m, name in ((MESSAGES[1], "assignment+camera"),
                                           (MESSAGES[2], "assignment+energy"),
                                           (MESSAGES[4], "tour+sorties"))}
IDS = [_VARIANTS.get(id(m), m.KIND) for m in MESSAGES]


def doc_of(message: Message) -> dict[str, Any]:
    raw = msgpack.unpackb(encode(message), raw=False)
    assert isinstance(raw, dict)
    return raw


def pack(doc: object) -> bytes:
    data = msgpack.packb(doc, use_bin_type=True)
    assert isinstance(data, bytes)
    return data


def refused(data: bytes, source: str = KEY) -> SchemaError:
    with pytest.raises(SchemaError) as err:
        decode(data, source)
    assert err.value.source == source
    return err.value


def with_field(message: Message, name: str, value: object) -> bytes:
    doc = doc_of(message)
    doc[name] = value
    return pack(doc)


# ---- round trips ------------------------------------------------------------------------------


@pytest.mark.parametrize("message", MESSAGES, ids=IDS)
def test_every_kind_round_trips(message: Message) -> None:
    data = encode(message)
    assert decode(data, KEY) == message
    assert decode_as(data, type(message), KEY) == message  # type: ignore[type-var]
    doc = doc_of(message)
    assert list(doc)[:2] == ["v", "kind"]
    assert doc["v"] == SCHEMA_VERSION
    assert doc["kind"] == message.KIND
    assert set(doc) - {"v", "kind"} == {f.name for f in dataclasses.fields(message)
                                        if getattr(message, f.name) is not None
                                        or f.name not in message.ADDED}


def test_an_assignment_without_a_camera_leaves_the_field_out_both_ways() -> None:
    """Older agents refuse unknown fields and older grounds send no camera: a mission
    without a camera is the same message as before cameras."""
    doc = doc_of(assignment())
    assert "camera" not in doc
    assert decode(pack(doc)) == assignment()
    doc["camera"] = None  # an explicit nil is no camera too
    assert decode(pack(doc)) == assignment()
    assert doc_of(camera_assignment())["camera"] == {
        "hold_s": 2.0, "yaw_deg": 90.0, "trigger": "digicam", "altitude_m": 60.0,
        "gsd_cm": 1.64}


@pytest.mark.parametrize(("camera", "field", "says"), [
    ("digicam", "camera", "is not a map"),
    ({**dataclasses.asdict(CAMERA), "trigger": "servo"}, "camera.trigger",
     "is not one of digicam"),
    ({**dataclasses.asdict(CAMERA), "hold_s": -1.0}, "camera.hold_s", "is below 0"),
    ({**dataclasses.asdict(CAMERA), "yaw_deg": 361.0}, "camera.yaw_deg", "is outside [0, 360]"),
    ({**dataclasses.asdict(CAMERA), "gsd_cm": 0.0}, "camera.gsd_cm", "must be positive"),
    ({**dataclasses.asdict(CAMERA), "zoom": 2}, "camera.zoom", "unknown field in a camera"),
    ({k: v for k, v in dataclasses.asdict(CAMERA).items() if k != "altitude_m"},
     "camera.altitude_m", "missing from a camera"),
])
def test_a_bad_camera_names_its_field(camera: object, field: str, says: str) -> None:
    err = refused(with_field(assignment(), "camera", camera))
    assert err.field == field, str(err)
    assert says in str(err), str(err)


def test_optional_fields_round_trip_both_ways() -> None:
    full = dataclasses.replace(assignment(), population=20, generations=None,
                               time_budget_s=None)
    assert decode(encode(full)) == full
    charged = dataclasses.replace(telemetry(), battery_pct=87.5)
    assert decode(encode(charged)) == charged
    state = dataclasses.replace(progress(), event="state", state="returning", poi_id=None)
    assert decode(encode(state)) == state
    nowhere = dataclasses.replace(capture(), poi_id=None, distance_m=None)
    assert decode(encode(nowhere)) == nowhere


def test_integers_are_accepted_for_float_fields() -> None:
    message = decode(with_field(telemetry(), "alt_m", 30))
    assert isinstance(message, Telemetry)
    assert message.alt_m == 30.0
    assert isinstance(message.alt_m, float)


def test_an_empty_assignment_round_trips() -> None:
    empty = dataclasses.replace(assignment(), poi_ids=(), pois_enu_m=(), no_fly_enu_m=())
    assert decode(encode(empty)) == empty


@pytest.mark.parametrize("message", MESSAGES, ids=IDS)
def test_decode_as_the_wrong_kind_is_refused(message: Message) -> None:
    other = Tour if not isinstance(message, Tour) else Telemetry
    with pytest.raises(SchemaError) as err:
        decode_as(encode(message), other, KEY)  # type: ignore[type-var]
    assert err.value.field == "kind"
    assert repr(message.KIND) in str(err.value)


# ---- envelope ---------------------------------------------------------------------------------


@pytest.mark.parametrize("version", [2, 0, None, "1", True, 1.0])
def test_wrong_schema_version(version: object) -> None:
    err = refused(with_field(telemetry(), "v", version))
    assert err.field == "v"
    assert f"schema version {SCHEMA_VERSION}" in str(err)


def test_missing_version_and_kind() -> None:
    doc = doc_of(telemetry())
    del doc["v"]
    assert refused(pack(doc)).field == "v"
    doc = doc_of(telemetry())
    del doc["kind"]
    assert refused(pack(doc)).field == "kind"


@pytest.mark.parametrize("kind", ["telemetryx", "", 3, None, "Tour"])
def test_unknown_kind(kind: object) -> None:
    err = refused(with_field(telemetry(), "kind", kind))
    assert err.field == "kind"
    assert "assignment, tour, telemetry, progress, mission" in str(err)


@pytest.mark.parametrize("data", [b"", b"\xc1", b"\x93\x01", b"{\"v\": 1}"[:1] + b"\xff",
                                  b"\x81\x01\x02"], ids=["empty", "reserved-byte", "truncated",
                                                         "garbage", "int-map-key"])
def test_non_msgpack_payload(data: bytes) -> None:
    err = refused(data)
    assert err.field == "payload"
    assert "not msgpack" in str(err)


@pytest.mark.parametrize("doc", [[1, 2], "telemetry", 7, None])
def test_a_payload_that_is_not_a_map(doc: object) -> None:
    err = refused(pack(doc))
    assert err.field == "payload"
    assert "is not a map" in str(err)


def test_an_oversized_payload_is_refused_before_decoding() -> None:
    err = refused(b"\xc1" * (MAX_MESSAGE_BYTES + 1))
    assert err.field == "size"
    assert str(MAX_MESSAGE_BYTES) in str(err)
    assert "not msgpack" not in str(err)


def test_schema_error_is_an_input_error_with_one_line() -> None:
    err = refused(with_field(telemetry(), "lat_deg", 123.0), source="uavcov/uav/2/telemetry")
    assert isinstance(err, InputError)
    assert str(err) == "uavcov/uav/2/telemetry: lat_deg: 123.0 is outside [-90, 90]"


def test_long_values_are_cut_in_the_message() -> None:
    err = refused(with_field(telemetry(), "mode", "x" * 1000))
    assert err.field == "mode"
    assert len(str(err)) < 200
    assert "..." in str(err)


# ---- fields -----------------------------------------------------------------------------------


FIELDS = [(m, f.name) for m in MESSAGES for f in dataclasses.fields(m)
          if f.name in doc_of(m)]
FIELD_IDS = [f"{m.KIND}.{name}" for m, name in FIELDS]
REQUIRED = [(m, name) for m, name in FIELDS if name not in m.ADDED]


@pytest.mark.parametrize(("message", "name"), REQUIRED,
                         ids=[f"{m.KIND}.{name}" for m, name in REQUIRED])
def test_every_missing_field_is_named(message: Message, name: str) -> None:
    doc = doc_of(message)
    del doc[name]
    err = refused(pack(doc))
    assert err.field == name
    assert f"missing from a {message.KIND} message" in str(err)


@pytest.mark.parametrize(("message", "name"), FIELDS, ids=FIELD_IDS)
def test_every_field_of_the_wrong_type_is_named(message: Message, name: str) -> None:
    err = refused(with_field(message, name, {"a": 1}))
    assert err.field == name or err.field.startswith(f"{name}.")  # a map names its key


@pytest.mark.parametrize("message", MESSAGES, ids=IDS)
def test_an_extra_field_is_named(message: Message) -> None:
    err = refused(with_field(message, "colour", "red"))
    assert err.field == "colour"
    assert f"unknown field in a {message.KIND} message" in str(err)


@pytest.mark.parametrize(("message", "name", "value", "field", "says"), [
    (telemetry(), "uav", 0, "uav", "is below 1"),
    (telemetry(), "uav", True, "uav", "is not an integer"),
    (telemetry(), "uav", 2.0, "uav", "is not an integer"),
    (telemetry(), "lat_deg", 90.5, "lat_deg", "is outside [-90, 90]"),
    (telemetry(), "lon_deg", -180.01, "lon_deg", "is outside [-180, 180]"),
    (telemetry(), "alt_m", math.nan, "alt_m", "is not a finite number"),
    (telemetry(), "alt_m", math.inf, "alt_m", "is not a finite number"),
    (telemetry(), "t_s", -0.1, "t_s", "is below 0"),
    (telemetry(), "battery_pct", 100.5, "battery_pct", "is outside [0, 100]"),
    (telemetry(), "armed", 1, "armed", "is not true/false"),
    (telemetry(), "vel_enu_mps", [1.0, 2.0], "vel_enu_mps", "must have 3 elements"),
    (telemetry(), "vel_enu_mps", [1.0, "2", 3.0], "vel_enu_mps[1]", "is not a finite number"),
    (telemetry(), "visited", [1, -2], "visited[1]", "is below 0"),
    (telemetry(), "mode", "M" * 41, "mode", "at most 40 characters"),
    (telemetry(), "mission_id", "i" * 101, "mission_id", "at most 100 characters"),
    (assignment(), "altitude_m", 0.0, "altitude_m", "must be positive"),
    (assignment(), "speed_mps", -1.0, "speed_mps", "must be positive"),
    (assignment(), "takeoff_delay_s", -1.0, "takeoff_delay_s", "is below 0"),
    (assignment(), "origin_alt_m", 10001.0, "origin_alt_m", "is outside [-1000, 10000]"),
    (assignment(), "ga", "fast", "ga", "is not one of paper, enhanced"),
    (assignment(), "population", 0, "population", "is below 1"),
    (assignment(), "time_budget_s", 0.0, "time_budget_s", "must be positive"),
    (assignment(), "revision", -1, "revision", "is below 0"),
    (assignment(), "base_enu_m", [1.0], "base_enu_m", "must have 2 elements"),
    (assignment(), "pois_enu_m", [[1.0, 2.0], [3.0, math.nan], [4.0, 5.0]],
     "pois_enu_m[1][1]", "is not a finite number"),
    (assignment(), "no_fly_enu_m", [[[0.0, 0.0], [1.0, 0.0]]], "no_fly_enu_m[0]",
     "must have at least 3 elements"),
    (tour(), "length_m", -1.0, "length_m", "is below 0"),
    (tour(), "history_m", [3.0, -1.0], "history_m[1]", "is below 0"),
    (progress(), "seq", 0, "seq", "is below 1"),
    (progress(), "event", "landed", "event", "is not one of state, visited, warning, failed"),
    (progress(), "state", "crashed", "state", "is not one of waiting, solving"),
    (progress(), "message", "m" * 501, "message", "at most 500 characters"),
    (mission(), "state", "landed", "state", "is not one of planning, assigning"),
    (mission(), "uav_ids", [1, 0], "uav_ids[1]", "is below 1"),
    (mission(), "poi_count", -1, "poi_count", "is below 0"),
    (command(), "command", "takeoff", "command", "is not one of land, rtl, pause, resume"),
    (command(), "seq", 0, "seq", "is below 1"),
    (ack(), "seq", 0, "seq", "is below 1"),
    (ack(), "command", "hover", "command", "is not one of land, rtl, pause, resume"),
    (ack(), "accepted", 1, "accepted", "is not true/false"),
    (ack(), "message", "m" * 501, "message", "at most 500 characters"),
    (progress(), "state", "paused ", "state", "is not one of waiting, solving"),
    (capture(), "image_index", -1, "image_index", "is below 0"),
    (capture(), "poi_id", -1, "poi_id", "is below 0"),
    (capture(), "lon_deg", 180.5, "lon_deg", "is outside [-180, 180]"),
    (capture(), "distance_m", -0.1, "distance_m", "is below 0"),
    (capture(), "roll_deg", math.inf, "roll_deg", "is not a finite number"),
    (track(), "points", [], "points", "must have at least 1 elements"),
    (track(), "points", [[1.0, 47.0, 8.0]], "points[0]", "is not a [t_s, lat_deg, lon_deg"),
    (track(), "points", [[1.0, 91.0, 8.0, 1.0]], "points[0][1]", "is outside [-90, 90]"),
    (track(), "points", [[-1.0, 47.0, 8.0, 1.0]], "points[0][0]", "is below 0"),
    (track(), "points", [[1.0, 47.0, 8.0, math.nan]], "points[0][3]", "not a finite number"),
    (track(), "points", [[2.0, 47.0, 8.0, 1.0], [2.0, 47.0, 8.0, 1.0]], "points[1][0]",
     "is not after the previous point's"),
    (track(), "sent_unix_s", -1.0, "sent_unix_s", "is below 0"),
], ids=lambda v: v if isinstance(v, str) and "/" not in v and len(v) < 30 else None)
def test_out_of_range_values_are_named(message: Message, name: str, value: object, field: str,
                                       says: str) -> None:
    err = refused(with_field(message, name, value))
    assert err.field == field, str(err)
    assert says in str(err), str(err)


def test_sorties_must_split_the_tour_in_its_order_with_one_energy_each() -> None:
    err = refused(with_field(sortie_tour(), "sorties", [[3], [7, 11]]))
    assert err.field == "sorties"
    assert "does not split poi_order" in str(err)
    err = refused(with_field(sortie_tour(), "sortie_energy_wh", [12.5]))
    assert err.field == "sortie_energy_wh"
    err = refused(with_field(sortie(), "state", "swapping"))
    assert err.field == "state"
    err = refused(with_field(energy_assignment(), "energy", {**dataclasses.asdict(ENERGY),
                                                               "swap_s": -1.0}))
    assert err.field == "energy.swap_s"
    assert decode(encode(tour())) == tour()  # without sorties: left out, None again
    assert "sorties" not in msgpack.unpackb(encode(tour()))


def test_pois_and_ids_must_match() -> None:
    err = refused(with_field(assignment(), "poi_ids", [3, 7]))
    assert err.field == "pois_enu_m"
    assert "3 positions for 2 poi_ids" in str(err)
    err = refused(with_field(assignment(), "poi_ids", [3, 7, 3]))
    assert err.field == "poi_ids"
    assert "duplicate" in str(err)


def test_operator_states_and_commands_are_part_of_the_schema() -> None:
    from uavcov.common.schema import AGENT_STATES, COMMANDS

    assert COMMANDS == ("land", "rtl", "pause", "resume", "battery_swapped")
    assert AGENT_STATES.index("landed") < AGENT_STATES.index("swapping") \
        < AGENT_STATES.index("done")
    assert AGENT_STATES.index("paused") == AGENT_STATES.index("flying") + 1
    assert AGENT_STATES.index("done") < AGENT_STATES.index("recalled") \
        < AGENT_STATES.index("failed") == len(AGENT_STATES) - 1
    for state in ("paused", "recalled", "swapping"):
        p = dataclasses.replace(progress(), event="state", state=state)
        assert decode(encode(p), KEY) == p


def test_a_track_carries_at_most_max_track_points_and_longer_ones_are_refused() -> None:
    from uavcov.common.schema import MAX_TRACK_POINTS

    full = [[float(i), 47.0, 8.0, 30.0] for i in range(MAX_TRACK_POINTS)]
    assert len(decode_as(with_field(track(), "points", full), Track, KEY).points) == \
        MAX_TRACK_POINTS
    err = refused(with_field(track(), "points", [*full, [1e6, 47.0, 8.0, 30.0]]))
    assert err.field == "points"
    assert f"{MAX_TRACK_POINTS + 1} elements is over the limit of {MAX_TRACK_POINTS}" in str(err)


@given(st.lists(st.one_of(
    st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5),
                       st.none(), st.text(max_size=2)), max_size=5),
    st.integers(-(2**63), 2**63 - 1), st.none()), max_size=8))
@settings(max_examples=300, deadline=None, database=None)  # no .hypothesis/ in the tree
def test_a_track_with_any_points_decodes_or_is_a_schema_error(points: list[Any]) -> None:
    data = with_field(track(), "points", points)
    try:
        message = decode(data, KEY)
    except SchemaError as err:
        problem: SchemaError | None = err
    else:
        problem = None
        assert isinstance(message, Track)
        assert all(b[0] > a[0] for a, b in itertools.pairwise(message.points))
    assert problem is None or problem.field.startswith("points"), str(problem)
