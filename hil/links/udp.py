"""MAVLink over UDP: ``udpin`` (bind, reply to the last peer) and ``udpout`` (send to a fixed address).

One ``send()`` is one datagram. ``receive()`` returns every datagram queued
right now, concatenated, so pymavlink's ``parse_buffer`` always sees whole
datagrams (MAVLink over UDP never splits a frame across datagrams).
"""

from __future__ import annotations

import logging
import select
import socket

from hil.links.addresses import SockAddr, format_addr, is_loopback, listening_note, resolve
from hil.links.base import LinkBase, LinkError, check_frame, check_timeout
from hil.links.connection_string import LinkSpec

log = logging.getLogger("hil.links")

MAX_DATAGRAM = 65535
# Cap one receive() so a flood cannot starve the caller's loop; the rest
# stays queued in the kernel for the next call.
MAX_BYTES_PER_RECEIVE = 1 << 20


class _UdpLink(LinkBase):
    def __init__(self, spec: LinkSpec, label: str) -> None:
        super().__init__()
        self.spec = spec
        self._label = label
        self._stash: tuple[bytes, SockAddr] | None = None  # a datagram from the next sender
        self._sock: socket.socket | None = None
        # Cached at bind time: getsockname() fails once the socket is closed,
        # and description must still work then (it goes into error messages).
        self._local: SockAddr = ("?", 0)

    @property
    def local_address(self) -> tuple[str, int]:
        """(host, port) this socket is bound to; use it after binding port 0."""
        return self._local[0], self._local[1]

    def fileno(self) -> int:
        return self._socket().fileno()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._sock is not None:
            self._sock.close()

    def _socket(self) -> socket.socket:
        if self._closed or self._sock is None:
            raise LinkError(f"{self.description}: link is closed")
        return self._sock

    def _bind(self, family: int, sockaddr: SockAddr) -> socket.socket:
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind(sockaddr)
        except OSError as exc:
            sock.close()
            raise LinkError(
                f"{self._label}{self.spec.text!r}: cannot bind UDP {format_addr(sockaddr)}: {exc}"
            ) from exc
        sock.setblocking(False)
        self._local = sock.getsockname()
        return sock

    def _sendto(self, frame: bytes, addr: SockAddr) -> None:
        try:
            self._socket().sendto(frame, addr)
        except BlockingIOError:
            self.stats.dropped_overflow += 1
            return
        except OSError as exc:
            raise LinkError(f"{self.description}: sendto {format_addr(addr)} failed: {exc}") from exc
        self._count_sent(frame)

    def _receive_datagrams(self, timeout_s: float) -> tuple[bytes, SockAddr | None]:
        """Wait up to ``timeout_s``; return (all queued datagrams, sender of the last one)."""
        timeout_s = check_timeout(timeout_s, self.description)
        sock = self._socket()
        ready = self._stash is not None or select.select([sock], [], [], timeout_s)[0]
        if not ready:
            return b"", None
        chunks: list[bytes] = []
        total = 0
        last_sender: SockAddr | None = None
        if self._stash is not None:
            (data, last_sender), self._stash = self._stash, None
            chunks.append(data)
            total += len(data)
        while total < MAX_BYTES_PER_RECEIVE:
            try:
                data, sender = sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except ConnectionRefusedError:
                # An ICMP "port unreachable" for an earlier sendto: the peer
                # is not up yet. Not an error for a link that simply waits.
                continue
            except OSError as exc:
                raise LinkError(f"{self.description}: recvfrom failed: {exc}") from exc
            if last_sender is not None and sender != last_sender:
                # One chunk, one sender: whoever the endpoint finds valid frames from is known.
                self._stash = (data, sender)
                break
            chunks.append(data)
            total += len(data)
            last_sender = sender
        return self._count_received(b"".join(chunks)), last_sender


class UdpInLink(_UdpLink):
    """``udpin:HOST:PORT``: bind HOST:PORT and reply to whichever peer spoke last.

    Until a peer has spoken there is nobody to reply to, so ``send()`` drops
    the frame and counts it in ``stats.dropped_no_peer``.
    """

    def __init__(self, spec: LinkSpec, label: str = "") -> None:
        super().__init__(spec, label)
        assert spec.host is not None and spec.port is not None
        family, sockaddr = resolve(spec.host, spec.port, socket.SOCK_DGRAM, f"{label}{spec.text!r}")
        self._sock = self._bind(family, sockaddr)
        self._peer: SockAddr | None = None
        self._candidate: SockAddr | None = None
        # pymavlink's udpin follows whoever sent the last datagram, so any packet from
        # anywhere redirects the replies. With confirmation required, only a sender whose
        # chunk held frames the endpoint accepted (right system id, valid CRC, and a good
        # signature when signing is on) becomes the peer: see confirm_peer().
        self.peer_requires_confirmation = False
        self.listening_note, self.exposed_to_network = listening_note(f"{label}udpin ", self._local)

    @property
    def description(self) -> str:
        where = format_addr(self._local)
        peer = f"peer {format_addr(self._peer)}" if self._peer else "no peer yet"
        closed = ", closed" if self._closed else ""
        return f"{self._label}udpin {where} ({peer}{closed})"

    @property
    def peer_connected(self) -> bool:
        return self._peer is not None

    @property
    def peer_address(self) -> tuple[str, int] | None:
        """(host, port) replies currently go to, or None before any peer spoke."""
        return None if self._peer is None else (self._peer[0], self._peer[1])

    def send(self, frame: bytes) -> None:
        frame = check_frame(frame, self.description)
        self._socket()
        if self._peer is None:
            self.stats.dropped_no_peer += 1
            return
        self._sendto(frame, self._peer)

    def confirm_peer(self) -> None:
        """The last chunk received held valid frames: its sender becomes the peer."""
        if self._candidate is not None and self._candidate != self._peer:
            self._switch_peer(self._candidate)

    def receive(self, timeout_s: float) -> bytes:
        data, sender = self._receive_datagrams(timeout_s)
        if self.peer_requires_confirmation:
            if sender is not None:      # an empty poll says nothing about who is talking
                self._candidate = sender
        elif sender is not None and sender != self._peer:
            self._switch_peer(sender)
        return data

    def _switch_peer(self, sender: SockAddr) -> None:
        if self._peer is not None:
            log.info("%s: peer changed from %s to %s", self._label + "udpin",
                     format_addr(self._peer), format_addr(sender))
        self._peer = sender


class UdpOutLink(_UdpLink):
    """``udpout:HOST:PORT[?bind=HOST:PORT]``: send every frame to HOST:PORT.

    Replies are read from the same socket. Without ``bind=`` it binds an
    ephemeral port on loopback when the target is loopback (so nothing on the
    network can inject frames), otherwise on all interfaces, which is needed
    to route to a remote target and is reported in ``listening_note``.
    """

    def __init__(self, spec: LinkSpec, label: str = "") -> None:
        super().__init__(spec, label)
        assert spec.host is not None and spec.port is not None
        context = f"{label}{spec.text!r}"
        family, self._target = resolve(spec.host, spec.port, socket.SOCK_DGRAM, context)
        if spec.bind_host is not None:
            assert spec.bind_port is not None
            bind_family, bind_addr = resolve(spec.bind_host, spec.bind_port, socket.SOCK_DGRAM, context)
            if bind_family != family:
                raise LinkError(
                    f"{context}: bind address {spec.bind_host!r} and target {spec.host!r} "
                    "are different address families (expected both IPv4 or both IPv6)"
                )
            self._sock = self._bind(family, bind_addr)
            self.listening_note, self.exposed_to_network = listening_note(
                f"{label}udpout replies: ", self._local
            )
        elif is_loopback(self._target[0]):
            loopback = "::1" if family == socket.AF_INET6 else "127.0.0.1"
            self._sock = self._bind(family, (loopback, 0))
        else:
            wildcard = "::" if family == socket.AF_INET6 else "0.0.0.0"
            self._sock = self._bind(family, (wildcard, 0))
            where = format_addr(self._local)
            # Informational, not a warning: an ephemeral client port is
            # inherent in talking to a remote peer, not a service at a known port.
            self.listening_note = (
                f"{label}udpout to {format_addr(self._target)}: replies accepted on {where} "
                "(ephemeral port, reachable from the network)"
            )
            self.exposed_to_network = True
            log.info("%s", self.listening_note)
        self._heard_from_peer = False

    @property
    def description(self) -> str:
        source = f" (from {format_addr(self._local)})"
        closed = " (closed)" if self._closed else ""
        return f"{self._label}udpout {format_addr(self._target)}{source}{closed}"

    @property
    def peer_connected(self) -> bool:
        """True once any datagram has arrived on this socket."""
        return self._heard_from_peer

    def send(self, frame: bytes) -> None:
        frame = check_frame(frame, self.description)
        self._sendto(frame, self._target)

    def receive(self, timeout_s: float) -> bytes:
        data, sender = self._receive_datagrams(timeout_s)
        if sender is not None:
            self._heard_from_peer = True
        return data
