"""The local fleet's ``--autopilot``: a personality per UAV's simulator, dealt out in turn;
bad names are refused before anything starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from uavcov.common.errors import InputError
from uavcov.ground.cli import main
from uavcov.ground.local_fleet import LocalFleet, autopilot_list


def sim_args(fleet: LocalFleet, uav: int) -> list[str]:
    return [w for w in fleet.command(uav) if w.startswith("--sim-arg=")]


def test_a_list_is_dealt_out_to_the_uavs_in_turn(tmp_path: Path) -> None:
    fleet = LocalFleet([2, 4, 7], "tcp/127.0.0.1:7447", tmp_path,
                       autopilots=autopilot_list("ArduPilot, px4"))
    assert [fleet.autopilot(u) for u in (2, 4, 7)] == ["ardupilot", "px4", "ardupilot"]
    assert sim_args(fleet, 4) == ["--sim-arg=--autopilot=px4"]
    assert sim_args(fleet, 7) == []  # ArduPilot is the simulator's default


def test_one_name_is_the_whole_fleet_s(tmp_path: Path) -> None:
    fleet = LocalFleet([1, 2], "tcp/127.0.0.1:7447", tmp_path, autopilots=("px4",))
    assert all(sim_args(fleet, u) == ["--sim-arg=--autopilot=px4"] for u in (1, 2))
    assert LocalFleet([1], "tcp/127.0.0.1:7447", tmp_path).autopilot(1) == "ardupilot"


@pytest.mark.parametrize("text", ["inav", "px4,", "ardupilot,,px4", ""])
def test_a_bad_autopilot_is_an_input_error_naming_the_flag_and_the_value(text: str) -> None:
    with pytest.raises(InputError, match="--autopilot") as err:
        autopilot_list(text)
    assert "is not an autopilot: expected ardupilot or px4" in str(err.value)


def test_the_command_line_refuses_a_bad_autopilot_before_planning(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["demo", "--out", str(tmp_path / "out"), "--autopilot=chibios",
                   "--no-http", "--no-figure"])
    assert status == 2
    err = capsys.readouterr().err
    assert err.strip() == ("ground-station: error: command line: --autopilot: 'chibios' is "
                           "not an autopilot: expected ardupilot or px4, or a "
                           "comma-separated list of them")
    assert not (tmp_path / "out").exists()
