"""End to end: ``ground-station plan`` of a mission longer than one battery (``[energy]``),
and the issue's bad inputs (exit 2, one line, nothing written, nothing lost): a wind at the
cruise speed, a negative swap time, a battery that cannot fly out to a PoI and back. The
mission file's other energy errors are tests/unit/test_mission_file_energy.py's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "sorties-energy.toml"
TIMEOUT_S = 120
ERROR = "ground-station: error: "

#: A small WGS84 survey in Finnish Lapland (68.4 N) with an energy model; the bad-input
#: cases break one value of it.
LAPLAND = """\
version = 1
name = "lapland"

[frame]
coordinates = "wgs84"

[region]
outer = [[23.600, 68.400], [23.615, 68.400], [23.615, 68.405], [23.600, 68.405]]

[base]
position = [23.599, 68.3995]

[sensor]
footprint = "circle:120"

[meshing]
pois = 10

[routing]
time_budget_s = 0.3

[energy]
battery_wh = 10.0
p_hover_w = 110.0
p_cruise_w = 100.0
cruise_mps = 7
wind_mps = 2.0
wind_from_deg = 180.0
swap_s = 90.0

[[uav]]
id = 1
speed_mps = 7.0
altitude_m = 40.0
"""


def ground_station(*args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "uavcov.ground", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=TIMEOUT_S, check=False)


def test_the_example_plans_every_uav_in_sorties_with_one_export_pair_each(
        tmp_path: Path) -> None:
    out = tmp_path / "plan"
    result = ground_station("plan", EXAMPLE, "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    doc = json.loads((out / "plan.json").read_text(encoding="utf-8"))
    energy = doc["mission"]["energy"]
    assert (energy["battery_wh"], energy["swap_s"]) == (59.29, 180.0)
    exports = set()
    for u in doc["uavs"]:
        sorties = u["sorties"]
        assert len(sorties) >= 2  # neither share fits one battery
        assert sorted(i for s in sorties for i in s["poi_ids"]) == u["poi_ids"]
        assert all(s["energy_wh"] <= energy["usable_wh"] for s in sorties)
        assert u["estimated_flight_s"] == pytest.approx(
            sum(s["flight_s"] for s in sorties) + energy["swap_s"] * (len(sorties) - 1))
        line = next(t for t in result.stdout.splitlines() if t.startswith(f"  UAV {u['id']}:"))
        assert f"{u['estimated_flight_s'] / 60:.1f} min in {len(sorties)} sorties (" in line
        assert f"; {len(sorties) - 1} battery swap" in line
        exports |= {f"uav-{u['id']}-sortie-{s['index']}.{ext}" for s in sorties
                    for ext in ("plan", "waypoints")}
    assert {p.name for p in out.iterdir()} == {"plan.json", "plan.geojson", "plan.png",
                                               *exports}
    assert "energy: 59.29 Wh battery, 44.5 Wh usable per sortie, wind 3 m/s from 315 deg, " \
           "battery swap 180 s" in result.stdout
    geo = json.loads((out / "plan.geojson").read_text(encoding="utf-8"))
    assert sum(f["properties"]["role"] == "sortie" for f in geo["features"]) == \
        sum(len(u["sorties"]) for u in doc["uavs"])


@pytest.mark.parametrize(("old", "new", "problem"), [
    ("wind_mps = 2.0", "wind_mps = 9",
     "energy.wind_mps: 9 must be below energy.cruise_mps 7: a UAV could not make headway "
     "into it"),
    ("swap_s = 90.0", "swap_s = -5",
     "energy.swap_s: -5 is out of range: must be 0 <= value <= 86400 s"),
    ("battery_wh = 10.0", "battery_wh = 1.5",
     "energy.battery_wh: 1.5 (usable 1.2 Wh) cannot take UAV 1 out to PoI "),
])
def test_bad_energy_input_exits_2_with_one_line_and_loses_nothing(
        tmp_path: Path, old: str, new: str, problem: str) -> None:
    assert old in LAPLAND
    mission = tmp_path / "lapland.toml"
    mission.write_text(LAPLAND.replace(old, new), encoding="utf-8")
    out = tmp_path / "out"
    out.mkdir()
    previous = b'{"version": 1, "kind": "uavcov.plan", "note": "previous run"}\n'
    (out / "plan.json").write_bytes(previous)

    result = ground_station("--log-level", "warning", "plan", mission, "--out", out,
                            cwd=tmp_path)

    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    assert result.stderr.splitlines() == [result.stderr.rstrip("\n")]  # one line, no traceback
    assert result.stderr.startswith(f"{ERROR}{mission}: {problem}")
    assert [p.name for p in out.iterdir()] == ["plan.json"]
    assert (out / "plan.json").read_bytes() == previous
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lapland.toml", "out"]
