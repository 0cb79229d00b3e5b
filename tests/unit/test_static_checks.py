"""ruff and mypy (strict, configured in pyproject.toml) pass on the whole checkout.

The tools are the ones installed next to the interpreter running the tests; the sources
are checked as the installed ``uavcov.*`` packages, the tests and benchmarks as files.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = 300  # a cold mypy cache on the whole tree takes a while


def run_tool(tool: str, *args: str) -> None:
    """Run ``tool args`` from the checkout root; fail showing its output unless it exits 0."""
    exe = Path(sys.executable).parent / tool
    assert exe.is_file(), f"{tool} is not installed next to {sys.executable}"
    result = subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=ROOT,
                            timeout=TIMEOUT_S, check=False)
    assert result.returncode == 0, (
        f"`{tool} {' '.join(args)}` exited {result.returncode}:\n{result.stdout}{result.stderr}")


def test_ruff_finds_nothing_in_the_checkout() -> None:
    run_tool("ruff", "check", ".")


def test_mypy_passes_on_the_installed_packages() -> None:
    run_tool("mypy", "-p", "uavcov.common", "-p", "uavcov.ground", "-p", "uavcov.onboard")


def test_mypy_passes_on_the_tests() -> None:
    run_tool("mypy", "tests")


def test_mypy_passes_on_the_benchmarks() -> None:
    if not any((ROOT / "bench").rglob("*.py")):
        pytest.skip("bench/ has no Python files yet")
    run_tool("mypy", "bench")
