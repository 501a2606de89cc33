"""Helpers of the browser tests: the browser, a free port, waiting, screenshots."""

from __future__ import annotations

import os
import shutil
import socket
import time
from pathlib import Path

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shot(driver, name: str, tmp_path: Path) -> Path:
    """A screenshot in ``tmp_path``; also in ``$CHAINTENSION_SCREENSHOTS`` when set."""
    out = tmp_path / f"{name}.png"
    driver.save_screenshot(str(out))
    keep = os.environ.get("CHAINTENSION_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(out, Path(keep) / f"page_{name}.png")
    return out


def wait_for(predicate, timeout=10.0, step=0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return False
