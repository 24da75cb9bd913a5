"""Headless Chromium for the viewer: screenshots for the docs and the browser test.

Uses the system's Chromium (Debian's ``chromium`` package) through Playwright's sync API with
``executable_path``; Playwright's own browser download is never used. ``WARPHOP_CHROMIUM``
names another executable.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time

__all__ = ["CHROMIUM_ARGS", "find_chromium", "open_page", "wait_for_viewer", "dismiss_notifications", "scene_box", "screenshot"]

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
"""Headless, no sandbox (CI runs as root), software WebGL, and no calls home."""


def find_chromium() -> str | None:
    """Path of a Chromium executable, or None."""
    env = os.environ.get("WARPHOP_CHROMIUM")
    if env:
        return env if os.path.isfile(env) else None
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return "/usr/bin/chromium" if os.path.isfile("/usr/bin/chromium") else None


@contextlib.contextmanager
def open_page(url: str, size: tuple[int, int] = (1400, 850), executable: str | None = None):
    """Yield a Playwright page showing ``url`` in headless Chromium.

    Raises:
        RuntimeError: no Chromium found (install Debian's ``chromium`` package).
    """
    from playwright.sync_api import sync_playwright

    exe = executable or find_chromium()
    if not exe:
        raise RuntimeError("no Chromium executable found (apt-get install chromium, or set WARPHOP_CHROMIUM)")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            # software WebGL on a busy shared machine can take seconds per frame: be patient
            page.set_default_timeout(60000)
            page.goto(url)
            yield page
        finally:
            browser.close()


def wait_for_viewer(page, timeout_s: float = 60.0) -> None:
    """Wait until the 3D canvas exists and the GUI shows the simulation status."""
    page.wait_for_selector("canvas", timeout=timeout_s * 1000)
    page.get_by_text("t =").first.wait_for(timeout=timeout_s * 1000)


def dismiss_notifications(page, wait_s: float = 3.0) -> None:
    """Close client-side notices (e.g. viser's 'software WebGL' warning) that cover the scene.

    The warning appears once the client has probed WebGL, so wait up to ``wait_s`` for one.
    """
    buttons = page.locator(".mantine-Notification-closeButton")
    with contextlib.suppress(Exception):
        buttons.first.wait_for(timeout=wait_s * 1000)
    # hiding them by style also catches one that the slow software-rendered page shows later
    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")


def scene_box(page) -> dict:
    """Bounding box (x, y, width, height in CSS pixels) of the 3D canvas: the largest canvas on
    the page (the plots are canvases too, and docked panels shrink the 3D one)."""
    boxes = [b for b in (c.bounding_box() for c in page.locator("canvas").all()) if b]
    return max(boxes, key=lambda b: b["width"] * b["height"])


def screenshot(url: str, out: str, warmup_s: float = 5.0, size: tuple[int, int] = (1400, 850)) -> str:
    """Open ``url``, let the scene run ``warmup_s`` seconds, write a PNG to ``out``; returns ``out``."""
    with open_page(url, size) as page:
        wait_for_viewer(page)
        time.sleep(warmup_s)
        dismiss_notifications(page)
        time.sleep(0.5)
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        page.screenshot(path=out)
    return out
