"""The installed ``uavcov`` distribution holds every source module, the data files and the
console scripts: ``package-dir`` maps three folders, and a subpackage missing from
``packages`` would silently drop out of the wheel.
"""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
from pathlib import Path

import pytest

import uavcov.ground

ROOT = Path(__file__).resolve().parents[2]
SOURCE_FOLDERS = ("common", "ground", "onboard")
TIMEOUT_S = 60
SCRIPTS = {
    "ground-station": "uavcov.ground.cli:main",
    "uav-agent": "uavcov.onboard.cli:main",
    "uav-sim": "uavcov.onboard.sim.cli:main",
}


def installed_files() -> set[str]:
    files = importlib.metadata.files("uavcov")
    assert files is not None, "the uavcov distribution lists no files (no RECORD?)"
    return {f.as_posix() for f in files}


def checkout_files(pattern: str) -> set[str]:
    """``uavcov/<folder>/...`` for every file matching ``pattern`` in the source folders."""
    return {
        f"uavcov/{folder}/{path.relative_to(ROOT / folder).as_posix()}"
        for folder in SOURCE_FOLDERS
        for path in (ROOT / folder).rglob(pattern)
        if "__pycache__" not in path.parts
    }


def test_package_metadata_describes_the_imported_installed_package() -> None:
    # A stale uavcov.egg-info on sys.path (e.g. the checkout root as the working directory
    # of `python -m pytest`) would shadow the installed metadata and fool the tests below.
    dist = importlib.metadata.distribution("uavcov")
    located = Path(str(dist.locate_file("uavcov/ground/__init__.py"))).resolve()
    assert located == Path(uavcov.ground.__file__).resolve()


def test_installed_distribution_contains_every_source_module() -> None:
    expected = checkout_files("*.py")
    assert len(expected) > 3
    missing = sorted(expected - installed_files())
    assert not missing, f"modules missing from the installed distribution: {missing}"


def test_installed_distribution_contains_the_scenario_tomls() -> None:
    expected = {f"uavcov/ground/scenarios/{p.name}"
                for p in (ROOT / "ground" / "scenarios").glob("*.toml")}
    assert expected
    missing = sorted(expected - installed_files())
    assert not missing, f"scenario files missing from the installed distribution: {missing}"


def test_installed_distribution_marks_each_package_as_typed() -> None:
    expected = {f"uavcov/{folder}/py.typed" for folder in SOURCE_FOLDERS}
    assert not sorted(expected - installed_files())


@pytest.mark.parametrize(("name", "target"), SCRIPTS.items())
def test_console_script_is_declared_as_an_entry_point(name: str, target: str) -> None:
    dist = importlib.metadata.distribution("uavcov")
    declared = {ep.name: ep.value for ep in dist.entry_points if ep.group == "console_scripts"}
    assert declared.get(name) == target
    assert callable(dist.entry_points[name].load())


@pytest.mark.parametrize("name", SCRIPTS)
def test_installed_console_script_help_exits_0(name: str, tmp_path: Path) -> None:
    script = Path(sys.executable).parent / name
    assert script.is_file(), f"{name} is not installed next to {sys.executable}"
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True,
                            timeout=TIMEOUT_S, cwd=tmp_path, check=False)
    assert result.returncode == 0, result.stderr
    assert f"usage: {name}" in result.stdout
