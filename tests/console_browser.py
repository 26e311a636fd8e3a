"""Debian's headless chromium driven by selenium, for the operator console's real-browser tests."""

from __future__ import annotations

import os
import shutil

import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


def require_browser() -> None:
    """Skip (or fail, with TELEOP_REQUIRE_BROWSER=1 as CI sets it) without chromium, its driver or selenium."""
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not os.path.exists(p)]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("selenium")
    if missing:
        why = f"no {', '.join(missing)} (.ci/run installs Debian's chromium and chromium-driver)"
        if os.environ.get("TELEOP_REQUIRE_BROWSER"):
            pytest.fail(why)
        pytest.skip(why)


def headless_chromium(profile_dir):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-quic",
              "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
              "--window-size=1100,950", "--force-device-scale-factor=1", f"--user-data-dir={profile_dir}"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
