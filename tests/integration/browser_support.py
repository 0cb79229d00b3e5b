"""Headless Chromium for the dashboard tests: Debian's ``chromium`` and ``chromium-driver``
packages driven by Selenium (no browser download; .ci/run installs them)."""

from __future__ import annotations

import contextlib
import json
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")

def require_chromium() -> None:
    """AssertionError saying what to install when the browser is missing: these tests
    are part of the suite, never skipped."""
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    if missing and not (shutil.which("chromium") and shutil.which("chromedriver")):
        raise AssertionError(f"{', '.join(missing)} missing: install Debian's packages "
                             "(apt-get install -y chromium chromium-driver)")


@contextlib.contextmanager
def chromium(width: int = 1500, height: int = 900) -> Iterator[Any]:
    """A headless Chromium WebDriver; quit on exit."""
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    require_chromium()
    opts = Options()
    opts.binary_location = str(CHROMIUM if CHROMIUM.exists() else shutil.which("chromium"))
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={width},{height}", "--disable-extensions",
                "--no-first-run", "--disable-background-networking"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver_path = CHROMEDRIVER if CHROMEDRIVER.exists() else Path(str(shutil.which(
        "chromedriver")))
    driver = webdriver.Chrome(options=opts, service=Service(str(driver_path)))
    try:
        yield driver
    finally:
        driver.quit()


def page_model(driver: Any) -> dict[str, Any]:
    """What the page holds: its model's view and counts, and its frame statistics."""
    doc: dict[str, Any] = json.loads(driver.execute_script(
        "const u = window.uavcov; if (!u || !u.model.view) return 'null';"
        "return JSON.stringify({view: u.model.view, events: u.model.events.length,"
        " visits: u.model.visits.length, frames: u.stats.frames,"
        " applyMs: u.stats.applyMs, resetMs: u.stats.resetMs, stepMs: u.stats.stepMs});")
        or "null") or {}
    return doc


def wait_until(what: str, pred: Callable[[], Any], timeout_s: float,
               on_timeout: Callable[[], str] = lambda: "") -> Any:
    """The first truthy ``pred()`` within ``timeout_s``; AssertionError naming ``what``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}\n{on_timeout()}")
        time.sleep(0.1)  # polling the page: a condition check, not a readiness sleep
