"""``ground-station``: the ground station's command line (composition root).

Subcommands:

* ``plan MISSION.toml --out DIR`` or ``plan --area REGION.geojson --uavs N --footprint
  circle:150 --pois auto --out DIR``: mesh and cluster, write plan.json, plan.geojson and
  plan.png (``--camera PRESET --gsd-cm X`` instead of ``--footprint``: the footprint,
  altitude and GSD from a survey camera, printed and recorded in plan.json);
* ``start MISSION.toml [--listen EP] [--local-fleet N] [--state-dir DIR] ...`` (or the
  same quick flags as ``plan``): plan, then fly the mission with the agents over Zenoh
  (see :mod:`uavcov.ground.station`); ``--local-fleet N`` also starts N agents, each with
  its own simulated quadcopter;
* ``demo [--out DIR]``: the main job on the embedded default, the paper's scenario 2 as a
  photo survey (``scenarios/paper_scenario_2_survey.toml``: a quarter of its size, a
  camera at every PoI), flown by a local fleet of 4 with the simulators' cameras, with the
  live dashboard (``--http``, 127.0.0.1:8080);
* ``rtl``, ``pause``, ``resume``, ``replay STATE_DIR`` (:mod:`uavcov.ground.operator_cli`)
  and ``report STATE_DIR`` (:mod:`uavcov.ground.mission_report`);
* ``certs``, ``acl``: TLS certificates and Zenoh access-control configs.

Exit status: 0 done (``start``: every PoI covered), 1 failure or incomplete coverage,
2 bad input or an infeasible mission (nothing written), 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import logging
import math
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from uavcov.common.errors import InfeasibleMissionError, InputError, UavcovError
from uavcov.common.logs import configure_logging
from uavcov.common.solver_warmup import KernelWarmUp

from .plan_worker import PlanWorker

if TYPE_CHECKING:
    # Kept out of start-up: importing it pulls numpy, scipy and pyproj, and the
    # allocation worker must be forked before those load.
    from uavcov.common.camera import CameraPlan
    from uavcov.common.mission import EnergySettings, Mission

    from .dashboard.server import HttpOptions
    from .plan_model import Plan

log = logging.getLogger("uavcov.ground")

DEMO_SCENARIO = "paper_scenario_2_survey.toml"
SWITCH_INTERVAL_S = 0.0005  # the ground station's GIL switch interval (see _run_start)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ground-station",
        description="uavcov ground station: plan coverage missions for a group of UAVs.",
    )
    p.add_argument("--log-format", choices=("text", "json"), default="text",
                   help="log line format on stderr (default: text)")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    sub = p.add_subparsers(dest="command", required=True)

    plan = sub.add_parser("plan", help="mesh and cluster a mission, write the plan files",
                          description="Mesh the region into PoIs (Lloyd / CVT), split them "
                          "among the UAVs (K-means), write plan.json, plan.geojson, plan.png.")
    plan.add_argument("mission", nargs="?", type=Path,
                      help="mission TOML file (see docs/mission-file.md); or use --area")
    _add_plan_flags(plan)

    start = sub.add_parser(
        "start", help="plan a mission and fly it with the agents over Zenoh",
        description="Plan (mesh + cluster), publish each UAV's assignment over Zenoh, collect "
        "the tours, track telemetry and visited PoIs, and end when every UAV is home and "
        "landed, writing the report. Exit 0 on full coverage.")
    start.add_argument("mission", nargs="?", type=Path,
                       help="mission TOML file (see docs/mission-file.md); or use --area")
    _add_plan_flags(start, out=False)
    _add_start_flags(start)

    demo = sub.add_parser("demo", help="survey the paper's scenario 2 (a quarter of its size) "
                          "with 4 simulated quadcopters and their cameras",
                          description="Plan the paper's scenario 2 as a photo survey (a "
                          "quarter of its size, a DJI Phantom 4 Pro at 100 m, 70/70 %% "
                          "overlap) and fly it: this ground station, 4 uav-agent processes "
                          "and their simulated quadcopters, over loopback Zenoh and MAVLink; "
                          "one confirmed photo at every PoI (photos.geojson, geo.txt).")
    demo.add_argument("--out", type=Path, default=Path("uavcov-demo"),
                      help="output folder (default: ./uavcov-demo)")
    demo.add_argument("--no-figure", action="store_true",
                      help="skip plan.png and flight.png")
    demo.add_argument("--no-fly", action="store_true", help="plan only, fly nothing")
    demo.add_argument("--speedup", type=float, default=50.0,
                      help="simulated seconds per wall second (50)")
    demo.add_argument("--timeout", type=float, default=600.0, metavar="S",
                      help="give up after S wall seconds (600)")
    demo.add_argument("--autopilot", default="ardupilot", metavar="NAME[,NAME...]",
                      help="the simulated quadcopters' autopilot, ardupilot or px4; a list "
                      "is dealt out in turn (ardupilot,px4: a mixed fleet) (ardupilot)")
    demo.add_argument("--http", default="127.0.0.1:8080", metavar="HOST:PORT",
                      help="serve the live dashboard here (127.0.0.1:8080; a free port if "
                      "that one is taken)")
    demo.add_argument("--no-http", action="store_true", help="no dashboard")
    report = sub.add_parser(
        "report", help="write mission-report.png and mission-report.md from a recorded "
        "mission", description="Read a mission's state folder (finished, interrupted or "
        "still running) and write mission-report.png (tours vs tracks, coverage map, UAV "
        "timeline) and mission-report.md (summary, per-UAV table, re-plans, problems); "
        "see docs/report.md.")
    report.add_argument("state_dir", type=Path, metavar="STATE_DIR",
                        help="the --state-dir of a `start` (or the --out of a `demo`)")
    report.add_argument("--out", type=Path, metavar="DIR",
                        help="write the two files here (default: STATE_DIR)")
    _add_security_parsers(sub)
    from .operator_cli import add_operator_parsers

    add_operator_parsers(sub)
    return p


def _add_security_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``certs`` and ``acl`` (see :mod:`uavcov.ground.security` and docs/security.md)."""
    certs = sub.add_parser(
        "certs", help="make the operator CA, the ground's and each UAV's TLS certificates",
        description="Write an operator CA (ca.pem, ca-key.pem; one already in --out is "
        "reused, never overwritten), the ground router's certificate (ground.pem, CN ground) "
        "and one client certificate per UAV (uav<N>.pem, CN uav<N>), EC P-256, keys mode 0600.")
    certs.add_argument("--out", type=Path, required=True, help="folder for the files")
    certs.add_argument("--uavs", required=True, metavar="IDS", help="UAV ids, e.g. 1,2,3")
    certs.add_argument("--ground-host", action="append", default=[], metavar="NAME",
                       help="DNS name of the ground in its certificate, repeatable or a comma "
                       "list (default localhost and 127.0.0.1 when neither this nor "
                       "--ground-ip is given)")
    certs.add_argument("--ground-ip", action="append", default=[], metavar="IP",
                       help="IP address of the ground in its certificate, repeatable")
    certs.add_argument("--days", type=int, default=365, help="certificate validity days (365)")
    certs.add_argument("--ca-days", type=int, default=3650, help="validity of a new CA (3650)")
    certs.add_argument("--no-ground", action="store_true",
                       help="skip the ground certificate (e.g. to re-issue one UAV's)")
    certs.add_argument("--force", action="store_true",
                       help="replace existing certificates and keys (never the CA)")
    acl = sub.add_parser(
        "acl", help="write the Zenoh configs: ground.json5 (TLS, access control), uav<N>.json5",
        description="Write ready-to-use Zenoh JSON5 configs: ground.json5 for `start "
        "--zenoh-config` (TLS listen, mutual TLS or user/password, access control: each UAV "
        "may use its own keys only) and uav<N>.json5 for `uav-agent --zenoh-config`.")
    acl.add_argument("--uavs", required=True, metavar="IDS", help="UAV ids, e.g. 1,2,3")
    acl.add_argument("--out", type=Path, required=True, help="folder for the configs")
    acl.add_argument("--namespace", default="uavcov", help="key namespace (uavcov)")
    acl.add_argument("--tls-dir", type=Path, metavar="DIR",
                     help="the folder written by `certs` (required; mutual TLS by default)")
    acl.add_argument("--users", type=Path, metavar="FILE",
                     help="user:password lines: authenticate the UAVs by user/password (over "
                     "TLS) instead of by certificate")
    acl.add_argument("--listen", default="tls/0.0.0.0:7447", metavar="ENDPOINT",
                     help="the ground router's TLS endpoint (tls/0.0.0.0:7447)")
    acl.add_argument("--connect", metavar="ENDPOINT", help="the agents' endpoint (default "
                     "tls/<the ground certificate's first name>:<the --listen port>)")
    acl.add_argument("--agent-tls-dir", type=Path, metavar="DIR",
                     help="where the agents keep ca.pem and their certificate (default: "
                     "--tls-dir)")
    acl.add_argument("--force", action="store_true", help="replace existing configs")


def _run_security(args: argparse.Namespace) -> int:
    """``certs`` and ``acl``."""
    from . import security

    if args.command == "certs":
        plan, written = security.run_certs(
            args.out, args.uavs, hosts=args.ground_host, ips=args.ground_ip, days=args.days,
            ca_days=args.ca_days, ground=not args.no_ground, force=args.force)
        if not plan.new_ca:
            print(f"using the existing CA in {args.out}")
    else:
        written = security.run_acl(
            args.out, args.uavs, tls_dir=args.tls_dir, users=args.users,
            namespace=args.namespace, listen=args.listen, connect=args.connect,
            agent_tls_dir=args.agent_tls_dir, force=args.force)
    for path in written:
        print(f"  wrote {path}")
    return 0


def _add_plan_flags(plan: argparse.ArgumentParser, *, out: bool = True) -> None:
    if out:
        plan.add_argument("--out", type=Path, required=True, help="output folder")
    plan.add_argument("--no-figure", action="store_true", help="skip the figures")
    plan.add_argument("--seed", type=int, help="random seed (overrides the mission file's)")
    quick = plan.add_argument_group("quick form (instead of a mission file)")
    quick.add_argument("--area", type=Path,
                       help="GeoJSON FeatureCollection with role area / no_fly / base features")
    quick.add_argument("--uavs", type=int, help="number of UAVs, named 1..N")
    quick.add_argument("--footprint", help="circle:R | square:S | rect:LxW (metres)")
    quick.add_argument("--pois", default="auto", help="number of PoIs, or auto (default)")
    quick.add_argument("--speed-mps", type=float, default=10.0, help="cruise speed m/s (10)")
    quick.add_argument("--endurance-s", type=float, default=1200.0, help="endurance s (1200)")
    quick.add_argument("--altitude-m", type=float,
                       help="altitude m above the base (50; with --camera, the camera's)")
    cam = plan.add_argument_group("quick form: a survey camera instead of --footprint")
    cam.add_argument("--camera", metavar="PRESET",
                     help="derive the footprint from this camera: a preset (dji-phantom-4-pro, "
                          "sony-a6000-16mm, sony-rx100-ii, micasense-rededge, "
                          "parrot-sequoia-rgb) or custom:W_MM,H_MM,F_MM,W_PX,H_PX")
    cam.add_argument("--camera-altitude-m", type=float, metavar="M",
                     help="fly the camera at M metres above the base (or --gsd-cm)")
    cam.add_argument("--gsd-cm", type=float, metavar="CM",
                     help="ground sample distance target cm/px: gives the altitude")
    cam.add_argument("--front-overlap", type=float, metavar="PCT",
                     help="overlap between photos north-south, %% (70)")
    cam.add_argument("--side-overlap", type=float, metavar="PCT",
                     help="overlap between photos east-west, %% (70)")
    cam.add_argument("--hold-s", type=float, metavar="S",
                     help="hover S seconds at each PoI before the shot (2)")
    quick.add_argument("--allocation", default="makespan",
                       choices=("makespan", "kmeans", "balanced"),
                       help="makespan (shortest longest tour) | kmeans (the paper's) | "
                            "balanced (sizes proportional to autonomy) (makespan)")
    quick.add_argument("--method", default="lbfgs", help="meshing: lbfgs | lloyd (lbfgs)")
    quick.add_argument("--max-iterations", type=int, default=1000,
                       help="cap on meshing iterations (1000)")
    quick.add_argument("--tolerance-m", type=float, default=0.1,
                       help="meshing movement tolerance m (0.1)")
    quick.add_argument("--reserve-fraction", type=float, default=0.2,
                       help="battery reserve fraction kept unused (0.2)")
    quick.add_argument("--base", metavar="LAT,LON",
                       help="base when the GeoJSON has no base feature; write it as one word, "
                       "--base=-35.36,149.17 (a bare negative value reads as an option)")
    quick.add_argument("--ga", default="enhanced", choices=("paper", "enhanced"),
                       help="tour solver: enhanced (memetic GA) | paper (the paper's GA) "
                            "(enhanced)")
    quick.add_argument("--population", type=int, metavar="N",
                       help="GA population, 4..10000 (solver's choice)")
    quick.add_argument("--generations", type=int, metavar="N",
                       help="GA generations (paper: exactly; enhanced: a cap), 1..1000000 "
                            "(solver's choice)")
    quick.add_argument("--time-budget", type=float, metavar="S",
                       help="enhanced GA: time budget per tour s, 0 < S <= 3600 "
                            "(until stall)")
    quick.add_argument("--clearance-m", type=float, default=10.0, metavar="M",
                       help="detours keep this far from no-fly corners m, 0..1000 (10)")
    # with a mission file these are the file's business: given anyway, they are an error
    plan.set_defaults(quick_flags=tuple(
        (a.dest, a.option_strings[0], a.default)
        for a in (*quick._group_actions, *cam._group_actions) if a.dest != "area"))


def _add_start_flags(start: argparse.ArgumentParser) -> None:
    net = start.add_argument_group("network (Zenoh)")
    net.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                     help="Zenoh endpoint to listen on, repeatable (default "
                     "tcp/127.0.0.1:7447; with --local-fleet a free loopback port)")
    net.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                     help="join an existing Zenoh network at ENDPOINT (repeatable)")
    net.add_argument("--zenoh-config", type=Path, metavar="FILE",
                     help="Zenoh JSON5 configuration (TLS, access control, ...)")
    net.add_argument("--namespace", default="uavcov", help="key namespace (uavcov)")
    web = start.add_argument_group("dashboard (HTTP)")
    web.add_argument("--http", metavar="HOST:PORT",
                     help="serve the live dashboard and the fleet-command API here, e.g. "
                     "127.0.0.1:8080 (off by default; any non-loopback address requires a "
                     "token)")
    web.add_argument("--http-token", metavar="TOKEN",
                     help="the dashboard's token (default: none on loopback, made up "
                     "otherwise and printed in the URL)")
    run = start.add_argument_group("mission")
    run.add_argument("--state-dir", type=Path, metavar="DIR",
                     help="record the mission here (default: a new "
                     "uavcov-missions/<name>-<time> folder)")
    run.add_argument("--report", type=Path, metavar="FILE",
                     help="write the report here (default STATE_DIR/report.json)")
    run.add_argument("--timeout", type=float, metavar="S",
                     help="give up after S wall seconds (default: never)")
    run.add_argument("--status-interval", type=float, default=5.0, metavar="S",
                     help="seconds between status blocks (5)")
    run.add_argument("--altitude-separation", type=float, default=5.0, metavar="M",
                     help="cruise altitudes differ by at least M metres (5)")
    run.add_argument("--takeoff-stagger", type=float, default=10.0, metavar="S",
                     help="vehicle seconds between successive take-offs (10)")
    run.add_argument("--pad-spacing", type=float, default=5.0, metavar="M",
                     help="each UAV's own pad at the base, on a grid M metres apart (5)")
    run.add_argument("--lost-after", default="auto", metavar="S|auto",
                     help="presume a UAV out of contact lost (and re-plan its PoIs) after S "
                     "seconds (0: at once); auto: its remaining flight plus --lost-margin, at "
                     "most --lost-cap (auto)")
    run.add_argument("--lost-margin", type=float, default=60.0, metavar="S",
                     help="--lost-after auto: seconds added to the remaining flight (60)")
    run.add_argument("--lost-cap", type=float, default=900.0, metavar="S",
                     help="--lost-after auto: at most this many seconds (900)")
    run.add_argument("--telemetry-timeout", type=float, default=5.0, metavar="S",
                     help="an airborne UAV whose telemetry stops for S seconds is out of "
                     "contact (5)")
    fleet = start.add_argument_group("local fleet")
    fleet.add_argument("--local-fleet", type=int, metavar="N",
                       help="also start N agents with built-in simulators (N = the fleet "
                       "size of the mission)")
    fleet.add_argument("--speedup", type=float, default=1.0,
                       help="local fleet: simulated seconds per wall second (1)")
    fleet.add_argument("--autopilot", default="ardupilot", metavar="NAME[,NAME...]",
                       help="local fleet: the simulators' autopilot, ardupilot or px4; a "
                       "list is dealt out to the UAVs in turn (ardupilot,px4: a mixed "
                       "fleet) (ardupilot)")
    fleet.add_argument("--swap-after-s", type=float, metavar="S",
                       help="local fleet: each simulator swaps the battery of a UAV landed "
                       "between two sorties after S simulated seconds (default: never; "
                       "then `battery-swapped --uav N`)")


def _mission_from_args(args: argparse.Namespace) -> Mission:
    from uavcov.common.mission_file import load_mission, mission_from_geojson

    if args.mission is not None and args.area is not None:
        raise InputError("command line", "--area", "give a mission file or --area, not both")
    if args.mission is not None:
        for dest, flag, default in args.quick_flags:
            if getattr(args, dest) != default:
                raise InputError("command line", flag, f"is for the quick form (--area FILE); "
                                 f"with the mission file {args.mission} set it in the file "
                                 "(see docs/mission-file.md)")
        mission = load_mission(args.mission)
    elif args.area is not None:
        if args.uavs is None:
            raise InputError("command line", "--uavs", "missing: how many UAVs fly (--uavs N)")
        mission = mission_from_geojson(
            args.area, uavs=args.uavs, footprint=args.footprint, pois=args.pois,
            seed=args.seed if args.seed is not None else 0, speed_mps=args.speed_mps,
            endurance_s=args.endurance_s, altitude_m=args.altitude_m,
            allocation=args.allocation, method=args.method,
            max_iterations=args.max_iterations, tolerance_m=args.tolerance_m,
            reserve_fraction=args.reserve_fraction,
            base_lat_lon=_lat_lon(args.base) if args.base else None,
            ga=args.ga, population=args.population, generations=args.generations,
            time_budget_s=args.time_budget, clearance_m=args.clearance_m,
            camera=args.camera, gsd_cm=args.gsd_cm, camera_altitude_m=args.camera_altitude_m,
            front_overlap_pct=args.front_overlap, side_overlap_pct=args.side_overlap,
            hold_s=args.hold_s,
        )
    else:
        raise InputError("command line", "mission", "give a mission TOML file or --area FILE")
    if args.seed is not None and args.seed != mission.seed:
        if args.seed < 0:
            raise InputError("command line", "--seed", f"{args.seed} is negative")
        mission = _with_seed(mission, args.seed)
    return mission


def _with_seed(mission: Mission, seed: int) -> Mission:
    from dataclasses import replace

    return replace(mission, seed=seed)


def _lat_lon(text: str) -> tuple[float, float]:
    try:
        lat_s, lon_s = text.split(",")
        return float(lat_s), float(lon_s)
    except ValueError:
        raise InputError("command line", "--base", f"{text!r} is not LAT,LON") from None


def _lost_after(text: str) -> float | None:
    """``--lost-after``: ``auto`` (None) or a number of seconds."""
    if text.strip().lower() == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        raise InputError("command line", "--lost-after",
                         f"{text!r} is neither a number of seconds nor auto") from None
    if not math.isfinite(value):
        raise InputError("command line", "--lost-after", f"{text!r} is not finite")
    return value


def _demo_mission() -> Mission:
    """The embedded default: the paper's scenario 2 as a photo survey, in the package."""
    from uavcov.common.mission_file import load_mission

    scenario = resources.files("uavcov.ground.scenarios").joinpath(DEMO_SCENARIO)
    with resources.as_file(scenario) as path:
        return load_mission(path)


def _import_figures() -> None:
    from . import figures  # noqa: F401


def _plan(load: Callable[[], Mission], *, preload_figures: bool) -> Plan:
    """Load and plan the mission; K-means runs in a forked worker when that is safe."""
    with contextlib.ExitStack() as stack:
        # The enhanced GA's kernels load (or compile, once after install) in a child
        # process on the other core while this one reads the mission and meshes.
        warm_up: KernelWarmUp | None = stack.enter_context(KernelWarmUp())
        mission = load()  # bad input fails here, before the heavy imports below
        if mission.routing.ga != "enhanced" and warm_up is not None:
            warm_up.close()  # not needed
            warm_up = None
        worker = PlanWorker.start_if_safe(_import_figures if preload_figures else None)
        if worker is not None:
            stack.enter_context(worker)
        from uavcov.common.planning.allocation import AllocateFn, allocate
        from uavcov.common.planning.progress import PlanProgress
        from uavcov.common.progress_view import ProgressView

        from .planner import plan_mission

        log.info("planning", extra={"mission": mission.name, "seed": mission.seed,
                                    "uavs": len(mission.fleet)})
        allocate_fn: AllocateFn = worker.allocate if worker is not None else allocate
        # a bar on a terminal, else a status line every 2 s; nothing for work under 1 s
        noun = "Lloyd iteration" if mission.mesh.method == "lloyd" else "iteration"
        mesh_view = stack.enter_context(ProgressView("mesh", noun, logger=log))
        progress = PlanProgress(
            mesh=mesh_view,
            route=stack.enter_context(ProgressView("route", "generation", unit="gen",
                                                   logger=log)))

        def solver_ready() -> None:
            mesh_view.close()  # its bar, before any line about the solver
            if warm_up is not None:
                warm_up.wait(log)

        return plan_mission(mission, allocate_fn=allocate_fn, progress=progress,
                            solver_ready=solver_ready)


def _write_plan(plan: Plan, out_dir: Path, *, figure: bool) -> list[Path]:
    from .plan_files import write_plan_outputs

    render: Callable[[Plan, Path], None] | None = None
    if figure:
        from .figures import render_plan_figure

        render = render_plan_figure
    return write_plan_outputs(plan, out_dir, figure=render)


def _print_plan(plan: Plan, written: Sequence[Path]) -> None:
    from uavcov.common.footprint import format_coverage

    mission = plan.mission
    if plan.coverage_fraction < 1.0 - 1e-9:
        log.warning(
            "the footprints do not cover the whole region",
            extra={"covered": format_coverage(plan.coverage_fraction),
                   "hint": 'set meshing.pois = "auto" (or --pois auto) for full coverage'},
        )
    print(f"{mission.name}: {plan.pois_m.shape[0]} PoIs ({plan.mesh_iterations} meshing "
          f"iterations), coverage {format_coverage(plan.coverage_fraction)}, "
          f"overlap {100 * plan.overlap_fraction:.1f} %")
    if mission.camera is not None:
        print(f"  {_camera_line(mission.camera)}")
    if mission.energy is not None:
        print(f"  {_energy_line(mission.energy)}")
    for share in plan.shares:
        line = (f"  UAV {share.uav.id}: {len(share.poi_ids)} PoIs, est. tour "
                f"{share.estimated_tour_m / 1000:.2f} km, {share.estimated_flight_s / 60:.1f} min")
        if share.sorties is not None:
            n = share.sorties.count
            line += (f" in {n} sortie{'s' if n != 1 else ''} ("
                     + ", ".join(f"{wh:.1f}" for wh in share.sorties.energy_wh)
                     + f" Wh; {n - 1} battery swap{'s' if n != 2 else ''} included)")
        print(line)
    for path in written:
        print(f"  wrote {path}")
    sys.stdout.flush()


def _energy_line(energy: EnergySettings) -> str:
    """One line on the energy model: the usable battery, the wind and the swap time."""
    m = energy.model
    return (f"energy: {m.battery_wh:g} Wh battery, {m.usable_wh:.1f} Wh usable per sortie, "
            f"wind {m.wind_mps:g} m/s from {m.wind_from_deg:g} deg, battery swap "
            f"{energy.swap_s:g} s")


def _camera_line(camera: CameraPlan) -> str:
    """One line on the camera: altitude, GSD, image and overlap footprints (m)."""
    across, along = camera.image_footprint_m
    east, north = camera.footprint_m
    return (f"camera {camera.camera.name}: {camera.altitude_m:.1f} m, GSD "
            f"{camera.gsd_cm:.2f} cm/px, image {across:.1f} x {along:.1f} m, footprint "
            f"{east:.1f} x {north:.1f} m after {100 * camera.side_overlap:g}/"
            f"{100 * camera.front_overlap:g} % side/front overlap")


def _run_plan(load: Callable[[], Mission], out_dir: Path, *, figure: bool) -> int:
    t0 = time.perf_counter()
    plan = _plan(load, preload_figures=figure)
    t1 = time.perf_counter()
    written = _write_plan(plan, out_dir, figure=figure)
    log.info("plan written", extra={"out": str(out_dir), "plan_s": round(t1 - t0, 3),
                                    "write_s": round(time.perf_counter() - t1, 3)})
    _print_plan(plan, written)
    return 0


@dataclass(frozen=True)
class _StartArgs:
    """What ``start`` and ``demo`` need beyond the mission."""

    state_dir: Path | None = None
    report: Path | None = None
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    zenoh_config: Path | None = None
    namespace: str = "uavcov"
    local_fleet: int | None = None
    speedup: float = 1.0
    swap_after_s: float | None = None
    autopilots: str = "ardupilot"  # the local fleet's simulators, comma-separated
    timeout_s: float | None = None
    status_interval_s: float = 5.0
    altitude_separation_m: float = 5.0
    takeoff_stagger_s: float = 10.0
    pad_spacing_m: float = 5.0
    lost_after_s: float | None = None  # None: auto
    lost_margin_s: float = 60.0
    lost_cap_s: float = 900.0
    telemetry_timeout_s: float = 5.0
    figure: bool = True
    http: str | None = None
    http_token: str | None = None
    http_fallback: bool = False  # the demo: a free port if --http's is taken
    # text logs and stdout on the same terminal: each fleet event shown once, as a fleet
    # line (the log keeps them when it goes to a file, or in JSON)
    one_terminal_stream: bool = False

    @staticmethod
    def from_args(args: argparse.Namespace) -> _StartArgs:
        return _StartArgs(
            state_dir=args.state_dir, report=args.report, listen=tuple(args.listen),
            connect=tuple(args.connect), zenoh_config=args.zenoh_config,
            namespace=args.namespace, local_fleet=args.local_fleet, speedup=args.speedup,
            swap_after_s=args.swap_after_s, autopilots=args.autopilot,
            timeout_s=args.timeout, status_interval_s=args.status_interval,
            altitude_separation_m=args.altitude_separation,
            takeoff_stagger_s=args.takeoff_stagger, pad_spacing_m=args.pad_spacing,
            lost_after_s=_lost_after(args.lost_after), lost_margin_s=args.lost_margin,
            lost_cap_s=args.lost_cap, telemetry_timeout_s=args.telemetry_timeout,
            figure=not args.no_figure, http=args.http, http_token=args.http_token,
            one_terminal_stream=_one_terminal_stream(args))

    def check(self) -> None:
        """InputError naming the first bad flag."""
        for flag, value in (("--speedup", self.speedup), ("--timeout", self.timeout_s),
                            ("--status-interval", self.status_interval_s),
                            ("--telemetry-timeout", self.telemetry_timeout_s)):
            if value is not None and not value > 0:
                raise InputError("command line", flag, f"{value} must be positive")
        for flag, value in (("--lost-after", self.lost_after_s),
                            ("--lost-margin", self.lost_margin_s),
                            ("--lost-cap", self.lost_cap_s),
                            ("--altitude-separation", self.altitude_separation_m),
                            ("--takeoff-stagger", self.takeoff_stagger_s),
                            ("--pad-spacing", self.pad_spacing_m),
                            ("--swap-after-s", self.swap_after_s)):
            if value is not None and not value >= 0:
                raise InputError("command line", flag, f"{value} must not be negative")
        if self.http is not None:
            from .dashboard.server import parse_http_address

            parse_http_address(self.http)
        from .local_fleet import autopilot_list

        autopilot_list(self.autopilots)
        if self.local_fleet is not None and self.local_fleet < 1:
            raise InputError("command line", "--local-fleet", f"{self.local_fleet} must be >= 1")
        from uavcov.common.keys import KeySpace

        try:
            KeySpace(self.namespace)
        except ValueError as exc:
            raise InputError("command line", "--namespace", str(exc)) from None


def _run_start(load: Callable[[], Mission], sa: _StartArgs) -> int:
    """``start``: plan, write the plan into the state folder, fly it over Zenoh."""
    sa.check()
    plan = _plan(load, preload_figures=False)
    mission = plan.mission
    if sa.local_fleet is not None and sa.local_fleet != len(mission.fleet):
        raise InputError("command line", "--local-fleet",
                         f"{sa.local_fleet} agents for a fleet of {len(mission.fleet)} UAVs "
                         f"(ids {[u.id for u in mission.fleet]})")
    state_dir = sa.state_dir or Path("uavcov-missions") / (
        f"{mission.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    from .station import open_store

    store, resume = open_store(state_dir)
    if resume is not None:
        name, pois = resume.meta.get("mission"), resume.meta.get("pois")
        if name != mission.name or pois != str(plan.pois_m.shape[0]):
            store.close()
            raise InputError("command line", "--state-dir",
                             f"{state_dir} holds the unfinished mission {name!r} ({pois} "
                             f"PoIs), not {mission.name!r} ({plan.pois_m.shape[0]} PoIs); "
                             "give the same mission to resume it, or another folder")
        print(f"resuming mission {resume.meta.get('mission_id')} from {state_dir}",
              flush=True)
    written = _write_plan(plan, state_dir, figure=False)
    _print_plan(plan, written)

    from uavcov.common.zenoh_bus import ZenohSettings, open_bus, zenoh_config

    from .fleet_plan import FleetSettings
    from .local_fleet import LocalFleet, autopilot_list, free_loopback_port, simulator_args
    from .station import StationOptions, run_station

    listen = sa.listen
    # A --zenoh-config file's own listen endpoints (e.g. TLS, from `acl`) are used as they
    # are; zenoh_config falls back to tcp/127.0.0.1:7447 when the file has none.
    if not listen and not sa.connect and (sa.local_fleet or sa.zenoh_config is None):
        listen = (f"tcp/127.0.0.1:{free_loopback_port()}",) if sa.local_fleet else (
            "tcp/127.0.0.1:7447",)
    settings = ZenohSettings(mode="router" if not sa.connect else "peer", listen=listen,
                             connect=sa.connect, config_file=sa.zenoh_config)
    shown = listen or sa.connect or tuple(
        json.loads(zenoh_config(settings).get_json("listen/endpoints")))
    opts = StationOptions(
        state_dir=state_dir, namespace=sa.namespace, report=sa.report,
        fleet=FleetSettings(altitude_separation_m=sa.altitude_separation_m,
                            takeoff_stagger_s=sa.takeoff_stagger_s,
                            pad_spacing_m=sa.pad_spacing_m, lost_after_s=sa.lost_after_s,
                            lost_margin_s=sa.lost_margin_s, lost_cap_s=sa.lost_cap_s,
                            telemetry_timeout_s=sa.telemetry_timeout_s),
        timeout_s=sa.timeout_s, status_interval_s=sa.status_interval_s, figure=sa.figure,
        http=_http_options(sa), log_printed_events=not sa.one_terminal_stream)
    fleet: LocalFleet | None = None
    if sa.local_fleet:
        endpoint = (listen or sa.connect)[0]
        fleet = LocalFleet([u.id for u in mission.fleet], endpoint, state_dir / "agents",
                           namespace=sa.namespace, speedup=sa.speedup,
                           extra_args=simulator_args(mission.energy, sa.swap_after_s),
                           autopilots=autopilot_list(sa.autopilots))
    # Bus callbacks (Zenoh's threads) only stamp and enqueue, but each needs the GIL: with
    # Python's default 5 ms switch interval, 50 of them queued behind a busy main thread
    # wait up to 5 ms each. 0.5 ms keeps their delivery stamps within a few ms of arrival.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    # The libraries and the plan are hundreds of thousands of long-lived objects; left to
    # the collector, each full collection walks them all (60-80 ms with the GIL held, every
    # UAV's telemetry waiting). Frozen, a collection walks only what the mission adds.
    gc.collect()
    gc.freeze()
    bus = open_bus(settings, timeout_s=10.0)
    try:
        print(f"ground station on {', '.join(shown)} "
              f"(namespace {sa.namespace})", flush=True)
        status = run_station(plan, bus, opts,
                             on_ready=fleet.start if fleet is not None else lambda: None,
                             store=(store, resume))
    finally:
        if fleet is not None:
            fleet.stop()
        bus.close()
    if sa.figure:
        from .figures import render_plan_figure

        render_plan_figure(plan, state_dir / "plan.png")
    return status


def _http_options(sa: _StartArgs) -> HttpOptions | None:
    """The dashboard's address, or None; the demo falls back to a free port."""
    if sa.http is None:
        return None
    from .dashboard.server import HttpOptions, parse_http_address
    from .local_fleet import free_loopback_port

    host, port = parse_http_address(sa.http)
    if sa.http_fallback and port != 0:
        with socket.socket() as probe:
            try:
                probe.bind((host, port))
            except OSError:
                port = free_loopback_port() if host.startswith("127.") else 0
    return HttpOptions(host, port, sa.http_token)


def _run_report(state_dir: Path, out_dir: Path | None) -> int:
    """``report``: mission-report.png and mission-report.md of a recorded mission."""
    from .mission_report import write_mission_report

    for path in write_mission_report(state_dir, out_dir):
        print(f"  wrote {path}")
    return 0


def _one_terminal_stream(args: argparse.Namespace) -> bool:
    """Whether the text log (stderr) and the fleet lines (stdout) share a terminal."""
    return args.log_format == "text" and sys.stdout.isatty() and sys.stderr.isatty()


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ground-station``; returns the exit status."""
    args = _parser().parse_args(argv)
    # Planning's matrices are small: one BLAS thread is as fast, and it keeps this process
    # single-threaded, so the plan worker can be forked safely.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    configure_logging(args.log_format, args.log_level)
    # SIGTERM ends a mission like Ctrl-C: the report is written, the session closed.
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        if args.command == "plan":
            return _run_plan(lambda: _mission_from_args(args), args.out,
                             figure=not args.no_figure)
        if args.command == "start":
            return _run_start(lambda: _mission_from_args(args), _StartArgs.from_args(args))
        if args.command == "report":
            return _run_report(args.state_dir, args.out)
        if args.command in ("certs", "acl"):
            return _run_security(args)
        if args.command == "demo":
            if args.no_fly:
                return _run_plan(_demo_mission, args.out, figure=not args.no_figure)
            return _run_start(_demo_mission, _StartArgs(
                state_dir=args.out, local_fleet=4, speedup=args.speedup,
                autopilots=args.autopilot, timeout_s=args.timeout, figure=not args.no_figure,
                http=None if args.no_http else args.http, http_fallback=True,
                one_terminal_stream=_one_terminal_stream(args)))
        if args.command in ("rtl", "pause", "resume", "battery-swapped", "replay"):
            from .operator_cli import run_operator

            return run_operator(args, sys.stdout)
    except (InputError, InfeasibleMissionError) as exc:
        print(f"ground-station: error: {exc}", file=sys.stderr)
        return 2
    except UavcovError as exc:  # e.g. the Zenoh session cannot open (port in use)
        print(f"ground-station: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
