"""Whom a request comes from: the peer's address, or the address a trusted proxy forwarded.

Per-client caps (sessions, jobs) count clients by address. Any client can send ``X-Forwarded-For``,
``Forwarded`` or ``X-Real-IP``, so those headers are read only when the connection itself comes from
a proxy the deployment names (``MMLAB_TRUSTED_PROXIES``, empty by default): otherwise a client could
pose as many by rotating them. Behind a trusted proxy the client is the right-most forwarded address
that is not itself a trusted proxy (the left-most entries are whatever the client wrote).
"""

from __future__ import annotations

import ipaddress
from functools import lru_cache

from starlette.requests import Request

Network = ipaddress.IPv4Network | ipaddress.IPv6Network


def parse_networks(text: str) -> tuple[Network, ...]:
    """Comma-separated addresses or networks (``10.0.0.1, 10.1.0.0/16, ::1``); ``ValueError`` naming a bad one."""
    out = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        try:
            out.append(ipaddress.ip_network(part, strict=False))
        except ValueError:
            raise ValueError(f"not an IP address or network: {part!r}") from None
    return tuple(out)


@lru_cache(maxsize=16)
def _networks(text: str) -> tuple[Network, ...]:
    return parse_networks(text)


def _address(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    text = text.strip().strip('"')
    if text.startswith("["):  # Forwarded: for="[2001:db8::1]:4711"
        text = text[1:].split("]", 1)[0]
    elif text.count(":") == 1:  # an IPv4 address with its port
        text = text.split(":", 1)[0]
    try:
        return ipaddress.ip_address(text)
    except ValueError:
        return None


def _trusted(address: str | None, networks: tuple[Network, ...]) -> bool:
    ip = None if address is None else _address(address)
    return ip is not None and any(ip in net for net in networks)


def _forwarded_chain(request: Request) -> list[str]:
    """The addresses the proxies recorded, first hop first (``Forwarded`` before ``X-Forwarded-For``,
    then ``X-Real-IP``)."""
    forwarded = request.headers.get("forwarded")
    if forwarded:
        chain = []
        for element in forwarded.split(","):
            for pair in element.split(";"):
                key, _, value = pair.partition("=")
                if key.strip().lower() == "for":
                    chain.append(value.strip())
        if chain:
            return chain
    xff = request.headers.get("x-forwarded-for")
    if xff:
        return [p.strip() for p in xff.split(",") if p.strip()]
    real = request.headers.get("x-real-ip")
    return [real.strip()] if real and real.strip() else []


def client_address(request: Request, trusted_proxies: str = "") -> str:
    """The client's address: the connection's peer, unless that peer is one of ``trusted_proxies``
    (comma-separated addresses/networks), in which case the nearest forwarded address that is not a
    trusted proxy. ``"unknown"`` when there is no peer."""
    peer = request.client.host if request.client is not None else None
    networks = _networks(trusted_proxies) if trusted_proxies else ()
    if peer is None or not networks or not _trusted(peer, networks):
        return peer or "unknown"
    candidate = peer
    for hop in reversed(_forwarded_chain(request)):
        ip = _address(hop)
        if ip is None:
            break  # an obfuscated or garbled entry: stop at the last address we can vouch for
        candidate = str(ip)
        if not any(ip in net for net in networks):
            break
    return candidate

