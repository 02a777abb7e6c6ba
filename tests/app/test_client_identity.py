"""A client cannot pose as many: forwarded-address headers count only from a proxy the deployment trusts.

The caps are checked on a real uvicorn server built as ``mmlab serve`` builds it (:func:`app.server.uvicorn_config`):
uvicorn's own default trusts ``X-Forwarded-For`` from 127.0.0.1, which let one local client open every student slot.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from starlette.requests import Request

from app.api.client_address import client_address, parse_networks
from app.server import create_app
from app.settings import Settings
from bench._harness import TOKEN, running_server

PER_CLIENT = 3
ROTATING: dict[str, Any] = {
    "X-Forwarded-For": lambda i: f"10.0.0.{i}",
    "Forwarded": lambda i: f"for=10.0.1.{i};proto=http",
    "X-Real-IP": lambda i: f"10.0.2.{i}",
}


def served(tmp_path: Path, **settings: Any) -> Any:
    """A real uvicorn server (base URL), built as ``mmlab serve`` builds it."""
    return running_server(data_dir=tmp_path, console=False, max_sessions=12, max_sessions_per_client=PER_CLIENT, **settings)


def _open_rotating(base: str, header: str, n: int) -> tuple[list[int], list[tuple[str, str]]]:
    """POST /sessions ``n`` times, each claiming another address in ``header``; (statuses, opened (id, secret))."""
    codes, opened = [], []
    with httpx.Client(base_url=base, timeout=30) as http:
        for i in range(n):
            r = http.post("/sessions", headers={header: ROTATING[header](i + 1)})
            codes.append(r.status_code)
            if r.status_code == 201:
                opened.append((r.json()["id"], r.json()["secret"]))
    return codes, opened


def _close(base: str, opened: list[tuple[str, str]]) -> None:
    for sid, secret in opened:
        assert httpx.delete(f"{base}/sessions/{sid}", headers={"X-Session-Secret": secret}).status_code == 200


def test_rotated_forwarding_headers_do_not_lift_the_per_client_cap(tmp_path: Path) -> None:
    with served(tmp_path) as (base, _):
        for header in ROTATING:
            codes, opened = _open_rotating(base, header, PER_CLIENT + 2)
            assert codes == [201] * PER_CLIENT + [503] * 2, (header, codes)
            detail = httpx.post(f"{base}/sessions", headers={header: ROTATING[header](99)}).json()["detail"]
            assert "client" in detail, detail
            _close(base, opened)


def test_a_named_trusted_proxy_may_name_its_clients(tmp_path: Path) -> None:
    """The same requests through a proxy the deployment trusts: each forwarded address is a client of its own."""
    with served(tmp_path, trusted_proxies="127.0.0.1") as (base, _):
        for header in ROTATING:
            codes, opened = _open_rotating(base, header, PER_CLIENT + 2)
            assert codes == [201] * (PER_CLIENT + 2), (header, codes)
            _close(base, opened)


def _request(peer: str, headers: dict[str, str]) -> Request:
    raw = [(k.lower().encode(), v.encode()) for k, v in headers.items()]
    return Request({"type": "http", "method": "GET", "path": "/", "headers": raw, "client": (peer, 5000)})


@pytest.mark.parametrize(("peer", "headers", "trusted", "expected"), [
    ("127.0.0.1", {"X-Forwarded-For": "10.9.9.9"}, "", "127.0.0.1"),  # nothing trusted: the peer
    ("10.5.5.5", {"X-Forwarded-For": "10.9.9.9"}, "127.0.0.1", "10.5.5.5"),  # a client that is not the proxy
    ("127.0.0.1", {"X-Forwarded-For": "10.9.9.9"}, "127.0.0.1", "10.9.9.9"),
    # what the client wrote comes first; the proxy appends the address it saw: that one counts
    ("127.0.0.1", {"X-Forwarded-For": "1.2.3.4, 10.9.9.9"}, "127.0.0.1", "10.9.9.9"),
    ("127.0.0.1", {"X-Forwarded-For": "1.2.3.4, 10.9.9.9, 10.0.0.2"}, "127.0.0.1, 10.0.0.0/24", "10.9.9.9"),
    ("127.0.0.1", {"Forwarded": 'for="[2001:db8::7]:4711";proto=https'}, "127.0.0.1", "2001:db8::7"),
    ("127.0.0.1", {"Forwarded": "for=10.9.9.9:1234"}, "127.0.0.0/8", "10.9.9.9"),
    ("127.0.0.1", {"X-Real-IP": "10.9.9.9"}, "127.0.0.1", "10.9.9.9"),
    ("127.0.0.1", {"X-Forwarded-For": "garbage"}, "127.0.0.1", "127.0.0.1"),
])
def test_the_client_address(peer: str, headers: dict[str, str], trusted: str, expected: str) -> None:
    assert client_address(_request(peer, headers), trusted) == expected


def test_trusted_proxies_setting_is_off_by_default_and_checked() -> None:
    assert Settings().trusted_proxies == ""
    assert [str(n) for n in parse_networks("127.0.0.1, 10.1.0.0/16")] == ["127.0.0.1/32", "10.1.0.0/16"]
    with pytest.raises(ValueError, match=r"MMLAB_TRUSTED_PROXIES.*'nginx'"):
        Settings.from_env(trusted_proxies="nginx")


def test_the_job_cap_counts_the_peer_not_its_headers(tmp_path: Path) -> None:
    """Headless jobs: one peer with rotated ``X-Forwarded-For`` still has one client's share of the queue."""
    long_run = {"name": "long", "model": "arm", "timing": {"duration": 600.0}}
    options = Settings(data_dir=tmp_path, viser_port=0, instructor_token=TOKEN, console=False, max_jobs_per_client=1)
    with TestClient(create_app(options), client=("127.0.0.1", 5000)) as client:
        first = client.post("/scenarios/run", json=long_run, params={"background": True},
                            headers={"X-Forwarded-For": "10.0.0.1"})
        assert first.status_code == 202, first.text
        second = client.post("/scenarios/run", json=long_run, params={"background": True},
                             headers={"X-Forwarded-For": "10.0.0.2"})
        assert second.status_code == 503, second.text
        assert client.delete(f"/jobs/{first.json()['job_id']}", headers={"Authorization": f"Bearer {TOKEN}"}).status_code in (200, 202)
