"""/docs in headless Chromium: Swagger UI renders the API's operations from the bundled files, asks no other
host for anything (no outside validator, no CDN), and shows no error about the document's version."""

from __future__ import annotations

from typing import Any
from urllib.parse import urlparse

import pytest

from tests.e2e.test_browser import ARGS, CHROMIUM, _playwright, class_server  # noqa: F401 (a fixture)

pytestmark = pytest.mark.slow


def test_docs_render_the_operations_offline(class_server: tuple[str, Any]) -> None:  # noqa: F811
    base, _app = class_server
    asked: list[str] = []
    with _playwright()() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.on("request", lambda request: asked.append(request.url))
            page.goto(f"{base}/docs", wait_until="domcontentloaded")
            page.wait_for_selector(".opblock-summary-path", timeout=60_000)
            text = page.inner_text("body")
            assert "Unable to render" not in text and "valid version field" not in text, text[:500]
            paths = page.locator(".opblock-summary-path").all_inner_texts()
            assert "/sessions/{session_id}/labs/{name}/steps/{index}/check" in [p.replace("\u200b", "") for p in paths]
            assert "/class/freeze" in [p.replace("\u200b", "") for p in paths]
            assert page.locator(".opblock").count() >= 40  # every operation listed, not a few
            assert "OAS 3.1" in text  # the version badge of the document it read
            assert page.locator(".errors-wrapper").count() == 0
            assert page.locator("img[src*='validator']").count() == 0  # no outside validator badge
        finally:
            browser.close()
    hosts = {urlparse(u).netloc for u in asked if u.startswith("http")}
    assert hosts == {urlparse(base).netloc}, hosts
