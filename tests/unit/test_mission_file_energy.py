"""The mission file's ``[energy]`` table: the battery model of a mission flown in sorties."""

from __future__ import annotations

from pathlib import Path

import pytest

from uavcov.common.errors import InputError
from uavcov.common.mission import EnergySettings
from uavcov.common.mission_file import load_mission
from uavcov.common.planning.energy import EnergyModel

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "sorties-energy.toml"

#: A valid local mission with every [energy] key, in the southern hemisphere (Patagonia);
#: tests break it with :func:`edit`.
VALID = """\
version = 1
name = "energy"

[frame]
coordinates = "local"
origin_lat_deg = -45.87
origin_lon_deg = -67.5

[region]
outer = [[0.0, 0.0], [1500.0, 0.0], [1500.0, 900.0], [0.0, 900.0]]

[base]
position = [-50.0, -50.0]

[sensor]
footprint = "circle:100"

[meshing]
pois = 40

[allocation]
reserve_fraction = 0.3

[energy]
battery_wh = 59.29
reserve_fraction = 0.25
p_hover_w = 122.7
p_cruise_w = 114.8
cruise_mps = 7.0
climb_j_per_m = 48.0
descent_fraction = 0.85
wind_mps = 5.0
wind_from_deg = 270.0
swap_s = 90.0

[[uav]]
id = 1
speed_mps = 7.0
altitude_m = 60.0

[[uav]]
id = 2
speed_mps = 6.0
endurance_s = 1500.0
altitude_m = 65.0
"""

#: The same mission in WGS84 a few km from the antimeridian in the Chukotka tundra (65.5 N),
#: its area astride 180.
WGS84_ANTIMERIDIAN = """\
version = 1

[frame]
coordinates = "wgs84"

[region]
outer = [[179.99, 65.50], [-179.985, 65.50], [-179.985, 65.508], [179.99, 65.508]]

[base]
position = [179.989, 65.4995]

[sensor]
footprint = "circle:80"

[meshing]
pois = 12

[energy]
battery_wh = 100
p_hover_w = 200
p_cruise_w = 180
cruise_mps = 10

[[uav]]
id = 1
speed_mps = 9.5
altitude_m = 40.0
"""


def edit(text: str, old: str, new: str) -> str:
    """``text`` with ``old`` (which must occur) replaced by ``new``."""
    assert old in text, old
    return text.replace(old, new)


def write(tmp_path: Path, text: str) -> Path:
    (path := tmp_path / "mission.toml").write_text(text, encoding="utf-8")
    return path


def load_error(tmp_path: Path, text: str) -> str:
    """The one-line message of loading ``text`` after its ``path: ``, checked."""
    with pytest.raises(InputError) as info:
        load_mission(path := write(tmp_path, text))
    head, _, message = str(info.value).partition(": ")
    assert head == str(path)
    assert "\n" not in message
    return message


def test_every_energy_key_reaches_the_mission(tmp_path: Path) -> None:
    mission = load_mission(write(tmp_path, VALID))
    assert mission.energy == EnergySettings(
        model=EnergyModel(battery_wh=59.29, p_hover_w=122.7, p_cruise_w=114.8, cruise_mps=7.0,
                          reserve_fraction=0.25, climb_j_per_m=48.0, descent_fraction=0.85,
                          wind_mps=5.0, wind_from_deg=270.0),
        swap_s=90.0)
    # no endurance_s: the usable battery at cruise power; a given one is kept
    assert mission.fleet[0].endurance_s == pytest.approx(59.29 * 0.75 * 3600.0 / 114.8)
    assert mission.fleet[1].endurance_s == 1500.0
    assert mission.allocation.reserve_fraction == 0.3  # [allocation] is left as it is


def test_optional_energy_keys_take_their_documented_defaults(tmp_path: Path) -> None:
    text = VALID
    for line in ("reserve_fraction = 0.25\n", "climb_j_per_m = 48.0\n",
                 "descent_fraction = 0.85\n", "wind_mps = 5.0\n", "wind_from_deg = 270.0\n",
                 "swap_s = 90.0\n"):
        text = edit(text, line, "")
    energy = load_mission(write(tmp_path, text)).energy
    assert energy is not None
    model = energy.model
    assert model.reserve_fraction == 0.3  # [allocation] reserve_fraction
    assert (model.climb_j_per_m, model.descent_fraction) == (0.0, 0.0)
    assert (model.wind_mps, model.wind_from_deg) == (0.0, 0.0)
    assert energy.swap_s == 120.0


def test_without_energy_the_mission_has_none_and_endurance_is_required(tmp_path: Path) -> None:
    start, end = VALID.index("[energy]"), VALID.index("[[uav]]")
    text = VALID[:start] + VALID[end:]
    assert load_error(tmp_path, text) == "uav[0].endurance_s: missing required key 'endurance_s'"
    mission = load_mission(write(tmp_path, edit(text, "speed_mps = 7.0\n",
                                                 "speed_mps = 7.0\nendurance_s = 900\n")))
    assert mission.energy is None
    assert [u.endurance_s for u in mission.fleet] == [900.0, 1500.0]


def test_a_wgs84_mission_astride_the_antimeridian_takes_an_energy_table(tmp_path: Path) -> None:
    mission = load_mission(write(tmp_path, WGS84_ANTIMERIDIAN))
    assert mission.energy is not None
    assert mission.energy.model.reserve_fraction == 0.2  # [allocation]'s default
    assert mission.fleet[0].endurance_s == pytest.approx(100 * 0.8 * 3600 / 180)
    assert 1000.0 < mission.area.area / 1e3 < 2000.0  # ~0.8 km x 0.9 km, not round the globe


@pytest.mark.parametrize(("old", "new", "message"), [
    ("wind_mps = 5.0", "wind_mps = 9",
     "energy.wind_mps: 9 must be below energy.cruise_mps 7: a UAV could not make headway "
     "into it"),
    ("wind_mps = 5.0", "wind_mps = 7",
     "energy.wind_mps: 7 must be below energy.cruise_mps 7: a UAV could not make headway "
     "into it"),
    ("swap_s = 90.0", "swap_s = -5",
     "energy.swap_s: -5 is out of range: must be 0 <= value <= 86400 s"),
    ("battery_wh = 59.29", "battery_wh = 0",
     "energy.battery_wh: 0 is out of range: must be 0 < value <= 100000 Wh"),
    ("battery_wh = 59.29", "battery_wh = -12.5",
     "energy.battery_wh: -12.5 is out of range: must be 0 < value <= 100000 Wh"),
    ("battery_wh = 59.29", "battery_wh = true",
     "energy.battery_wh: expected a number, got boolean True"),
    ("battery_wh = 59.29", "battery_wh = nan",
     "energy.battery_wh: expected a finite number, got nan"),
    ("battery_wh = 59.29\n", "",
     "energy.battery_wh: missing required key 'battery_wh': see docs/energy.md for where to "
     "take it from"),
    ("swap_s = 90.0", "swap_time_s = 90.0",
     "energy.swap_time_s: unknown key 'swap_time_s' in [energy] (did you mean 'swap_s'?); "
     "allowed keys: battery_wh, reserve_fraction, p_hover_w, p_cruise_w, cruise_mps, "
     "climb_j_per_m, descent_fraction, wind_mps, wind_from_deg, swap_s"),
    ("descent_fraction = 0.85", "descent_fraction = 1.5",
     "energy.descent_fraction: 1.5 is out of range: must be 0 <= value <= 1"),
    ("reserve_fraction = 0.25", "reserve_fraction = 0.95",
     "energy.reserve_fraction: 0.95 is out of range: must be 0 <= value <= 0.9"),
    ("p_cruise_w = 114.8", "p_cruise_w = 0",
     "energy.p_cruise_w: 0 is out of range: must be 0 < value <= 100000 W"),
    ("wind_from_deg = 270.0", "wind_from_deg = 400",
     "energy.wind_from_deg: 400 is out of range: must be -360 <= value <= 360 deg "
     "(clockwise from north)"),
    ("speed_mps = 7.0", "speed_mps = 8.5",
     "uav[0].speed_mps: 8.5 m/s is above energy.cruise_mps 7 m/s, where energy.p_cruise_w "
     "was measured: the energy model does not extrapolate; fly slower or give the power at "
     "this speed"),
    ("speed_mps = 6.0", "speed_mps = 4.5",
     "uav[1].speed_mps: 4.5 m/s must be above energy.wind_mps 5 m/s: the UAV could not make "
     "headway into the wind"),
    ("endurance_s = 1500.0", "endurance_s = -1",
     "uav[1].endurance_s: -1 is out of range: must be 0 < value <= 86400 s"),
])
def test_bad_energy_values_are_one_line_naming_the_field(tmp_path: Path, old: str, new: str,
                                                         message: str) -> None:
    assert load_error(tmp_path, edit(VALID, old, new)) == message


def test_energy_given_as_a_value_is_not_a_table(tmp_path: Path) -> None:
    start, end = VALID.index("[energy]"), VALID.index("[[uav]]")
    text = edit(VALID[:start] + VALID[end:], 'name = "energy"\n', 'name = "energy"\nenergy = 3\n')
    assert load_error(tmp_path, text) == "energy: expected a table, got integer 3"


def test_the_example_flies_two_mavics_in_sorties_and_the_docs_name_it() -> None:
    mission = load_mission(EXAMPLE)
    assert mission.energy is not None
    assert mission.energy.model.usable_wh == pytest.approx(44.4675)
    assert mission.energy.swap_s == 180.0
    assert all(u.speed_mps <= mission.energy.model.cruise_mps for u in mission.fleet)
    assert mission.frame.origin_lat_deg < 0  # southern hemisphere
    docs = (ROOT / "docs" / "mission-file.md").read_text(encoding="utf-8")
    assert "examples/sorties-energy.toml" in docs
    assert "### `[energy]`" in docs
