"""End to end: ``ground-station plan`` / ``demo`` and ``uav-agent show`` as real processes.

Every run is ``[sys.executable, "-m", ...]`` on the installed package, with a timeout, in a
temporary folder. The good plans that several tests read are made once per module.
"""

from __future__ import annotations

import collections
import itertools
import json
import math
import os
import pty
import re
import select
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIO_2 = ROOT / "ground" / "scenarios" / "paper_scenario_2.toml"
FIELD_WGS84 = ROOT / "examples" / "field-wgs84.toml"
FIELD_GEOJSON = ROOT / "examples" / "field.geojson"
TIMEOUT_S = 60
PLAN_FILES = ("plan.json", "plan.geojson", "plan.png")


def expected_files(plan_json: dict[str, Any]) -> set[str]:
    """The plan files plus one QGC .plan and one .waypoints export per UAV."""
    exports = {f"uav-{u['id']}.{ext}" for u in plan_json["uavs"] for ext in ("plan", "waypoints")}
    return set(PLAN_FILES) | exports
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ERROR_PREFIX = "ground-station: error: "

#: Two UAVs of a small valid mission (shared by the local and WGS84 variants).
FLEET = """
[[uav]]
id = 1
speed_mps = 10.0
endurance_s = 1200.0
altitude_m = 40.0

[[uav]]
id = 2
speed_mps = 10.0
endurance_s = 1200.0
altitude_m = 45.0
"""

OUTER = "outer = [[0.0, 0.0], [1000.0, 0.0], [1000.0, 800.0], [0.0, 800.0]]"
TOWER = "polygon = [[900.0, 700.0], [1100.0, 700.0], [1100.0, 900.0], [900.0, 900.0]]"
BASE = "position = [-100.0, -100.0]"

#: A small valid local mission without its fleet; tests break one thing of it.
LOCAL_BODY = f"""\
version = 1
name = "small"
seed = 1

[frame]
coordinates = "local"
origin_lat_deg = 36.6
origin_lon_deg = 3.0

[region]
{OUTER}

[[no_fly]]
name = "tower"
{TOWER}

[base]
{BASE}

[sensor]
footprint = "circle:150"

[meshing]
pois = 12
max_iterations = 50
"""
LOCAL_MISSION = LOCAL_BODY + FLEET

WGS84_CORNER = "[1.7600000, 48.3080000]"
#: A small valid WGS84 mission ([lon_deg, lat_deg] points, origin at the base).
WGS84_MISSION = f"""\
version = 1
name = "small-wgs84"

[frame]
coordinates = "wgs84"

[region]
outer = [[1.7500000, 48.3000000], [1.7600000, 48.3000000], {WGS84_CORNER},
         [1.7500000, 48.3080000]]

[base]
position = [1.7480000, 48.2990000]

[sensor]
footprint = "circle:150"

[meshing]
pois = 12
max_iterations = 50
""" + FLEET

#: One UAV that can fly 60 s: it cannot reach, let alone cover, a 1 km x 0.8 km field.
INFEASIBLE_MISSION = LOCAL_BODY + """
[[uav]]
id = 1
speed_mps = 10.0
endurance_s = 60.0
altitude_m = 40.0
"""

NO_AREA_GEOJSON = """\
{"type": "FeatureCollection", "features": [
  {"type": "Feature", "properties": {"role": "base"},
   "geometry": {"type": "Point", "coordinates": [1.748, 48.299]}}]}
"""


# --------------------------------------------------------------------------- helpers


def run(module: str, *args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``python -m module args...`` in ``cwd``; never hangs longer than TIMEOUT_S."""
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        capture_output=True, text=True, timeout=TIMEOUT_S, cwd=cwd, check=False,
    )


def run_on_terminal(cmd: list[str], *, cwd: Path, timeout_s: float) -> tuple[int, str]:
    """Run ``cmd`` with stdout and stderr on one pseudo-terminal, as a user sees it: its
    exit status and everything it wrote (lines split on newlines and carriage returns)."""
    master, slave = pty.openpty()
    try:
        proc = subprocess.Popen(cmd, cwd=cwd, stdin=subprocess.DEVNULL, stdout=slave,
                                stderr=slave)
    finally:
        os.close(slave)
    chunks: list[bytes] = []
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"{cmd} still running after {timeout_s} s:\n"
                                     + b"".join(chunks).decode(errors="replace"))
            ready, _, _ = select.select([master], [], [], left)
            if not ready:
                continue
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: every writer has closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        status = proc.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = b"".join(chunks).decode(errors="replace")
    return status, "\n".join(line for line in re.split(r"[\r\n]+", text) if line)


def ground_station(*args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    return run("uavcov.ground", *args, cwd=cwd)


def assert_ok(result: subprocess.CompletedProcess[str]) -> None:
    assert result.returncode == 0, (
        f"exit {result.returncode}\nstdout:\n{result.stdout}\nstderr:\n{result.stderr}")


def assert_one_line_error(result: subprocess.CompletedProcess[str], prefix: str) -> str:
    """Exit 2, nothing on stdout, exactly one stderr line starting with ``prefix``."""
    assert result.returncode == 2, (
        f"exit {result.returncode}\nstdout:\n{result.stdout}\nstderr:\n{result.stderr}")
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got:\n{result.stderr}"
    assert lines[0].startswith(prefix), lines[0]
    return lines[0]


def load_json(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def without_timings(doc: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in doc.items() if k != "timings_s"}


def tree(folder: Path) -> set[str]:
    """Every path under ``folder``, relative to it."""
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


# --------------------------------------------------------------------------- bad inputs

#: tmp folder -> (``plan`` arguments before ``--out``, the source the error must name)
Build = Callable[[Path], tuple[list[str], str]]


def broken_toml(old: str, new: str, mission: str = LOCAL_MISSION) -> Build:
    """A mission file that is ``mission`` with its first ``old`` replaced by ``new``."""
    assert old in mission, old

    def build(folder: Path) -> tuple[list[str], str]:
        path = folder / "mission.toml"
        path.write_text(mission.replace(old, new, 1), encoding="utf-8")
        return [str(path)], str(path)

    return build


def no_area_geojson(folder: Path) -> tuple[list[str], str]:
    path = folder / "no-area.geojson"
    path.write_text(NO_AREA_GEOJSON, encoding="utf-8")
    return ["--area", str(path), "--uavs", "2", "--footprint", "circle:60", "--pois", "auto"], \
        str(path)


def malformed_footprint_flag(folder: Path) -> tuple[list[str], str]:
    return ["--area", str(FIELD_GEOJSON), "--uavs", "2", "--footprint", "circle:abc"], \
        "command line"


def missing_mission_file(folder: Path) -> tuple[list[str], str]:
    path = folder / "absent.toml"
    return [str(path)], str(path)


def infeasible_fleet(folder: Path) -> tuple[list[str], str]:
    path = folder / "mission.toml"
    path.write_text(INFEASIBLE_MISSION, encoding="utf-8")
    return [str(path)], str(path)


#: LOCAL_MISSION with a Phantom 4 Pro at 60 m instead of [sensor], the UAVs at its altitude.
CAMERA_TABLE = '[camera]\npreset = "dji-phantom-4-pro"\naltitude_m = 60.0\n'
CAMERA_MISSION = (LOCAL_MISSION.replace('[sensor]\nfootprint = "circle:150"\n', CAMERA_TABLE)
                  .replace("altitude_m = 40.0\n", "").replace("altitude_m = 45.0\n", ""))
SURVEY_CAMERA = ROOT / "examples" / "survey-camera.toml"


def camera_flags(*extra: str) -> Build:
    def build(folder: Path) -> tuple[list[str], str]:
        return ["--area", str(FIELD_GEOJSON), "--uavs", "2", *extra], "command line"

    return build


def mission_file_with(*flags: str) -> Build:
    """The shipped camera survey with quick-form flags that only --area reads."""
    def build(folder: Path) -> tuple[list[str], str]:
        return [str(SURVEY_CAMERA), *flags], "command line"

    return build


@dataclass(frozen=True)
class BadInput:
    """A broken input and what its error must name: ``<source>: <field>: ...value...``."""

    build: Build
    field: str
    value: str


BAD_INPUTS = {
    "self-intersecting-region": BadInput(
        broken_toml(OUTER, "outer = [[0.0, 0.0], [1000.0, 800.0], [1000.0, 0.0], [0.0, 800.0]]"),
        "region.outer", "(500.0, 400.0)"),
    "region-with-two-points": BadInput(
        broken_toml(OUTER, "outer = [[0.0, 0.0], [1000.0, 0.0]]"),
        "region.outer", "2 distinct point"),
    "zero-area-region": BadInput(
        broken_toml(OUTER, "outer = [[0.0, 0.0], [500.0, 0.0], [1000.0, 0.0]]"),
        "region.outer", "zero area"),
    "no-fly-zone-swallowing-the-region": BadInput(
        broken_toml(TOWER, "polygon = [[-10.0, -10.0], [1010.0, -10.0], [1010.0, 810.0], "
                           "[-10.0, 810.0]]"),
        "no_fly[0].polygon", "'tower'"),
    "base-inside-a-no-fly-zone": BadInput(
        broken_toml(BASE, "position = [950.0, 750.0]"), "base.position", "(950.0, 750.0)"),
    "fewer-pois-than-uavs": BadInput(
        broken_toml("pois = 12", "pois = 1"), "meshing.pois", "1 PoIs for 2 UAVs"),
    "nan-coordinate": BadInput(
        broken_toml("[1000.0, 800.0]", "[nan, 800.0]"), "region.outer[2]", "nan"),
    "wgs84-latitude-out-of-range": BadInput(
        broken_toml(WGS84_CORNER, "[1.76, 98.308]", WGS84_MISSION),
        "region.outer[2]", "98.308"),
    "wgs84-longitude-out-of-range": BadInput(
        broken_toml(WGS84_CORNER, "[191.76, 48.308]", WGS84_MISSION),
        "region.outer[2]", "191.76"),
    "unknown-key": BadInput(
        broken_toml("speed_mps = 10.0\nendurance_s = 1200.0\naltitude_m = 45.0",
                    "speed_ms = 10.0\nendurance_s = 1200.0\naltitude_m = 45.0"),
        "uav[1].speed_ms", "'speed_ms'"),
    "unknown-footprint-shape": BadInput(
        broken_toml("circle:150", "hexagon:3"), "sensor.footprint", "'hexagon:3'"),
    "geojson-without-area-feature": BadInput(no_area_geojson, "features", "'area'"),
    "malformed-footprint-flag": BadInput(malformed_footprint_flag, "--footprint", "'circle:abc'"),
    "missing-mission-file": BadInput(missing_mission_file, "file", "No such file"),
    "camera-overlap-of-100-percent": BadInput(
        broken_toml(CAMERA_TABLE, CAMERA_TABLE + "front_overlap_pct = 100\n", CAMERA_MISSION),
        "camera.front_overlap_pct", "100 %"),
    "camera-footprint-left-by-the-overlap-under-1-m": BadInput(
        broken_toml(CAMERA_TABLE, CAMERA_TABLE + "side_overlap_pct = 99.5\n", CAMERA_MISSION),
        "camera.side_overlap_pct", "99.5 %"),
    "camera-gsd-beyond-the-fleet-altitude": BadInput(
        broken_toml("altitude_m = 60.0", "gsd_cm = 50.0", CAMERA_MISSION),
        "camera.gsd_cm", "1824.0 m"),
    "camera-unknown-preset": BadInput(
        broken_toml('"dji-phantom-4-pro"', '"phantom"', CAMERA_MISSION),
        "camera.preset", "'phantom'"),
    "quick-camera-flag-with-a-mission-file": BadInput(
        mission_file_with("--gsd-cm=1.5"), "--gsd-cm", "survey-camera.toml"),
    "quick-uavs-flag-with-a-mission-file": BadInput(
        mission_file_with("--uavs", "3"), "--uavs", "quick form"),
    "camera-flag-unknown-preset": BadInput(
        camera_flags("--camera", "gopro", "--gsd-cm", "2"), "--camera", "'gopro'"),
    "camera-flag-with-footprint": BadInput(
        camera_flags("--camera", "dji-phantom-4-pro", "--gsd-cm", "2", "--footprint",
                     "circle:50"), "--camera", "not both"),
    "camera-flag-impossible-overlap": BadInput(
        camera_flags("--camera", "dji-phantom-4-pro", "--gsd-cm", "2", "--side-overlap",
                     "100"), "--side-overlap", "100 %"),
}


@pytest.mark.parametrize(
    "mission", [pytest.param(LOCAL_MISSION, id="local"), pytest.param(WGS84_MISSION, id="wgs84")])
def test_unbroken_small_missions_plan_so_each_bad_input_fails_for_its_one_defect(
        tmp_path: Path, mission: str) -> None:
    path = tmp_path / "mission.toml"
    path.write_text(mission, encoding="utf-8")
    result = ground_station("plan", path, "--out", tmp_path / "out", "--no-figure", cwd=tmp_path)
    assert_ok(result)
    assert (tmp_path / "out" / "plan.json").is_file()


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_exits_2_with_one_line_naming_source_field_and_value_and_writes_nothing(
        tmp_path: Path, case: str) -> None:
    bad = BAD_INPUTS[case]
    args, source = bad.build(tmp_path)
    before = tree(tmp_path)
    out = tmp_path / "out"

    result = ground_station("plan", *args, "--out", out, cwd=tmp_path)

    line = assert_one_line_error(result, f"{ERROR_PREFIX}{source}: {bad.field}: ")
    assert bad.value in line
    assert not out.exists() or not any(out.iterdir())
    assert tree(tmp_path) - {"out"} == before  # no staging folder left beside it either


@pytest.mark.parametrize(
    "case", ["self-intersecting-region", "malformed-footprint-flag", "infeasible-fleet"])
def test_refused_plan_leaves_the_previous_plan_in_the_out_folder_byte_identical(
        tmp_path: Path, case: str) -> None:
    build = infeasible_fleet if case == "infeasible-fleet" else BAD_INPUTS[case].build
    args, _ = build(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    old = b'{"version": 1, "kind": "uavcov.plan", "note": "previous run"}\n'
    (out / "plan.json").write_bytes(old)

    result = ground_station("plan", *args, "--out", out, cwd=tmp_path)

    assert result.returncode == 2, result.stderr
    assert tree(out) == {"plan.json"}
    assert (out / "plan.json").read_bytes() == old


def test_infeasible_fleet_exits_2_giving_tour_km_and_endurance_s_and_writes_nothing(
        tmp_path: Path) -> None:
    args, source = infeasible_fleet(tmp_path)
    before = tree(tmp_path)
    out = tmp_path / "out"

    # Info logs ("planning ...") would precede the error; the error itself is one line.
    result = ground_station("--log-level", "warning", "plan", *args, "--out", out, cwd=tmp_path)

    line = assert_one_line_error(result, f"{ERROR_PREFIX}{source}: ")
    assert re.search(r"\b\d+\.\d+ km\b", line), line
    assert re.search(r"\b60 s\b", line), line  # the endurance given
    assert re.search(r"\b48 s\b", line), line  # what is left after the 20 % reserve
    assert not out.exists() or not any(out.iterdir())
    assert tree(tmp_path) - {"out"} == before


# --------------------------------------------------------------------------- good plans


def plan_into(folder: Path, *args: object) -> Path:
    """Run ``ground-station plan ARGS --out folder/out``; assert success; the out folder."""
    out = folder / "out"
    assert_ok(ground_station("plan", *args, "--out", out, cwd=folder))
    return out


@pytest.fixture(scope="module")
def scenario_2_plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return plan_into(tmp_path_factory.mktemp("scenario-2"), SCENARIO_2)


@pytest.fixture(scope="module")
def field_wgs84_plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return plan_into(tmp_path_factory.mktemp("field-wgs84"), FIELD_WGS84)


@pytest.fixture(scope="module")
def survey_camera_run(tmp_path_factory: pytest.TempPathFactory,
                      ) -> tuple[Path, subprocess.CompletedProcess[str]]:
    folder = tmp_path_factory.mktemp("survey-camera")
    result = ground_station("plan", SURVEY_CAMERA, "--out", folder / "out", "--no-figure",
                            cwd=folder)
    assert_ok(result)
    return folder / "out", result


def test_camera_example_prints_the_camera_line_and_records_the_camera(
        survey_camera_run: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    out, result = survey_camera_run
    assert ("  camera DJI Phantom 4 Pro: 73.0 m, GSD 2.00 cm/px, image 109.4 x 73.0 m, "
            "footprint 32.8 x 21.9 m after 70/70 % side/front overlap\n") in result.stdout
    doc = load_json(out / "plan.json")
    cam = doc["mission"]["camera"]
    assert (cam["preset"], cam["gsd_cm"], cam["trigger"]) == ("dji-phantom-4-pro",
                                                               pytest.approx(2.0), "digicam")
    assert doc["mission"]["footprint"] == "rect:{:g}x{:g}".format(*cam["footprint_m"])
    assert doc["coverage"]["covered_fraction"] == pytest.approx(1.0)
    altitudes = {w["alt_m"] for u in doc["uavs"] for w in u["tour"]["waypoints"]}
    assert altitudes == {cam["altitude_m"]} == {u["altitude_m"] for u in doc["uavs"]}


def test_camera_quick_flags_plan_with_the_camera(tmp_path: Path) -> None:
    out = plan_into(tmp_path, "--area", FIELD_GEOJSON, "--uavs", 2, "--camera",
                    "dji-phantom-4-pro", "--camera-altitude-m", 120, "--pois", 40,
                    "--no-figure")
    cam = load_json(out / "plan.json")["mission"]["camera"]
    assert (cam["altitude_m"], cam["front_overlap"], cam["side_overlap"]) == (120.0, 0.7, 0.7)
    assert cam["image_footprint_m"] == [180.0, 120.0]


@pytest.fixture(scope="module")
def flags_plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Plain K-means gives one UAV slightly more than its usable endurance here (the
    # planner then refuses the plan), so the quick form uses balanced allocation.
    return plan_into(tmp_path_factory.mktemp("flags"), "--area", FIELD_GEOJSON, "--uavs", 3,
                     "--footprint", "circle:60", "--pois", "auto", "--allocation", "balanced")


SHIPPED = [
    pytest.param("scenario_2_plan", SCENARIO_2, id="paper_scenario_2"),
    pytest.param("field_wgs84_plan", FIELD_WGS84, id="field-wgs84"),
]


@pytest.mark.parametrize(("fixture", "mission"), SHIPPED)
def test_plan_of_shipped_example_writes_json_geojson_and_png(
        request: pytest.FixtureRequest, fixture: str, mission: Path) -> None:
    out: Path = request.getfixturevalue(fixture)
    assert tree(out) == expected_files(load_json(out / "plan.json"))
    assert load_json(out / "plan.json")["kind"] == "uavcov.plan"
    assert load_json(out / "plan.geojson")["type"] == "FeatureCollection"
    assert (out / "plan.png").read_bytes().startswith(PNG_MAGIC)


@pytest.mark.parametrize(("fixture", "mission"), SHIPPED)
def test_plan_of_shipped_example_has_one_entry_per_uav_of_the_mission(
        request: pytest.FixtureRequest, fixture: str, mission: Path) -> None:
    out: Path = request.getfixturevalue(fixture)
    fleet_ids = [uav["id"] for uav in tomllib.loads(mission.read_text("utf-8"))["uav"]]
    assert sorted(u["id"] for u in load_json(out / "plan.json")["uavs"]) == sorted(fleet_ids)


@pytest.mark.parametrize(("fixture", "mission"), SHIPPED)
def test_plan_of_shipped_example_assigns_every_poi_to_exactly_one_uav(
        request: pytest.FixtureRequest, fixture: str, mission: Path) -> None:
    doc = load_json(request.getfixturevalue(fixture) / "plan.json")
    poi_ids = [p["id"] for p in doc["pois"]]
    assigned = [pid for uav in doc["uavs"] for pid in uav["poi_ids"]]
    assert sorted(poi_ids) == list(range(len(poi_ids)))
    assert sorted(assigned) == sorted(poi_ids)
    assert all(uav["poi_count"] == len(uav["poi_ids"]) > 0 for uav in doc["uavs"])


@pytest.mark.parametrize(("fixture", "mission"), SHIPPED)
def test_plan_of_shipped_example_gives_finite_lat_lon_for_every_poi_and_the_base(
        request: pytest.FixtureRequest, fixture: str, mission: Path) -> None:
    doc = load_json(request.getfixturevalue(fixture) / "plan.json")
    for where in [*doc["pois"], doc["mission"]["base"], doc["mission"]["origin"]]:
        lat, lon = where["lat_deg"], where["lon_deg"]
        assert math.isfinite(lat), where
        assert math.isfinite(lon), where
        assert -90.0 <= lat <= 90.0, where
        assert -180.0 <= lon <= 180.0, where


@pytest.mark.parametrize(("fixture", "mission"), SHIPPED)
def test_plan_geojson_puts_each_poi_in_the_cluster_plan_json_gives_it(
        request: pytest.FixtureRequest, fixture: str, mission: Path) -> None:
    out: Path = request.getfixturevalue(fixture)
    uav_of = {pid: uav["id"] for uav in load_json(out / "plan.json")["uavs"]
              for pid in uav["poi_ids"]}
    features = load_json(out / "plan.geojson")["features"]
    in_geojson = {f["properties"]["id"]: f["properties"]["uav_id"]
                  for f in features if f["properties"]["role"] == "poi"}
    assert in_geojson == uav_of


# --------------------------------------------------------------------------- determinism


def test_same_mission_and_seed_give_identical_pois_and_clusters(
        scenario_2_plan: Path, tmp_path: Path) -> None:
    again = plan_into(tmp_path, SCENARIO_2)
    first, second = load_json(scenario_2_plan / "plan.json"), load_json(again / "plan.json")
    assert without_timings(second) == without_timings(first)
    assert (again / "plan.geojson").read_bytes() == (scenario_2_plan / "plan.geojson").read_bytes()


def test_a_different_seed_gives_different_pois(scenario_2_plan: Path, tmp_path: Path) -> None:
    reference = load_json(scenario_2_plan / "plan.json")
    other = load_json(plan_into(tmp_path, SCENARIO_2, "--seed", reference["mission"]["seed"] + 1,
                                "--no-figure") / "plan.json")
    assert other["mission"]["seed"] == reference["mission"]["seed"] + 1
    xy = [[(p["x_m"], p["y_m"]) for p in doc["pois"]] for doc in (reference, other)]
    assert xy[0] != xy[1]


# --------------------------------------------------------------------------- flags form


def test_flags_form_with_auto_pois_covers_the_whole_area(flags_plan: Path) -> None:
    coverage = load_json(flags_plan / "plan.json")["coverage"]
    assert coverage["covered_fraction"] >= 1.0 - 1e-9


def test_flags_form_with_auto_pois_uses_at_least_the_lower_bound(flags_plan: Path) -> None:
    doc = load_json(flags_plan / "plan.json")
    assert doc["coverage"]["lower_bound_pois"] >= 1
    assert len(doc["pois"]) >= doc["coverage"]["lower_bound_pois"]


def test_flags_form_names_the_uavs_1_to_n(flags_plan: Path) -> None:
    assert [u["id"] for u in load_json(flags_plan / "plan.json")["uavs"]] == [1, 2, 3]


# --------------------------------------------------------------------------- demo


def test_demo_writes_the_plan_and_prints_a_summary_of_it(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    result = ground_station("demo", "--no-fly", "--out", out, cwd=tmp_path)

    assert_ok(result)
    assert tree(out) == expected_files(load_json(out / "plan.json"))
    doc = load_json(out / "plan.json")
    lines = result.stdout.splitlines()
    assert lines[0].startswith(f"{doc['mission']['name']}: {len(doc['pois'])} PoIs")
    assert "coverage" in lines[0]
    for uav in doc["uavs"]:
        assert any(line.strip().startswith(f"UAV {uav['id']}: {uav['poi_count']} PoIs")
                   for line in lines), result.stdout


def test_demo_surveys_scenario_2_with_a_local_fleet_and_a_confirmed_photo_at_every_poi(
        tmp_path: Path) -> None:
    """On a terminal, as a new user runs it (with a mixed fleet: UAVs 2 and 4 on PX4):
    every event shows once (the fleet line, not also a log line with the same text);
    events.jsonl records them all; the simulators' cameras leave one confirmed photo per
    PoI in photos.geojson and geo.txt."""
    out = tmp_path / "demo"
    status, screen = run_on_terminal(
        [sys.executable, "-m", "uavcov.ground", "demo", "--out", str(out), "--speedup", "50",
         "--timeout", "240", "--autopilot=ardupilot,px4"], cwd=tmp_path, timeout_s=300)
    assert status == 0, screen
    doc = load_json(out / "plan.json")
    total = len(doc["pois"])
    assert f"mission complete: {total} of {total} PoIs covered" in screen
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    lines = screen.splitlines()
    texts = collections.Counter(e["text"] for e in events if e["kind"] != "poi_visited")
    assert sum(texts.values()) > 20
    for text, times in texts.items():
        assert sum(text in line for line in lines) <= times, (text, screen)
    report = load_json(out / "report.json")
    assert report["complete"]
    assert report["pois_visited"] == report["pois_captured"] == total > 200
    assert doc["mission"]["camera"]["gsd_cm"] == pytest.approx(2.74, abs=0.01)
    photos = load_json(out / "photos.geojson")["features"]
    assert sorted(f["properties"]["poi_id"] for f in photos) == list(range(total))
    assert max(f["properties"]["distance_m"] for f in photos) <= 5.0
    geo = (out / "geo.txt").read_text().splitlines()
    assert geo[0] == "EPSG:4326"
    assert len(geo) == 1 + total
    assert len({line.split(" ")[0] for line in geo[1:]}) == total  # one image name each
    for uav in doc["uavs"]:
        (row,) = [r for r in report["uavs"] if r["uav"] == uav["id"]]
        assert row["pois_visited"] == row["pois_assigned"] == uav["poi_count"]
        assert row["state"] == "done"
        assert row["ga_solve_s"] is not None
        assert (out / "agents" / f"uav-{uav['id']}.log").read_text().strip()
    tracks = load_json(out / "tracks.geojson")
    flown = [f for f in tracks["features"] if f["properties"]["kind"] == "flown_track"]
    assert sorted(f["properties"]["uav"] for f in flown) == [1, 2, 3, 4]
    assert all(len(f["geometry"]["coordinates"]) > 100 for f in flown)
    for name in ("plan.png", "flight.png", "events.jsonl", "telemetry.jsonl"):
        assert (out / name).stat().st_size > 0, name
    # distinct cruise altitudes: every pair at least 5 m apart
    alts = sorted(r["altitude_m"] for r in report["uavs"])
    assert all(b - a >= 5.0 for a, b in itertools.pairwise(alts))


# --------------------------------------------------------------------------- uav-agent


def test_uav_agent_show_prints_that_uavs_pois_from_the_plan(
        scenario_2_plan: Path, tmp_path: Path) -> None:
    plan_json = scenario_2_plan / "plan.json"
    result = run("uavcov.onboard", "--id", 2, "show", plan_json, cwd=tmp_path)

    assert_ok(result)
    share = json.loads(result.stdout)
    doc = load_json(plan_json)
    (entry,) = [u for u in doc["uavs"] if u["id"] == 2]
    pois = {p["id"]: p for p in doc["pois"]}
    assert share["id"] == 2
    assert share["poi_ids"] == entry["poi_ids"]
    assert share["pois"] == [pois[pid] for pid in entry["poi_ids"]]


def test_uav_agent_show_of_an_id_not_in_the_plan_exits_2_naming_it(
        scenario_2_plan: Path, tmp_path: Path) -> None:
    plan_json = scenario_2_plan / "plan.json"
    result = run("uavcov.onboard", "--id", 99, "show", plan_json, cwd=tmp_path)

    line = assert_one_line_error(result, f"uav-agent: error: {plan_json}: ")
    assert "99" in line
