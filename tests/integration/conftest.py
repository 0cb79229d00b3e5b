"""Fixtures of the fleet integration tests (see fleet_support.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fleet_support import MISSION_TOML, Proc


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
