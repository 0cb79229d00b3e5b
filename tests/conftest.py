"""Suite-wide: no test reads a path beside the checkout (tests/checkout_guard.py); pymavlink
speaks MAVLink 2 in this process, as in the package, whichever test imports it first (it
reads MAVLINK20 once, at its first import: a test module that loads ``mavwp`` at collection
and a later import of the package's adapter would otherwise disagree); the fixtures of the
fleet integration tests (processes from tests/integration/fleet_support.py, always stopped
at the end)."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from collections.abc import Iterator
from pathlib import Path

import checkout_guard
import pytest
from fleet_support import MISSION_TOML, Proc

checkout_guard.install()


@pytest.fixture
def procs() -> Iterator[list[Proc]]:
    started: list[Proc] = []
    yield started
    for p in started:
        p.stop()


@pytest.fixture
def mission(tmp_path: Path) -> Path:
    path = tmp_path / "fleet-small.toml"
    path.write_text(MISSION_TOML)
    return path
