"""``uav-agent``: the onboard agent's command line (composition root).

For now: ``uav-agent --id N show DIR/plan.json`` prints the PoIs a plan gives UAV N, the
input its tour solver and flight will start from. Exit status: 0 ok, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uavcov.common.errors import InputError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uav-agent",
                                description="uavcov onboard agent for one quadcopter.")
    p.add_argument("--id", type=int, required=True, help="this UAV's id (>= 1)")
    sub = p.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="print this UAV's share of a plan.json")
    show.add_argument("plan", type=Path, help="plan.json written by ground-station plan")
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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``uav-agent``; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        if args.id < 1:
            raise InputError("command line", "--id", f"{args.id} is not a UAV id (>= 1)")
        try:
            doc = json.loads(args.plan.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(str(args.plan), "file", f"cannot read plan: {exc}") from None
        share = uav_share(doc, args.id, str(args.plan))
        print(json.dumps(share, indent=2))
        return 0
    except InputError as exc:
        print(f"uav-agent: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
