"""Test helpers: headless Chromium for the viewer's browser tests and screenshots (Playwright,
Debian's browser), and waiting for a condition.

Nothing is downloaded: Playwright drives the system's Chromium (`apt-get install chromium`). Not
shipped with the package: the tests import it as `tests.browser` (pytest's `pythonpath = ["."]`),
tools/screenshots.py the same way, run from the repository's root (`python -m tools.screenshots`).
"""

from __future__ import annotations

import os
import shutil
import time
from contextlib import contextmanager

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    # several pages at once (a presenter and a watcher): none may be throttled as a background tab
    "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
]
CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/lib/chromium/chromium")


def find_chromium() -> str | None:
    for path in (os.environ.get("FLOWSIM_CHROMIUM"), *CANDIDATES, shutil.which("chromium")):
        if path and os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    return None


def missing_browser() -> str | None:
    """Why the browser tests cannot run here, or None when they can."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the Python package playwright is not installed (pip install playwright)"
    if find_chromium() is None:
        return "no Chromium found (apt-get install chromium, or set FLOWSIM_CHROMIUM)"
    return None


@contextmanager
def chromium(viewport=(960, 600)):
    """(browser, new_page) with the system's Chromium; new_page(url) opens a page on the viewer."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=find_chromium(), args=CHROMIUM_ARGS)
        try:
            def new_page(url: str | None = None):
                page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
                if url is not None:
                    page.goto(url)
                return page

            yield browser, new_page
        finally:
            browser.close()


def wait_until(predicate, timeout: float = 30.0, what: str = "condition") -> None:
    """Poll `predicate` until it holds; AssertionError naming `what` after `timeout` seconds."""
    deadline = time.time() + timeout
    while not predicate():
        if time.time() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


def wait_for_clients(server, n: int, timeout: float = 30.0) -> None:
    """Until `n` browsers are connected to the viser server."""
    wait_until(lambda: len(server.get_clients()) >= n, timeout, f"{n} browsers to connect")


def slider(page, label: str):
    """The thumb of the slider whose label is `label` (viser lays a label beside each slider)."""
    return page.locator(
        f"xpath=//*[normalize-space(text())='{label}']/ancestor::*[.//*[@role='slider']][1]//*[@role='slider']"
    ).first


def text_field(page, label: str):
    """The text input labelled `label` (viser's labels point at the element, not the input)."""
    text = "input[not(@type) or @type='text']"
    return page.locator(f"xpath=//label[normalize-space(.)='{label}']/ancestor::*[.//{text}][1]//{text}").first


def canvas_variance(png: bytes) -> float:
    """Pixel variance of a PNG screenshot: near 0 for a blank page."""
    import io

    import imageio.v3 as iio
    import numpy as np

    img = iio.imread(io.BytesIO(png))
    return float(np.asarray(img[..., :3], dtype=np.float64).var())
