"""``python -m uavcov.onboard.sim``: the same as ``uav-sim``."""

from __future__ import annotations

import sys

from uavcov.onboard.sim.cli import main

if __name__ == "__main__":
    sys.exit(main())
