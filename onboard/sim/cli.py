"""``uav-sim``: the built-in ArduCopter-like quadcopter on a MAVLink 2 port (composition root).

    uav-sim --listen udp:127.0.0.1:14550 [--autopilot=px4] [--home=LAT,LON,ALT] [--speedup X] ...

``--autopilot`` picks how it looks on the wire (:mod:`uavcov.onboard.sim.personality`):
``ardupilot`` (the default) or ``px4``; with ``px4``, ``--fault-mode-reject`` takes PX4 mode
names (AUTO.MISSION, AUTO.LOITER, ...) and the mission seqs of ``--fault-stuck-waypoint`` /
``--fault-drop-shots-at`` count from PX4's seq 0 (no home item).

``udp:`` binds and talks to whoever sent last (connect with pymavlink ``udpout:``), ``tcp:``
serves one client (pymavlink ``tcp:``) and starts the simulated clock when it connects,
``udpout:HOST:PORT`` sends to a ground station bound there (pymavlink ``udpin:``/``udp:``).

Once the socket is bound it prints one JSON line ``{"ready": true, "listen": URL, ...}`` on
stdout (``URL`` has the real port when ``:0`` was asked for) and logs to stderr. Every flag
can also come from ``--config FILE.toml`` under the same name (``speed_mps = 12`` or
``speed-mps = 12``; ``home = [lat, lon, alt]``, ``wind = [e, n]``); flags win over the file.

Exit status: 0 on SIGINT/SIGTERM, 2 on bad arguments or config, 1 on failure.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import logging
import math
import signal
import socket
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavcov.common.errors import InputError, UavcovError
from uavcov.common.logs import configure_logging
from uavcov.common.planning.energy import EnergyModel
from uavcov.onboard.sim.mavlink_server import ServerOptions, SimServer, open_link
from uavcov.onboard.sim.model import Faults, SimConfig, Vehicle
from uavcov.onboard.sim.personality import AUTOPILOTS, ArduPilot, Px4, make_personality

__all__ = ["build", "main"]

log = logging.getLogger("uavcov.onboard.sim")

#: Config/flag name -> (parser for a TOML value, default). Flags take the same names.
_DEFAULTS = SimConfig()
_KEYS: dict[str, Any] = {
    "listen": "udp:127.0.0.1:14550",
    "autopilot": "ardupilot",
    "home": f"{_DEFAULTS.home_lat_deg},{_DEFAULTS.home_lon_deg},{_DEFAULTS.home_alt_m}",
    "speedup": 1.0,
    "speed_mps": _DEFAULTS.speed_mps,
    "gps_noise_m": _DEFAULTS.gps_noise_m,
    "wind": "0,0",
    "battery_s": _DEFAULTS.battery_s,
    "battery_wh": None,
    "p_hover_w": None,
    "p_cruise_w": None,
    "cruise_mps": None,
    "climb_j_per_m": None,
    "descent_fraction": None,
    "swap_after_s": None,
    "boot_s": _DEFAULTS.boot_s,
    "boot_state": "BOOT",
    "ready_after_s": _DEFAULTS.ready_after_s,
    "max_mission_items": _DEFAULTS.max_mission_items,
    "rtl_alt_m": _DEFAULTS.rtl_alt_m,
    "seed": 0,
    "sysid": 1,
    "request_int": False,
    "duplicate_requests": False,
    "fault_heartbeat_stop_at": None,
    "fault_upload_timeout": False,
    "fault_arm_refuse": False,
    "fault_mode_reject": None,
    "fault_stuck_waypoint": None,
    "fault_low_battery_at": None,
    "fault_fence_enable_refuse": False,
    "fault_drop_shots": None,
    "fault_drop_shots_at": None,
    "parent_pid": None,
    "max_wall_hz": None,
    "log_format": "text",
    "log_level": "info",
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="uav-sim", description="A simulated ArduCopter (or PX4) quadcopter speaking "
        "MAVLink 2.")
    a = p.add_argument
    a("--config", type=Path, help="TOML file with any of the options below (flags win)")
    a("--autopilot", metavar="NAME",
      help=f"the autopilot it behaves like on the wire: {' or '.join(AUTOPILOTS)} "
      "(default ardupilot; px4: PX4 v1.15+, see uavcov.onboard.sim.personality)")
    a("--listen", help="udp:HOST:PORT (bind; answers whoever sends first, for pymavlink "
      "udpout: clients), tcp:HOST:PORT (one client) or udpout:HOST:PORT (send to a ground "
      "station listening there, like SITL --out); port 0 picks a free port "
      "(default udp:127.0.0.1:14550)")
    a("--home", metavar="LAT,LON,ALT",
      help="home (deg, deg, m AMSL), as one word: --home=-35.36,149.17,584")
    a("--speedup", type=float, help="simulated seconds per wall second (1)")
    a("--speed-mps", type=float, help="horizontal speed limit, m/s (10)")
    a("--gps-noise-m", type=float, help="GPS position noise, 1 sigma, m (0.5)")
    a("--wind", metavar="E,N", help="constant wind in m/s (0,0), as one word: --wind=-3,1")
    a("--battery-s", type=float, help="flight time on a full battery, simulated s (1500), "
      "without the energy model")
    a("--battery-wh", type=float, metavar="WH",
      help="the energy model's battery (Wh): with --p-hover-w, --p-cruise-w and "
      "--cruise-mps the battery drains by the energy model (docs/energy.md) instead of "
      "--battery-s")
    a("--p-hover-w", type=float, metavar="W", help="energy model: power at hover (W)")
    a("--p-cruise-w", type=float, metavar="W",
      help="energy model: power at the airspeed --cruise-mps (W)")
    a("--cruise-mps", type=float, metavar="M/S",
      help="energy model: the airspeed at which --p-cruise-w was measured (m/s)")
    a("--climb-j-per-m", type=float, metavar="J/M",
      help="energy model: energy per metre climbed, hover included (J/m, 0)")
    a("--descent-fraction", type=float, metavar="F",
      help="energy model: a metre descended costs this part of a metre climbed (0..1, 0)")
    a("--swap-after-s", type=float, metavar="S",
      help="swap the battery for a full one S simulated s after the vehicle landed and "
      "disarmed, saying 'Battery swapped (simulated)' (default: never)")
    a("--boot-s", type=float, metavar="S",
      help="boot phase, simulated s (0): heartbeats at once, but a MISSION_COUNT is "
      "answered MAV_MISSION_NO_SPACE 'Only 0 items are supported', no GPS fix, EKF not "
      "converged, arming refused, as ArduCopter just after power-on")
    a("--boot-state", metavar="STATE",
      help="HEARTBEAT system_status during the boot phase: BOOT (default), UNINIT, or "
      "STANDBY for a vehicle whose heartbeat does not show its boot")
    a("--ready-after-s", type=float,
      help="GPS fix + EKF ready after boot, simulated s (5; never before --boot-s)")
    a("--max-mission-items", type=int, metavar="N",
      help="mission storage, items including home (700, as ArduCopter SITL); a larger "
      "MISSION_COUNT is answered MAV_MISSION_NO_SPACE 'Only N items are supported'")
    a("--rtl-alt-m", type=float, help="RTL altitude above home, m (15)")
    a("--seed", type=int, help="random seed for the GPS noise (0)")
    a("--sysid", type=int, help="MAVLink system id (1)")
    a("--request-int", action="store_const", const=True,
      help="ask for upload items with MISSION_REQUEST_INT (default MISSION_REQUEST, as ArduCopter)")
    a("--duplicate-requests", action="store_const", const=True,
      help="request every upload item twice")
    a("--fault-heartbeat-stop-at", type=float, metavar="S",
      help="stop sending HEARTBEAT at S simulated seconds")
    a("--fault-upload-timeout", action="store_const", const=True,
      help="never acknowledge a mission upload")
    a("--fault-arm-refuse", action="store_const", const=True, help="refuse every arming")
    a("--fault-mode-reject", metavar="MODE",
      help="refuse changes to MODE (e.g. AUTO; with --autopilot=px4 a PX4 mode, e.g. "
      "AUTO.MISSION, AUTO.LOITER, AUTO.RTL, POSCTL)")
    a("--fault-stuck-waypoint", type=int, metavar="SEQ",
      help="never reach mission item SEQ (hover short of it)")
    a("--fault-low-battery-at", type=float, metavar="S",
      help="battery drops to 10%% at S simulated seconds")
    a("--fault-fence-enable-refuse", action="store_const", const=True,
      help="refuse MAV_CMD_DO_FENCE_ENABLE")
    a("--fault-drop-shots", metavar="N,N,...",
      help="camera triggers N (counting every shot command from 1) take no photo: no "
      "CAMERA_FEEDBACK, though the command is still ACCEPTED")
    a("--fault-drop-shots-at", metavar="SEQ,SEQ,...",
      help="every shot of the mission items SEQ takes no photo (a PoI whose retakes all "
      "fail, whenever they come)")
    a("--max-wall-hz", type=float, metavar="HZ",
      help="send no stream more often than HZ per wall second (a stream's interval is at "
      "least speedup / HZ simulated s), for fast-time runs of many simulators on a small "
      "machine; default: no cap")
    a("--parent-pid", type=int, metavar="PID",
      help="exit once process PID is no longer the parent (the agent that started the "
      "simulator died): no orphan simulator keeps flying")
    a("--log-format", choices=("text", "json"), help="stderr log format (text)")
    a("--log-level", help="log level (info)")
    return p


def _load_config(path: Path) -> dict[str, Any]:
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(str(path), "file", f"cannot read config: {exc}") from None
    out: dict[str, Any] = {}
    for key, value in doc.items():
        name = key.replace("-", "_")
        if name not in _KEYS:
            raise InputError(str(path), key, f"unknown key (known: {', '.join(sorted(_KEYS))})")
        is_list = name in ("home", "wind", "fault_drop_shots", "fault_drop_shots_at") and \
            isinstance(value, list)
        out[name] = ",".join(str(x) for x in value) if is_list else value
        _check_type(str(path), key, out[name], _KEYS[name])
    return out


def _check_type(source: str, key: str, value: Any, default: Any) -> None:
    """A config value has the type of the option's default (any number for a float)."""
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    elif default is None:  # fault times and names
        ok = isinstance(value, int | float | str) and not isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, str)
    if not ok:
        raise InputError(source, key, f"{value!r} is not a {type(default).__name__}"
                         if default is not None else f"{value!r} is not a number or name")


def _floats(source: str, name: str, text: Any, n: int) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) != n:
        raise InputError(source, name, f"{text!r} is not {n} comma-separated numbers")
    return values


def _trigger_numbers(source: str, text: Any, name: str = "fault_drop_shots",
                     what: str = "trigger numbers") -> frozenset[int]:
    """``fault_drop_shots`` (``fault_drop_shots_at``): comma-separated trigger numbers
    (mission seqs), each >= 1."""
    parts = [p.strip() for p in str(text).split(",")]
    if not all(p.isdigit() and int(p) >= 1 for p in parts):
        raise InputError(source, name, f"{text!r} is not comma-separated {what} (1, 2, ...)")
    return frozenset(int(p) for p in parts)


def _settings(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    merged = dict(_KEYS)
    source = "command line"
    if args.config is not None:
        merged.update(_load_config(args.config))
        source = str(args.config)
    for name in _KEYS:
        value = getattr(args, name, None)
        if value is not None:
            merged[name] = value
    return merged, source


def build(settings: dict[str, Any], source: str = "command line") -> tuple[Vehicle, SimServer]:
    """The vehicle and its server from merged settings (the names of ``_KEYS``)."""
    try:
        return _build(settings, source)
    except (TypeError, ValueError) as exc:
        raise InputError(source, "config", f"bad value: {exc}") from None


def _build(settings: dict[str, Any], source: str) -> tuple[Vehicle, SimServer]:
    s = settings
    lat, lon, alt = _floats(source, "home", s["home"], 3)
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise InputError(source, "home", f"{s['home']!r} is not a WGS84 position")
    wind_e, wind_n = _floats(source, "wind", s["wind"], 2)
    for name in ("speedup", "speed_mps", "battery_s"):
        if not float(s[name]) > 0:
            raise InputError(source, name, f"{s[name]} must be positive")
    if s["max_wall_hz"] is not None and not float(s["max_wall_hz"]) > 0:
        raise InputError(source, "max_wall_hz", f"{s['max_wall_hz']} must be positive")
    for name in ("gps_noise_m", "boot_s", "ready_after_s", "rtl_alt_m"):
        if not float(s[name]) >= 0:
            raise InputError(source, name, f"{s[name]} must not be negative")
    if not int(s["max_mission_items"]) >= 1:
        raise InputError(source, "max_mission_items", f"{s['max_mission_items']} must be >= 1")
    if not 1 <= int(s["sysid"]) <= 255:
        raise InputError(source, "sysid", f"{s['sysid']} is not a MAVLink system id (1..255)")
    personality = _personality(source, s["autopilot"], s["fault_mode_reject"])
    faults = Faults(
        heartbeat_stop_at_s=_opt_float(s["fault_heartbeat_stop_at"]),
        upload_timeout=bool(s["fault_upload_timeout"]),
        arm_refuse=bool(s["fault_arm_refuse"]),
        stuck_waypoint_seq=None if s["fault_stuck_waypoint"] is None
        else int(s["fault_stuck_waypoint"]),
        low_battery_at_s=_opt_float(s["fault_low_battery_at"]),
        fence_enable_refuse=bool(s["fault_fence_enable_refuse"]),
        drop_shots=frozenset() if s["fault_drop_shots"] is None
        else _trigger_numbers(source, s["fault_drop_shots"]),
        drop_shots_at=frozenset() if s["fault_drop_shots_at"] is None
        else _trigger_numbers(source, s["fault_drop_shots_at"], "fault_drop_shots_at",
                              "mission seqs"),
    )
    energy = _energy(s, source)
    swap = _opt_float(s["swap_after_s"], source, "swap_after_s")
    if swap is not None and not (math.isfinite(swap) and swap >= 0):
        raise InputError(source, "swap_after_s",
                         f"{swap} must not be negative (--swap-after-s: simulated s)")
    config = SimConfig(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt,
                       speed_mps=float(s["speed_mps"]), gps_noise_m=float(s["gps_noise_m"]),
                       wind_en_mps=(wind_e, wind_n), battery_s=float(s["battery_s"]),
                       boot_s=float(s["boot_s"]), ready_after_s=float(s["ready_after_s"]),
                       max_mission_items=int(s["max_mission_items"]),
                       rtl_alt_m=float(s["rtl_alt_m"]), energy=energy,
                       swap_after_s=swap, faults=faults)
    vehicle = Vehicle(personality.adapt(config), np.random.default_rng(int(s["seed"])))
    return vehicle, _server(vehicle, s, source, faults, personality)


def _personality(source: str, autopilot: Any, mode_reject: Any) -> ArduPilot | Px4:
    """``autopilot`` (ardupilot, px4) refusing ``fault_mode_reject``, one of its modes."""
    try:
        return make_personality(autopilot, mode_reject)
    except ValueError as exc:
        field, problem = exc.args
        raise InputError(source, field, problem) from None


def _server(vehicle: Vehicle, s: dict[str, Any], source: str, faults: Faults,
            personality: ArduPilot | Px4) -> SimServer:
    try:
        link = open_link(str(s["listen"]))
    except ValueError as exc:
        raise InputError(source, "listen", str(exc)) from None
    except OSError as exc:
        raise InputError(source, "listen", f"cannot bind {s['listen']}: {exc}") from None
    options = ServerOptions(sysid=int(s["sysid"]), speedup=float(s["speedup"]),
                            request_int=bool(s["request_int"]),
                            duplicate_requests=bool(s["duplicate_requests"]),
                            heartbeat_stop_at_s=faults.heartbeat_stop_at_s,
                            upload_timeout=faults.upload_timeout,
                            boot_state=_boot_state(source, s["boot_state"]),
                            max_wall_hz=_opt_float(s["max_wall_hz"]))
    return SimServer(vehicle, link, options, personality=personality)


#: the MAV_STATE values --boot-state takes
_BOOT_STATES = {"UNINIT": 0, "BOOT": 1, "CALIBRATING": 2, "STANDBY": 3}


def _boot_state(source: str, name: Any) -> int:
    state = _BOOT_STATES.get(str(name).upper().removeprefix("MAV_STATE_"))
    if state is None:
        raise InputError(source, "boot_state", f"{name!r} is not one of {sorted(_BOOT_STATES)}")
    return state


def _opt_float(value: Any, source: str = "command line",
               name: str = "") -> float | None:
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        raise InputError(source, name or "config", f"{value!r} is not a number") from None


#: the energy model's settings: the four that turn it on, then the two with defaults
_ENERGY_NEEDED = ("battery_wh", "p_hover_w", "p_cruise_w", "cruise_mps")
_ENERGY_OPTIONAL = ("climb_j_per_m", "descent_fraction")


def _energy(s: dict[str, Any], source: str) -> EnergyModel | None:
    """The energy model from ``battery_wh`` and the others (None if none is given)."""
    given = {n: _opt_float(s[n], source, n) for n in (*_ENERGY_NEEDED, *_ENERGY_OPTIONAL)}
    if all(v is None for v in given.values()):
        return None
    missing = [n for n in _ENERGY_NEEDED if given[n] is None]
    if missing:
        flags = ", ".join("--" + n.replace("_", "-") for n in missing)
        raise InputError(source, missing[0], f"the energy model also needs {flags}")
    values = {n: (0.0 if v is None else v) for n, v in given.items()}
    for n in _ENERGY_NEEDED:
        if not (math.isfinite(values[n]) and values[n] > 0):
            raise InputError(source, n, f"{values[n]} must be positive")
    if not (math.isfinite(values["climb_j_per_m"]) and values["climb_j_per_m"] >= 0):
        raise InputError(source, "climb_j_per_m", f"{values['climb_j_per_m']} must not be "
                                                  "negative")
    if not 0.0 <= values["descent_fraction"] <= 1.0:
        raise InputError(source, "descent_fraction",
                         f"{values['descent_fraction']} is not a fraction 0..1")
    return EnergyModel(reserve_fraction=0.0, **values)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        settings, source = _settings(args)
        configure_logging(settings["log_format"], str(settings["log_level"]))
        vehicle, server = build(settings, source)
    except InputError as exc:
        print(f"uav-sim: error: {exc}", file=sys.stderr)
        return 2
    link = server.link
    host, port = link.address[0], link.address[1]  # type: ignore[attr-defined]
    scheme = str(settings["listen"]).partition(":")[0]
    listen = f"{scheme}:{host}:{port}"
    wake_r, wake_w = socket.socketpair()
    wake_w.setblocking(False)
    previous = {sig: signal.signal(sig, lambda *_: None) for sig in (signal.SIGINT,
                                                                     signal.SIGTERM)}
    old_fd = signal.set_wakeup_fd(wake_w.fileno(), warn_on_full_buffer=False)
    log.info("uav-sim listening", extra={"listen": listen, "seed": settings["seed"],
                                         "speedup": settings["speedup"],
                                         "sysid": settings["sysid"]})
    print(json.dumps({"ready": True, "listen": listen, "sysid": int(settings["sysid"]),
                      "speedup": float(settings["speedup"])}), flush=True)
    # The libraries are long-lived: keep the collector off them, as the agent does
    # (uavcov.onboard.agent_node.freeze_heap).
    gc.collect()
    gc.freeze()
    try:
        parent = settings["parent_pid"]
        server.run(wakeup=wake_r, parent_pid=None if parent is None else int(parent))
    except (UavcovError, OSError) as exc:
        log.error("uav-sim failed: %s", exc)
        return 1
    finally:
        signal.set_wakeup_fd(old_fd)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        link.close()
        wake_r.close()
        wake_w.close()
        with contextlib.suppress(Exception):
            sys.stdout.flush()
    late = server.lateness
    log.info("uav-sim stopped", extra={"sim_s": round(vehicle.time_s, 1),
                                       "late_p99_ms": round(late.percentile_ms(99.0), 1),
                                       "late_max_ms": round(late.max_ms, 1),
                                       "late_events": late.count})
    return 0
