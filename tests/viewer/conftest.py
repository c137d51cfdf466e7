"""Fixtures for the viewer's tests: a browser (Debian's chromium driven by Playwright), a
page opener and a folder for screenshots (helpers in ``viewer_helpers.py``).

Chromium is the system's (``/usr/bin/chromium``, installed by ``make test`` where missing;
``$BLOBMOCAP_CHROMIUM`` names another); Playwright's own browser downloads are never used.
Tests that need the browser skip when it or Playwright is missing, unless
``BLOBMOCAP_REQUIRE_BROWSER=1`` (then they fail).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest
from viewer_helpers import CHROMIUM_ARGS, VIEWPORT, chromium_path, wait_for


def _missing(reason: str) -> None:
    if os.environ.get("BLOBMOCAP_REQUIRE_BROWSER") == "1":
        pytest.fail(reason)
    pytest.skip(reason)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """One headless chromium per test module (Playwright's sync API). Not per session:
    while it runs, Playwright keeps an asyncio loop running in the main thread, where
    ``asyncio.run`` then fails, so it must end with the module that uses it."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright is not installed (pip install -e '.[test]')")
    path = chromium_path()
    if path is None:
        _missing("chromium not found (apt-get install -y chromium; `make test` does it)")
    # Playwright gives chromium a fresh profile folder of its own and removes it after.
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, headless=True, args=list(CHROMIUM_ARGS))
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture
def browser_page(browser: Any) -> Iterator[Callable[..., Any]]:
    """``browser_page(url, wait_live=True, timeout_s=20)``: a new page (960x640, its own
    context) at ``url``, waited on until the viewer says ``live``; closed after the test.
    The page's console errors are kept in ``page.console_errors``, the navigation's
    response in ``page.response``."""
    contexts = []

    def open_page(url: str, *, wait_live: bool = True, timeout_s: float = 20.0) -> Any:
        context = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
        contexts.append(context)
        page = context.new_page()
        page.console_errors = []
        page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
        page.on("pageerror", lambda e: page.console_errors.append(str(e)))
        page.response = page.goto(url, wait_until="load", timeout=timeout_s * 1000)
        if wait_live:
            wait_for(page, "window.blobmocap && window.blobmocap.state === 'live'", timeout_s)
        return page

    yield open_page
    for context in contexts:
        context.close()


@pytest.fixture
def artifacts_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where screenshots go: ``$BLOBMOCAP_ARTIFACTS`` when set, else a pytest tmp folder."""
    env = os.environ.get("BLOBMOCAP_ARTIFACTS")
    if env:
        path = Path(env)
        path.mkdir(parents=True, exist_ok=True)
        return path
    return tmp_path_factory.mktemp("viewer-screens")
