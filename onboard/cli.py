"""``uav-agent``: the onboard agent's command line (composition root).

* ``uav-agent --id N [--connect ENDPOINT ...] [--zenoh-config FILE] [--namespace NS]
  [--mavlink URL] [--speedup X] [--sim-arg ARG] [--timeout S] [--ready-timeout S]
  [--store-dir DIR] [--store-max-records N] [--log-format text|json]``
  (no subcommand) runs the networked agent: it joins the ground station's Zenoh router
  (client mode, default ``tcp/127.0.0.1:7447``), waits for its assignment, solves its
  tour onboard, flies it and reports telemetry and progress, keeping what it reports in
  its on-disk outbox ``DIR/uav-N.db`` (default ``./uavcov-agent-store``) until the
  ground has it, see :mod:`uavcov.onboard.agent_node` and :mod:`uavcov.onboard.outbox`;
* ``uav-agent tsp FILE [--ga paper|enhanced] [--seed N] [--time-budget S] ...`` solves a
  TSPLIB ``EUC_2D`` file (node 1 is the base) or a JSON list of ``[x, y]`` points (the
  first is the base) with the onboard GA and prints one JSON object
  ``{"order", "length", "seconds", "generations"}``;
* ``uav-agent --id N show DIR/plan.json`` prints the share of a plan given to UAV N;
* ``uav-agent --id N fly DIR/plan.json [--mavlink URL] [--speedup X] [--timeout S]
  [--ready-timeout S] [--telemetry FILE]`` flies UAV N's tour on the built-in simulator
  (or the autopilot at URL), optionally writing its filtered telemetry as JSON Lines, see
  :mod:`uavcov.onboard.fly`.

Options given before a subcommand (``--mavlink``, ``--speedup``, ``--timeout``,
``--ready-timeout``, ``--sim-arg``) also apply to ``fly`` unless it sets its own.

Exit status: 0 ok, 1 flight failure (the agent, ``fly``), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, get_args

from uavcov.common.errors import InputError
from uavcov.common.logs import LogFormat, configure_logging

from .outbox import DEFAULT_MAX_RECORDS, DEFAULT_STORE_DIR

__all__ = ["main"]

log = logging.getLogger("uavcov.onboard")


_READY_HELP = ("wall seconds to wait for a booting vehicle: to take the mission, then to be "
               "ready to arm (GPS 3D fix, EKF, prearm checks); default 120")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="uav-agent", description="uavcov onboard agent for one quadcopter. Without a "
        "command: join the ground station over Zenoh, wait for this UAV's assignment, solve "
        "its tour, fly it and report telemetry and progress (exit 0 when every PoI was "
        "reached and the vehicle is landed and disarmed, 1 on a flight failure, 2 on bad "
        "input).")
    p.add_argument("--id", type=int, help="this UAV's id (>= 1)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT", dest="agent_connect",
                   help="Zenoh endpoint of the ground station's router, repeatable "
                   "(default tcp/127.0.0.1:7447, or the --zenoh-config file's)")
    p.add_argument("--zenoh-config", type=Path, metavar="FILE",
                   help="Zenoh JSON5 config file (TLS, credentials, ...)")
    p.add_argument("--namespace", default=None, metavar="NS",
                   help="key namespace shared with the ground station (uavcov)")
    p.add_argument("--mavlink", metavar="URL", dest="agent_mavlink",
                   help="autopilot to fly (as for fly); default: the built-in simulator")
    p.add_argument("--speedup", type=float, dest="agent_speedup", metavar="X",
                   help="simulated seconds per wall second (simulator, 1)")
    p.add_argument("--sim-arg", action="append", default=[], metavar="ARG",
                   dest="agent_sim_args", help="extra flag for the built-in simulator, "
                   "repeatable")
    p.add_argument("--timeout", type=float, metavar="S", dest="agent_timeout",
                   help="give up after S wall seconds, waiting included (RTL if flying)")
    p.add_argument("--ready-timeout", type=float, metavar="S", dest="agent_ready_timeout",
                   help=_READY_HELP)
    p.add_argument("--store-dir", type=Path, metavar="DIR", dest="agent_store_dir",
                   help="the on-disk outbox's folder: every progress message and photo, "
                   "and the track flown, are kept in DIR/uav-N.db and delivered again "
                   "once a ground out of reach is back, across agent restarts (default "
                   f"./{DEFAULT_STORE_DIR})")
    p.add_argument("--store-max-records", type=int, metavar="N",
                   dest="agent_store_max_records",
                   help="the outbox's bound: past N records the oldest track points go "
                   "first, never this mission's progress or photos (default "
                   f"{DEFAULT_MAX_RECORDS:,})")
    p.add_argument("--log-format", choices=get_args(LogFormat), default="text",
                   help="log lines on stderr: text (default) or json (one object a line)")
    sub = p.add_subparsers(dest="command", required=False)
    show = sub.add_parser("show", help="print this UAV's share of a plan.json")
    show.add_argument("plan", type=Path, help="plan.json written by ground-station plan")
    fly = sub.add_parser("fly", help="fly this UAV's tour of a plan.json (simulator by default)",
                         description="Fly this UAV's tour: upload, arm, take off, AUTO, RTL. "
                         "Exit 0 only when every PoI was reached and the vehicle is landed "
                         "and disarmed.")
    fly.add_argument("plan", type=Path, help="plan.json written by ground-station plan")
    fly.add_argument("--mavlink", metavar="URL",
                     help="autopilot to fly: udp:HOST:PORT (send to), udpin:HOST:PORT "
                     "(listen), tcp:HOST:PORT, serial:PATH[:BAUD]; default: start the "
                     "built-in simulator")
    fly.add_argument("--speedup", type=float, default=None,
                     help="simulated seconds per wall second (simulator, 1)")
    fly.add_argument("--timeout", type=float, metavar="S",
                     help="give up (RTL) after S wall seconds")
    fly.add_argument("--ready-timeout", type=float, metavar="S", help=_READY_HELP)
    fly.add_argument("--sim-arg", action="append", default=[], metavar="ARG",
                     help="extra flag for the built-in simulator, repeatable "
                     "(e.g. --sim-arg=--fault-arm-refuse)")
    fly.add_argument("--sortie", type=int, metavar="K",
                     help="a share flown in sorties: fly its sortie K (1, 2, ...)")
    fly.add_argument("--telemetry", type=Path, metavar="FILE",
                     help="write the filtered telemetry to FILE, one JSON object per "
                     "position sample (JSON Lines)")
    tsp = sub.add_parser("tsp", help="solve a closed tour from node 0 with the onboard GA",
                         description="Solve a TSPLIB EUC_2D file (node 1 = base) or a JSON "
                         "list of [x, y] points (first = base); print the tour as JSON.")
    tsp.add_argument("file", type=Path, help=".tsp (TSPLIB) or .json point list")
    tsp.add_argument("--ga", choices=("paper", "enhanced"), default="enhanced",
                     help="paper: the paper's GA; enhanced (default): the memetic GA")
    tsp.add_argument("--seed", type=int, default=0, help="random seed (0)")
    tsp.add_argument("--time-budget", type=float, help="stop after S seconds (enhanced)")
    tsp.add_argument("--population", type=int,
                     help="population size, rounded up to a multiple of 4 (paper 20, enhanced 8)")
    tsp.add_argument("--generations", type=int,
                     help="generations (paper: exactly, default 100; enhanced: at most)")
    tsp.add_argument("--tour-out", type=Path, help="also write a TSPLIB .tour file")
    return p


def uav_share(plan: dict[str, Any], uav_id: int, source: str) -> dict[str, Any]:
    """This UAV's entry of a plan.json document, with its PoIs resolved to positions."""
    if plan.get("kind") != "uavcov.plan" or plan.get("version") != 1:
        raise InputError(source, "version", "not a version-1 uavcov plan.json")
    for i, uav in enumerate(plan.get("uavs", [])):
        if uav.get("id") == uav_id:
            pois = {p["id"]: p for p in plan["pois"]}
            missing = [pid for pid in uav["poi_ids"] if pid not in pois]
            if missing:
                raise InputError(source, f"uavs[{i}].poi_ids", f"unknown PoI ids {missing[:5]}")
            return {**uav, "pois": [pois[pid] for pid in uav["poi_ids"]]}
    ids = [u.get("id") for u in plan.get("uavs", [])]
    raise InputError(source, "uavs", f"no UAV with id {uav_id} (the plan has {ids})")


def _show(args: argparse.Namespace) -> int:
    if args.id is None or args.id < 1:
        raise InputError("command line", "--id", f"{args.id} is not a UAV id (>= 1)")
    try:
        doc = json.loads(args.plan.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(str(args.plan), "file", f"cannot read plan: {exc}") from None
    print(json.dumps(uav_share(doc, args.id, str(args.plan)), indent=2))
    return 0


def _positive(flag: str, value: float | None) -> None:
    if value is not None and not value > 0:
        raise InputError("command line", flag, f"{value} must be positive")


def _tsp(args: argparse.Namespace) -> int:
    import numpy as np

    from uavcov.common.planning.tsp_ga import solve_enhanced, solve_paper
    from uavcov.common.tsplib import read_instance, write_tour

    _positive("--time-budget", args.time_budget)
    _positive("--population", args.population)
    _positive("--generations", args.generations)
    if args.seed < 0:
        raise InputError("command line", "--seed", f"{args.seed} is negative")
    instance = read_instance(args.file)
    dist = instance.distances()
    if args.ga == "enhanced":
        from uavcov.common.solver_warmup import load_kernels_saying

        load_kernels_saying(log)  # the first solve after install compiles them: said so
        from uavcov.common.planning.tsp_kernels import warm_up

        warm_up()  # runs them once, so "seconds" measures the solve only
    rng = np.random.default_rng(args.seed)
    if args.ga == "paper":
        result = solve_paper(dist, rng, population=args.population or 20,
                             generations=args.generations or 100)
    else:
        result = solve_enhanced(dist, rng, population=args.population or 8,
                                max_generations=args.generations or 100_000,
                                time_budget_s=args.time_budget)
    if args.tour_out is not None:
        write_tour(args.tour_out, instance.name, result.order, result.length)
    length: float | int = round(result.length) if instance.rounded else result.length
    print(json.dumps({"order": [int(i) for i in result.order], "length": length,
                      "seconds": round(result.seconds, 6), "generations": result.generations}))
    return 0


def _fly(args: argparse.Namespace) -> int:
    from uavcov.onboard.fly import FlyOptions, run_fly

    if args.id is None:
        raise InputError("command line", "--id", "fly needs --id N (>= 1)")
    speedup = args.speedup if args.speedup is not None else args.agent_speedup
    return run_fly(FlyOptions(uav_id=args.id, plan=args.plan,
                              mavlink=args.mavlink or args.agent_mavlink,
                              speedup=1.0 if speedup is None else speedup,
                              timeout_s=args.timeout if args.timeout is not None
                              else args.agent_timeout,
                              sim_args=tuple(args.agent_sim_args + args.sim_arg),
                              telemetry=args.telemetry, sortie=args.sortie,
                              ready_timeout_s=_ready_timeout(
                                  args.ready_timeout if args.ready_timeout is not None
                                  else args.agent_ready_timeout)))


def _agent(args: argparse.Namespace) -> int:
    from uavcov.common.keys import DEFAULT_NAMESPACE

    from .agent_node import DEFAULT_CONNECT, AgentOptions, main_agent

    if args.id is None:
        raise InputError("command line", "--id", "the agent needs --id N (>= 1)")
    connect = tuple(args.agent_connect or ())
    if not connect and args.zenoh_config is None:
        connect = (DEFAULT_CONNECT,)
    return main_agent(AgentOptions(
        uav_id=args.id, connect=connect, zenoh_config=args.zenoh_config,
        namespace=args.namespace or DEFAULT_NAMESPACE, mavlink=args.agent_mavlink,
        speedup=1.0 if args.agent_speedup is None else args.agent_speedup,
        sim_args=tuple(args.agent_sim_args), timeout_s=args.agent_timeout,
        ready_timeout_s=_ready_timeout(args.agent_ready_timeout),
        store_dir=args.agent_store_dir or DEFAULT_STORE_DIR,
        store_max_records=(DEFAULT_MAX_RECORDS if args.agent_store_max_records is None
                           else args.agent_store_max_records)))


def _ready_timeout(value: float | None) -> float:
    from .autopilot.readiness import READY_TIMEOUT_S

    return READY_TIMEOUT_S if value is None else value


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``uav-agent``; returns the exit status."""
    args = _parser().parse_args(argv)
    configure_logging(args.log_format)
    try:
        if args.command is None:
            return _agent(args)
        if args.command == "show":
            return _show(args)
        if args.command == "tsp":
            return _tsp(args)
        if args.command == "fly":
            return _fly(args)
    except InputError as exc:
        print(f"uav-agent: error: {exc}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
