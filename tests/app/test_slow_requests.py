"""Incomplete requests are bounded on a real uvicorn server built as ``mmlab serve`` builds it: a request that
trickles in gets 408 and its connection is closed, a silent connection is closed, and a crowd of slow senders
beyond the cap is shed oldest first while whole requests are answered."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from bench._harness import running_server

READ_TIMEOUT_S = 0.5
CAP = 8
HANG_S = 30.0
"""Longest a test waits for the server to close a connection: without the bounds it never would."""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, int]]:
    data: Path = tmp_path_factory.mktemp("slow")
    with running_server(data_dir=data, console=False, request_read_timeout=READ_TIMEOUT_S, max_reading=CAP) as (base, _):
        yield base, int(base.rsplit(":", 1)[1])


def _connect(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port))
    s.settimeout(HANG_S)
    return s


def _until_closed(s: socket.socket, trickle: bytes = b"") -> bytes:
    """Everything the server sends until it closes (sending one byte of ``trickle`` every 0.1 s meanwhile)."""
    got = b""
    s.settimeout(0.1 if trickle else HANG_S)
    end = time.monotonic() + HANG_S
    while time.monotonic() < end:
        try:
            chunk = s.recv(4096)
        except TimeoutError:
            if trickle:
                try:
                    s.send(trickle[:1])
                except OSError:
                    return got
                trickle = trickle[1:] or b"x"
            continue
        except ConnectionResetError:
            return got
        if not chunk:
            return got
        got += chunk
    raise AssertionError(f"the server kept the connection open {HANG_S:g} s")


HEADERS = b"POST /sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n"


def test_a_body_that_trickles_in_gets_408(server: tuple[str, int]) -> None:
    s = _connect(server[1])
    s.sendall(HEADERS)
    answer = _until_closed(s, trickle=b"{" + b" " * 999)
    assert answer.startswith(b"HTTP/1.1 408"), answer[:80]
    assert b"did not arrive whole" in answer


def test_headers_that_trickle_in_get_408(server: tuple[str, int]) -> None:
    s = _connect(server[1])
    answer = _until_closed(s, trickle=b"GET /health HTTP/1.1\r\nHost: x\r\n" + b"X-Pad: " + b"a" * 500)
    assert answer.startswith(b"HTTP/1.1 408"), answer[:80]


def test_a_silent_connection_is_closed(server: tuple[str, int]) -> None:
    s = _connect(server[1])
    assert _until_closed(s).startswith(b"HTTP/1.1 408")


def test_slow_senders_beyond_the_cap_are_shed_and_whole_requests_answered(server: tuple[str, int]) -> None:
    base, port = server
    crowd = [_connect(port) for _ in range(3 * CAP)]
    for s in crowd:
        s.sendall(HEADERS)  # every one now part-way through its body
    with httpx.Client(base_url=base, timeout=HANG_S) as http:
        for _ in range(5):
            assert http.get("/health").status_code == 200
    shed = 0
    for s in crowd[: 2 * CAP]:  # the oldest beyond the cap were closed as the others came
        s.settimeout(HANG_S)
        if s.recv(4096).startswith(b"HTTP/1.1 408"):
            shed += 1
    assert shed == 2 * CAP
    for s in crowd:
        s.close()


def test_whole_requests_on_a_kept_alive_connection_are_untouched(server: tuple[str, int]) -> None:
    base, _ = server
    with httpx.Client(base_url=base, timeout=HANG_S) as http:
        for _ in range(3):
            assert http.get("/health").status_code == 200
            time.sleep(READ_TIMEOUT_S * 1.5)  # idle between requests: the keep-alive timeout, not the read deadline
        r = http.post("/sessions")
        assert r.status_code == 201, r.text
        assert http.delete(f"/sessions/{r.json()['id']}", headers={"X-Session-Secret": r.json()["secret"]}).status_code == 200


def test_bodies_past_the_buffer_reach_the_app_as_they_come(server: tuple[str, int]) -> None:
    """A body larger than what is buffered before the app runs: a valid one is answered, one over the server's
    body limit gets its 413 (the app saw it before it was whole)."""
    base, _ = server
    with httpx.Client(base_url=base, timeout=HANG_S) as http:
        padded = b"{" + b" " * 200_000 + b"}"  # valid JSON, 200 kB
        r = http.post("/sessions", content=padded, headers={"Content-Type": "application/json"})
        assert r.status_code == 201, r.text
        http.delete(f"/sessions/{r.json()['id']}", headers={"X-Session-Secret": r.json()["secret"]})
        try:
            big = http.post("/sweeps", content=b"{" + b" " * 3_000_000 + b"}", headers={"Content-Type": "application/json"})
            assert big.status_code == 413, big.text
        except httpx.HTTPError:
            pass  # the server answered 413 and closed while the client was still sending
