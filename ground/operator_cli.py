"""``ground-station rtl | pause | resume | battery-swapped | replay``: the operator's
commands (the shell).

``rtl --uav 2`` (or ``--all``), ``pause`` and ``resume`` (every UAV, or ``--uav N``) and
``battery-swapped --uav 2`` (a UAV waiting on its pad between two sorties has a fresh
battery: it flies its next sortie; refused, with the reason, by a UAV that is not
waiting for one) ask a running ground station, through its dashboard's HTTP API
(``start --http``), to command the fleet; the ground sends the Zenoh commands and waits
for the agents' acks, and this prints each UAV's answer. Exit 0 when every UAV
accepted, 1 when one refused or did not answer, 2 on bad input or no ground station at
the URL.

``replay STATE_DIR`` serves the dashboard over a recorded mission, with a time slider,
until Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any, TextIO

from uavcov.common.errors import InputError

__all__ = ["TOKEN_ENV", "add_operator_parsers", "run_operator"]

#: The dashboard token may come from this environment variable instead of ``--token``.
TOKEN_ENV = "UAVCOV_DASHBOARD_TOKEN"
DEFAULT_URL = "http://127.0.0.1:8080/"


#: The command line's name of each operator command that differs from the wire's.
CLI_NAMES = {"battery-swapped": "battery_swapped"}


def add_operator_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """The ``rtl``, ``pause``, ``resume``, ``battery-swapped`` and ``replay`` subcommands."""
    for name, what in (("rtl", "return to launch (their PoIs left go to the other UAVs; "
                               "in a mission flown in sorties, the UAV flies them after a "
                               "battery swap, and rtl while it swaps stops it for good)"),
                       ("pause", "pause: stop and hold position (BRAKE) until resumed"),
                       ("resume", "resume the mission where it stopped"),
                       ("battery-swapped", "fly their next sortie: the battery of a UAV "
                                           "waiting on its pad was changed")):
        p = sub.add_parser(name, help=f"{what.split(' (')[0].split(':')[0]}: one UAV or all"
                           if name != "battery-swapped" else
                           "a UAV waiting between two sorties has a fresh battery",
                           description=f"Ask the running ground station to command UAVs to "
                           f"{what}, and print each UAV's acknowledgement.")
        if name == "battery-swapped":
            p.add_argument("--uav", type=int, action="append", metavar="N", required=True,
                           help="this UAV (repeatable)")
        else:
            who = p.add_mutually_exclusive_group(required=name == "rtl")
            who.add_argument("--uav", type=int, action="append", metavar="N",
                             help="this UAV (repeatable)")
            who.add_argument("--all", action="store_true", help="every UAV of the mission"
                             + ("" if name == "rtl" else " (the default)"))
        p.add_argument("--url", default=DEFAULT_URL,
                       help=f"the ground station's dashboard (start --http); {DEFAULT_URL}")
        p.add_argument("--token", help=f"the dashboard's token (or ${TOKEN_ENV})")
    replay = sub.add_parser("replay", help="serve the dashboard over a recorded mission",
                            description="Serve the live dashboard's page over the mission "
                            "recorded in STATE_DIR (dashboard.jsonl), with a time slider.")
    replay.add_argument("state_dir", type=Path, metavar="STATE_DIR")
    replay.add_argument("--http", default="127.0.0.1:8080", metavar="HOST:PORT",
                        help="where to serve (127.0.0.1:8080; port 0: any free port)")
    replay.add_argument("--token", help="require this token (default off loopback: made up)")


def run_operator(args: argparse.Namespace, out: TextIO) -> int:
    """Run ``rtl``/``pause``/``resume``/``battery-swapped``/``replay``; the exit status."""
    if args.command == "replay":
        return _replay(args.state_dir, args.http, args.token, out)
    uavs = sorted(set(args.uav)) if args.uav else None
    if uavs is not None and any(u < 1 for u in uavs):
        raise InputError("command line", "--uav", f"{min(uavs)} is not a UAV id (>= 1)")
    body: dict[str, Any] = {"command": CLI_NAMES.get(args.command, args.command)}
    if uavs is None:
        body["all"] = True
    else:
        body["uavs"] = uavs
    token = args.token or os.environ.get(TOKEN_ENV)
    result = _post(args.url, "api/command", body, token)
    for a in result["answers"]:
        mark = "accepted" if a["accepted"] else ("REFUSED" if a["answered"] else "NO ANSWER")
        print(f"UAV {a['uav']}: {mark}: {a['message']}", file=out)
    if not result["answers"]:
        print("no UAV to command", file=out)
    return 0 if result["ok"] else 1


def _post(base: str, path: str, body: dict[str, Any], token: str | None) -> dict[str, Any]:
    url = base if base.endswith("/") else base + "/"
    if not url.startswith(("http://", "https://")):
        raise InputError("command line", "--url", f"{base!r} is not an http:// URL")
    req = urllib.request.Request(url + path, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=30) as resp:  # http(s) only: checked above
            doc: dict[str, Any] = json.loads(resp.read())
            return doc
    except urllib.error.HTTPError as exc:
        try:
            why = json.loads(exc.read()).get("error", exc.reason)
        except ValueError:
            why = exc.reason
        raise InputError(url + path, f"HTTP {exc.code}", str(why)) from None
    except (urllib.error.URLError, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        raise InputError("command line", "--url", f"no ground station answers at {url} "
                                                  f"({reason}); is it running with "
                                                  "--http?") from None


def _replay(state_dir: Path, http: str, token: str | None, out: TextIO) -> int:
    from .dashboard.feed import RecordedMission
    from .dashboard.server import DashboardServer, HttpOptions, parse_http_address

    host, port = parse_http_address(http)
    rec = RecordedMission.load(state_dir)
    server = DashboardServer(rec, HttpOptions(host, port, token))
    try:
        url = server.start()
    except OSError as exc:
        raise InputError("command line", "--http", f"cannot serve on {http}: "
                                                   f"{exc.strerror or exc}") from None
    print(f"replay of {rec.static['mission']} ({rec.static['mission_id']}, "
          f"{rec.t_end - rec.t_start:.0f} s, {len(rec.frames)} frames): {url}", file=out,
          flush=True)
    print("Ctrl-C to stop", file=out, flush=True)
    try:
        threading.Event().wait()  # until Ctrl-C / SIGTERM
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0
