"""Open viewer pages in a headless Chromium (Selenium): for tests, screenshots and timings.

Needs the ``view`` extra (``selenium``) and a Chromium with its driver, e.g. Debian's
``apt-get install chromium chromium-driver``. The browser and driver are found at
``$VLNKIT_CHROMIUM`` / ``$VLNKIT_CHROMEDRIVER``, else on the PATH; naming them keeps Selenium
from trying to download a browser (which fails offline).
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from typing import Any

from vlnkit.errors import ConfigError
from vlnkit.extras import require
from vlnkit.io import atomic_open

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
DRIVERS = ("chromedriver",)


def find_chromium() -> tuple[str, str] | None:
    """(browser, driver) executables, or None when either is missing."""
    browser = os.environ.get("VLNKIT_CHROMIUM") or next(filter(None, map(shutil.which, BROWSERS)), None)
    driver = os.environ.get("VLNKIT_CHROMEDRIVER") or next(filter(None, map(shutil.which, DRIVERS)), None)
    return (browser, driver) if browser and driver else None


def headless_chromium(width: int = 1400, height: int = 1000) -> Any:
    """A Selenium WebDriver of a headless Chromium with a window of ``width`` x ``height`` pixels."""
    webdriver = require("selenium.webdriver", "view", "Opening viewer pages in a headless browser")
    found = find_chromium()
    if found is None:
        raise ConfigError("no Chromium with a driver found (install them: apt-get install chromium "
                          "chromium-driver; or set VLNKIT_CHROMIUM and VLNKIT_CHROMEDRIVER)")
    options = webdriver.ChromeOptions()
    options.binary_location = found[0]
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 f"--window-size={width},{height}", "--allow-file-access-from-files"):
        options.add_argument(flag)
    return webdriver.Chrome(options=options, service=webdriver.ChromeService(executable_path=found[1]))


def wait_ready(driver: Any, page: str, timeout: float = 20.0) -> None:
    """Wait until the page says it has drawn ``page`` ('table' or 'episode'); an error page raises."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready = driver.execute_script("return document.body ? document.body.dataset.ready : ''")
        if ready == page:
            return
        if ready == "error":
            message = driver.execute_script("return document.getElementById('error').innerText")
            raise ConfigError(f"the viewer showed an error instead of the {page}: {message}")
        time.sleep(0.05)
    raise ConfigError(f"the viewer did not draw the {page} within {timeout:g} s")


def screenshot(driver: Any, out: Path) -> Path:
    """Save the browser window as a PNG (atomically)."""
    with atomic_open(out, "wb") as handle:
        handle.write(driver.get_screenshot_as_png())
    return out
