"""Resolve HOST:PORT for sockets and say, loudly when it matters, who can reach a bound socket."""

from __future__ import annotations

import ipaddress
import logging
import socket

from hil.links.base import LinkError

log = logging.getLogger("hil.links")

SockAddr = tuple  # (host, port) for IPv4, (host, port, flowinfo, scope_id) for IPv6


def resolve(host: str, port: int, socktype: int, context: str) -> tuple[int, SockAddr]:
    """Return (address family, sockaddr) for ``host:port``; LinkError naming ``context`` if unknown."""
    try:
        infos = socket.getaddrinfo(host, port, 0, socktype)
    except socket.gaierror as exc:
        raise LinkError(f"{context}: cannot resolve host {host!r}: {exc}") from exc
    # Prefer IPv4 when a name resolves to both, so "localhost" means 127.0.0.1
    # on both ends and the two processes agree on one family.
    infos.sort(key=lambda info: info[0] != socket.AF_INET)
    family, _, _, _, sockaddr = infos[0]
    return family, sockaddr


def is_loopback(host: str) -> bool:
    """True if ``host`` (a numeric address) only accepts traffic from this machine."""
    try:
        return ipaddress.ip_address(host.split("%", 1)[0]).is_loopback
    except ValueError:
        return False


def format_addr(sockaddr: SockAddr) -> str:
    """"127.0.0.1:14560" or "[::1]:14560"."""
    host, port = sockaddr[0], sockaddr[1]
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def listening_note(label: str, sockaddr: SockAddr) -> tuple[str, bool]:
    """Return (note for the CLI's first line, exposed_to_network) for a socket bound at ``sockaddr``.

    Non-loopback binds are also logged at WARNING here, at bind time, so every
    way of opening a link warns, not only ``open_link``.
    """
    where = format_addr(sockaddr)
    if is_loopback(sockaddr[0]):
        return f"{label}listening on {where} (loopback only)", False
    note = f"{label}LISTENING on {where} — reachable from the network"
    log.warning("%s", note)
    return note, True
