"""The server's pages work on an offline lab network and name the server they were served from."""

from __future__ import annotations

import re
from pathlib import Path

from fastapi.testclient import TestClient

from app.server import create_app
from app.settings import Settings


def _client(tmp_path: Path, base_url: str = "http://testserver") -> TestClient:
    return TestClient(create_app(Settings(data_dir=tmp_path, console=False)), base_url=base_url)


def test_docs_load_every_asset_from_this_server(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        page = client.get("/docs")
        assert page.status_code == 200
        urls = re.findall(r"""(?:src|href)=["']([^"']+)["']""", page.text) + re.findall(r"url: *'([^']+)'", page.text)
        assert urls and not [u for u in urls if u.startswith(("http:", "https:", "//"))], urls
        for url in urls:
            assert client.get(url).status_code == 200, url
        assert '"validatorUrl": null' in page.text  # no badge fetched from an outside validator
        assert client.get("/docs-assets/swagger-ui-bundle.js").headers["content-type"].startswith(
            ("application/javascript", "text/javascript"))


def test_landing_page_examples_use_the_servers_own_address(tmp_path: Path) -> None:
    with _client(tmp_path, "http://127.0.0.1:8765") as client:
        text = client.get("/").text
        assert "localhost:8000" not in text and "curl -s -X POST http://127.0.0.1:8765/scenarios/run" in text
        assert 'href="/class/view"' in text and "Class view" in client.get("/class/view").text
    assert "pre-wrap" in (Path(__file__).resolve().parents[2] / "frontend_assets" / "style.css").read_text()


def test_serve_prints_where_the_class_view_is(tmp_path: Path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    import uvicorn

    import app.cli as cli
    from app.cli import serve_command

    monkeypatch.setattr(serve_command, "_compile_simulator", lambda: None)
    class NoServer:  # start-up output only: `serve` builds uvicorn.Server(config) and runs nothing
        def __init__(self, config: object) -> None:
            self.config = config

        def run(self) -> None:
            pass

    monkeypatch.setattr(uvicorn, "Server", NoServer)
    assert cli.main(["serve", "--data", str(tmp_path), "--port", "8765"]) == 0
    assert "http://127.0.0.1:8765/class/view" in capsys.readouterr().out
