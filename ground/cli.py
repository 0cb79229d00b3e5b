"""``ground-station``: the ground station's command line (composition root).

Subcommands:

* ``plan MISSION.toml --out DIR`` or ``plan --area REGION.geojson --uavs N --footprint
  circle:150 --pois auto --out DIR``: mesh and cluster, write plan.json, plan.geojson and
  plan.png;
* ``demo [--out DIR]``: the main job on the embedded default, the paper's scenario 2.

Exit status: 0 done, 1 unexpected failure, 2 bad input or an infeasible mission (nothing
written), 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import time
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from uavcov.common.errors import InfeasibleMissionError, InputError
from uavcov.common.logs import configure_logging

from .plan_worker import PlanWorker

if TYPE_CHECKING:
    # Kept out of start-up: importing it pulls numpy, scipy and pyproj, and the
    # allocation worker must be forked before those load.
    from uavcov.common.mission import Mission

    from .plan_model import Plan

log = logging.getLogger("uavcov.ground")

DEMO_SCENARIO = "paper_scenario_2.toml"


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

    demo = sub.add_parser("demo", help="plan the paper's scenario 2 (4 UAVs, 80 PoIs) and fly "
                          "it on built-in simulated quadcopters",
                          description="Plan the paper's scenario 2, then fly every UAV's tour "
                          "with its own uav-agent process and simulated quadcopter (MAVLink "
                          "over loopback UDP), all at once.")
    demo.add_argument("--out", type=Path, default=Path("uavcov-demo"),
                      help="output folder (default: ./uavcov-demo)")
    demo.add_argument("--no-figure", action="store_true", help="skip plan.png")
    demo.add_argument("--no-fly", action="store_true", help="plan only, fly nothing")
    demo.add_argument("--speedup", type=float, default=50.0,
                      help="simulated seconds per wall second (50)")
    return p


def _add_plan_flags(plan: argparse.ArgumentParser) -> None:
    plan.add_argument("--out", type=Path, required=True, help="output folder")
    plan.add_argument("--no-figure", action="store_true", help="skip plan.png")
    plan.add_argument("--seed", type=int, help="random seed (overrides the mission file's)")
    quick = plan.add_argument_group("quick form (instead of a mission file)")
    quick.add_argument("--area", type=Path,
                       help="GeoJSON FeatureCollection with role area / no_fly / base features")
    quick.add_argument("--uavs", type=int, help="number of UAVs, named 1..N")
    quick.add_argument("--footprint", help="circle:R | square:S | rect:LxW (metres)")
    quick.add_argument("--pois", default="auto", help="number of PoIs, or auto (default)")
    quick.add_argument("--speed-mps", type=float, default=10.0, help="cruise speed m/s (10)")
    quick.add_argument("--endurance-s", type=float, default=1200.0, help="endurance s (1200)")
    quick.add_argument("--altitude-m", type=float, default=50.0,
                       help="altitude m above the base (50)")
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
    quick.add_argument("--base", help="base as LAT,LON when the GeoJSON has no base feature")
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


def _mission_from_args(args: argparse.Namespace) -> Mission:
    from uavcov.common.mission_file import load_mission, mission_from_geojson

    if args.mission is not None and args.area is not None:
        raise InputError("command line", "--area", "give a mission file or --area, not both")
    if args.mission is not None:
        mission = load_mission(args.mission)
    elif args.area is not None:
        if args.uavs is None:
            raise InputError("command line", "--uavs", "missing: how many UAVs fly (--uavs N)")
        if args.footprint is None:
            raise InputError("command line", "--footprint",
                             "missing: the sensor footprint, e.g. --footprint circle:150")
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


def _demo_mission() -> Mission:
    """The embedded default: the paper's scenario 2 shipped inside the package."""
    from uavcov.common.mission_file import load_mission

    scenario = resources.files("uavcov.ground.scenarios").joinpath(DEMO_SCENARIO)
    with resources.as_file(scenario) as path:
        return load_mission(path)


def _import_figures() -> None:
    from . import figures  # noqa: F401


def _run_plan(load: Callable[[], Mission], out_dir: Path, *, figure: bool) -> int:
    with contextlib.ExitStack() as stack:
        mission = load()  # bad input fails here, before the heavy imports below
        worker = PlanWorker.start_if_safe(_import_figures if figure else None)
        if worker is not None:
            stack.enter_context(worker)
        from uavcov.common.footprint import format_coverage
        from uavcov.common.planning.allocation import AllocateFn, allocate

        from .plan_files import write_plan_outputs
        from .planner import plan_mission

        log.info("planning", extra={"mission": mission.name, "seed": mission.seed,
                                    "uavs": len(mission.fleet)})
        t0 = time.perf_counter()
        allocate_fn: AllocateFn = worker.allocate if worker is not None else allocate
        plan = plan_mission(mission, allocate_fn=allocate_fn)
        t1 = time.perf_counter()
        render: Callable[[Plan, Path], None] | None = None
        if figure:  # imported here: with a worker, it loaded while K-means ran
            from .figures import render_plan_figure

            render = render_plan_figure
        written = write_plan_outputs(plan, out_dir, figure=render)
        t2 = time.perf_counter()
    log.info("plan written", extra={"out": str(out_dir), "plan_s": round(t1 - t0, 3),
                                    "write_s": round(t2 - t1, 3)})
    if plan.coverage_fraction < 1.0 - 1e-9:
        log.warning(
            "the footprints do not cover the whole region",
            extra={"covered": format_coverage(plan.coverage_fraction),
                   "hint": 'set meshing.pois = "auto" (or --pois auto) for full coverage'},
        )
    print(f"{mission.name}: {plan.pois_m.shape[0]} PoIs ({plan.mesh_iterations} meshing "
          f"iterations), coverage {format_coverage(plan.coverage_fraction)}, "
          f"overlap {100 * plan.overlap_fraction:.1f} %")
    for share in plan.shares:
        print(f"  UAV {share.uav.id}: {len(share.poi_ids)} PoIs, est. tour "
              f"{share.estimated_tour_m / 1000:.2f} km, {share.estimated_flight_s / 60:.1f} min")
    for path in written:
        print(f"  wrote {path}")
    return 0


def _fly_demo(plan_json: Path, speedup: float) -> int:
    """Fly every UAV of the written plan locally; 0 only if every PoI was reached."""
    from .local_flight import fly_plan_locally

    if not speedup > 0:
        raise InputError("command line", "--speedup", f"{speedup} must be positive")
    print(f"flying {plan_json} on simulated quadcopters at {speedup:g}x ...", flush=True)
    flights = fly_plan_locally(plan_json, speedup=speedup, timeout_s=600.0)
    for f in flights:
        outcome = "all PoIs reached, landed, disarmed" if f.exit_status == 0 else (
            f"FAILED (exit {f.exit_status}), see {f.log}")
        print(f"  UAV {f.uav}: {f.pois} PoIs, {f.seconds:.1f} s wall: {outcome}")
    done = all(f.exit_status == 0 for f in flights)
    total = sum(f.pois for f in flights)
    print(f"mission {'complete' if done else 'INCOMPLETE'}: "
          f"{sum(f.pois for f in flights if f.exit_status == 0)} of {total} PoIs covered")
    return 0 if done else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ground-station``; returns the exit status."""
    args = _parser().parse_args(argv)
    # Planning's matrices are small: one BLAS thread is as fast, and it keeps this process
    # single-threaded, so the plan worker can be forked safely.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    configure_logging(args.log_format, args.log_level)
    try:
        if args.command == "plan":
            return _run_plan(lambda: _mission_from_args(args), args.out,
                             figure=not args.no_figure)
        if args.command == "demo":
            status = _run_plan(_demo_mission, args.out, figure=not args.no_figure)
            if status != 0 or args.no_fly:
                return status
            return _fly_demo(args.out / "plan.json", args.speedup)
    except (InputError, InfeasibleMissionError) as exc:
        print(f"ground-station: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
