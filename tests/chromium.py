"""Debian's chromium driven by Playwright, for the tests that look at pages in a real browser."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from waiting import BACKSTOP

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
WAIT_MS = BACKSTOP * 1000
"""Playwright's timeout for every wait, launch and navigation (milliseconds): a backstop for a
hang, not a pace the page must keep."""


@contextmanager
def launched_chromium() -> Iterator[Any]:
    """A headless chromium (``make test`` installs it), closed on leaving."""
    from playwright.sync_api import sync_playwright

    assert Path(CHROMIUM).exists(), "make test installs Debian's chromium"
    with sync_playwright() as p:
        launched = p.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"], timeout=WAIT_MS
        )
        try:
            yield launched
        finally:
            launched.close()
