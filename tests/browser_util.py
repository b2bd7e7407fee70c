"""Headless Chromium screenshots for the browser tests (Debian's ``chromium`` at /usr/bin/chromium).

Without Chromium the browser tests fail when ``CI=true`` (``.ci/run`` installs it) and are
skipped, saying why, elsewhere.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

CHROMIUM = "/usr/bin/chromium"
WINDOW = (1000, 800)
TIMEOUT_S = 120


def require_chromium() -> str:
    if os.access(CHROMIUM, os.X_OK):
        return CHROMIUM
    why = f"headless Chromium not found at {CHROMIUM} (Debian: apt-get install chromium)"
    if os.environ.get("CI") == "true":
        pytest.fail(why + "; .ci/run installs it before the tests")
    pytest.skip(why + "; the browser tests run in CI")


def screenshot(html: Path, png: Path, budget_ms: int | None = None) -> np.ndarray:
    """Render ``html`` in headless Chromium into ``png``; the pixels, shape (H, W, 3) uint8.

    A run that hangs (a loaded machine) is tried once more before the test fails.
    """
    exe = require_chromium()
    for attempt in range(2):
        profile = tempfile.mkdtemp(prefix="ffplan-chromium-")
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={profile}", f"--screenshot={png}", f"--window-size={WINDOW[0]},{WINDOW[1]}"]
        if budget_ms:
            cmd.append(f"--virtual-time-budget={budget_ms}")
        cmd.append(Path(html).resolve().as_uri())
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            if attempt == 0:
                continue
            raise
        finally:
            shutil.rmtree(profile, ignore_errors=True)
        assert png.is_file(), f"chromium wrote no screenshot (exit {proc.returncode}): {proc.stderr[-2000:]}"
        return np.asarray(Image.open(png).convert("RGB"))
    raise AssertionError("unreachable")


def assert_not_blank(img: np.ndarray, min_std: float = 10.0, min_fraction: float = 0.02) -> None:
    """The picture has contrast and at least ``min_fraction`` of its pixels differ from its commonest colour."""
    grey = img.astype(float).mean(axis=2)
    assert grey.std() > min_std, f"screenshot looks blank (grey std {grey.std():.2f})"
    flat = img.reshape(-1, 3)
    colours, counts = np.unique(flat, axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    differ = np.any(np.abs(flat.astype(int) - background) > 24, axis=1).mean()
    assert differ > min_fraction, f"only {differ:.2%} of the pixels differ from the background"
