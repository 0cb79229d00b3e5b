"""``python -m uavcov.onboard`` runs the uav-agent command line."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
