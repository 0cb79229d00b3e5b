"""The live dashboard in a real browser (headless Chromium) during a real mission: the
ground station with ``--http`` and ``--local-fleet 4`` (four agent processes with their
simulators over loopback Zenoh and MAVLink). The page shows the UAVs moving and the
coverage rising to 100 %; the RTL button sends one UAV home (its PoIs re-planned onto the
others); a killed agent's re-plan appears in the event log; screenshots of the
mid-mission page are saved."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
from importlib import resources
from pathlib import Path
from typing import Any

from browser_support import chromium, page_model, wait_until
from fleet_support import Proc, agent

from uavcov.common.argv import option
from uavcov.ground.local_fleet import free_loopback_port


def _events(driver: Any) -> list[dict[str, str]]:
    return list(driver.execute_script(
        "return Array.from(document.querySelectorAll('#event-log li'))"
        ".map(li => ({kind: li.dataset.kind, text: li.textContent}));"))


def _local_agent_pid(port: int, uav: int) -> int:
    """The pid of the local fleet's agent ``uav`` (``uavcov.onboard --id=N
    --connect=tcp/127.0.0.1:PORT``), from /proc."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / "cmdline").read_bytes().decode().split("\0")
        except OSError:
            continue
        if "uavcov.onboard" in argv and option("id", uav) in argv and \
                option("connect", f"tcp/127.0.0.1:{port}") in argv:
            return int(proc.name)
    raise AssertionError(f"no local agent {uav} on port {port}")


def _uav(view: dict[str, Any], uav: int) -> dict[str, Any]:
    row: dict[str, Any] = next(u for u in view["uavs"] if u["id"] == uav)
    return row


def test_the_dashboard_shows_the_mission_and_sends_a_uav_home(procs: list[Proc],
                                                              tmp_path: Path) -> None:
    scenario = resources.files("uavcov.ground.scenarios") / "paper_scenario_2.toml"
    mission = tmp_path / "scenario-2.toml"
    # the simulators' batteries last 1500 s: the UAVs may take on that much work when two
    # of the four drop out (the scenario's own 1200 s leaves some PoIs nobody can fly)
    mission.write_text(scenario.read_text().replace("endurance_s = 1200.0",
                                                    "endurance_s = 1500.0"))
    port, http = free_loopback_port(), free_loopback_port()
    gs = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
               f"tcp/127.0.0.1:{port}", "--state-dir", str(tmp_path / "state"),
               "--timeout", "240", "--no-figure", "--http", f"127.0.0.1:{http}",
               "--local-fleet", "4", "--speedup", "40", "--lost-after=2"],
              tmp_path, tmp_path / "ground.err")
    procs.append(gs)
    url = gs.wait_for(lambda line: line.startswith("dashboard: "), 60).split(" ", 1)[1]
    assert url == f"http://127.0.0.1:{http}/"

    with chromium() as driver:
        driver.get(url)

        def log() -> str:
            return "\n".join(gs.lines[-40:])

        # the UAVs move: some UAV's position changes between two frames of the page
        first: dict[str, Any] = wait_until("UAV positions", lambda: (
            m := page_model(driver)) and all(u.get("pos") for u in m["view"]["uavs"]) and m,
            90, log)

        def moved() -> bool:
            now = page_model(driver)["view"]
            return any(math.dist(_uav(now, u["id"])["pos"], u["pos"]) > 5.0
                       for u in first["view"]["uavs"])
        wait_until("a UAV to move on the page", moved, 60, log)

        # mid-mission: the screenshot, then RTL for UAV 2 by its button
        wait_until("coverage above 15 %",
                   lambda: page_model(driver)["view"]["coverage"] >= 0.15, 120, log)
        shot = tmp_path / "dashboard-mid-mission.png"
        assert driver.save_screenshot(str(shot))
        assert shot.stat().st_size > 20_000
        if os.environ.get("UAVCOV_SCREENSHOT_DIR"):
            shutil.copy(shot, Path(os.environ["UAVCOV_SCREENSHOT_DIR"]) / shot.name)
        pct = driver.find_element("id", "coverage-pct").text
        assert pct.endswith("%")
        assert 15.0 <= float(pct.split()[0]) < 100.0
        driver.find_element("css selector", 'button.rtl[data-uav="2"]').click()
        status = wait_until("the RTL acknowledgement", lambda: (
            t := driver.find_element("id", "command-status").text) and "✓" in t and t, 20,
            log)
        assert "UAV 2" in status
        wait_until("UAV 2's recall and re-plan in the event log", lambda: any(
            e["kind"] == "replan" and "UAV 2: recalled" in e["text"]
            for e in _events(driver)), 20, log)

        # a UAV lost: its re-plan shows in the event log
        wait_until("coverage above 40 %",
                   lambda: page_model(driver)["view"]["coverage"] >= 0.40, 120, log)
        os.kill(_local_agent_pid(port, 3), signal.SIGKILL)  # its simulator follows it
        wait_until("UAV 3's loss and re-plan in the event log", lambda: any(
            e["kind"] == "replan" and "UAV 3" in e["text"] for e in _events(driver)), 30, log)

        # after both re-plans: the cells re-coloured, the second screenshot
        wait_until("coverage above 60 %",
                   lambda: page_model(driver)["view"]["coverage"] >= 0.60, 120, log)
        after = tmp_path / "dashboard-after-replans.png"
        assert driver.save_screenshot(str(after))
        if os.environ.get("UAVCOV_SCREENSHOT_DIR"):
            shutil.copy(after, Path(os.environ["UAVCOV_SCREENSHOT_DIR"]) / after.name)

        # the coverage rises to 100 %, UAV 2 ends home (recalled, over its pad)
        wait_until("coverage 100 %", lambda: driver.find_element(
            "id", "coverage-pct").text == "100.0 %", 180, log)
        home = wait_until("UAV 2 recalled", lambda: (
            u := _uav(page_model(driver)["view"], 2))["state"] == "recalled" and u, 60, log)
        pad = next(u["pad"] for u in json.loads(driver.execute_script(
            "return JSON.stringify(window.uavcov.model.map.uavs)")) if u["id"] == 2)
        assert math.dist(home["pos"], pad) < 15.0
        row = driver.find_element("css selector", '#fleet tr[data-uav="2"] td.state').text
        assert row == "recalled"
        stats = page_model(driver)
        assert stats["frames"] > 20
        # updates applied in under 50 ms (the 50-UAV figures are bench_dashboard's; here
        # the browser shares 2 cores with the ground and 8 agent and simulator processes)
        applied = sorted(stats["applyMs"])
        assert applied[int(0.95 * len(applied))] < 50.0, (applied[-10:], stats["stepMs"])

    assert gs.finish(240) == 0, "\n".join(gs.lines)
    assert gs.lines[-1] == f"watch it again: ground-station replay {tmp_path / 'state'}"
    report = json.loads((tmp_path / "state" / "report.json").read_text())
    assert report["complete"]
    by_uav = {u["uav"]: u for u in report["uavs"]}
    assert by_uav[2]["state"] == "recalled"
    assert by_uav[3]["state"] == "lost"
    assert {r["from_uav"] for r in report["replans"]} == {2, 3}
    for uav in (1, 4):  # the local fleet's agents that flew to the end
        log_lines = (tmp_path / "state" / "agents" / f"uav-{uav}.log").read_text()
        states = [doc.get("state") for doc in map(json.loads, (
            line for line in log_lines.splitlines() if line.startswith("{")))]
        assert "done" in states


def test_the_replay_serves_the_recorded_mission_with_a_time_slider(procs: list[Proc],
                                                                   tmp_path: Path,
                                                                   mission: Path) -> None:
    port = free_loopback_port()
    gs = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
               f"tcp/127.0.0.1:{port}", "--state-dir", str(tmp_path / "state"),
               "--timeout", "150", "--no-figure"], tmp_path, tmp_path / "ground.err")
    procs.append(gs)
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)
    agents = [agent(procs, tmp_path, uav, port) for uav in (1, 2)]
    assert gs.finish(150) == 0, "\n".join(gs.lines)
    for a in agents:
        assert a.finish(30) == 0

    http = free_loopback_port()
    rp = Proc(["-m", "uavcov.ground", "replay", str(tmp_path / "state"), "--http",
               f"127.0.0.1:{http}"], tmp_path, tmp_path / "replay.err")
    procs.append(rp)
    line = rp.wait_for(lambda line: line.startswith("replay of fleet-small"), 30)
    url = line.rsplit(" ", 1)[1]
    with chromium() as driver:
        driver.get(url)
        wait_until("the replay's controls", lambda: driver.find_element(
            "id", "replay").is_displayed(), 20)
        assert not driver.find_element("id", "fleet-buttons").is_displayed()  # no commands
        # played to the end: the recorded mission's full coverage
        driver.find_element("css selector", "#speed option[value='64']").click()
        wait_until("the end of the replay at 100 %", lambda: driver.find_element(
            "id", "coverage-pct").text == "100.0 %", 60)
        # hovering a UAV shows its details
        x, y = driver.execute_script(
            "const u = window.uavcov.model.view.uavs.find(u => u.pos && u.id === 2);"
            "return window.uavcov.toScreen(u.pos[0], u.pos[1]);")
        driver.execute_script(  # the pointer over it
            "document.getElementById('map').dispatchEvent(new MouseEvent('mousemove',"
            " {clientX: arguments[0], clientY: arguments[1], bubbles: true}));", x, y)
        tip = wait_until("the hovered UAV's details", lambda: (
            el := driver.find_element("id", "uav-tip")).is_displayed() and el.text, 10,
            lambda: f"{x}, {y}: " + driver.execute_script(
                "return document.getElementById('uav-tip').outerHTML") + str(
                driver.get_log("browser")))
        assert tip.startswith("UAV ")  # at the end they are all at their pads, 5 m apart
        assert "battery" in tip
        # back to the start with the slider: nothing covered yet
        driver.execute_script("const s = document.getElementById('slider'); s.value = 0;"
                              "s.dispatchEvent(new Event('input'));")
        wait_until("the slider's start at 0 %", lambda: driver.find_element(
            "id", "coverage-pct").text == "0.0 %", 20)
        assert driver.find_element("id", "play").text == "Play"
