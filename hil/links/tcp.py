"""MAVLink over TCP: ``tcpin`` (server, one client at a time) and ``tcp`` (client).

TCP is a byte stream, so ``receive()`` returns bytes as they arrive and frame
boundaries are the MAVLink parser's job. Both ends set TCP_NODELAY because a
HIL loop sends many small frames and Nagle's algorithm would batch them into
multi-millisecond delays.
"""

from __future__ import annotations

import errno
import logging
import select
import socket
import time

from hil.links.addresses import SockAddr, format_addr, listening_note, resolve
from hil.links.base import LinkBase, LinkError, check_frame, check_timeout
from hil.links.connection_string import DEFAULT_TCP_CONNECT_TIMEOUT_S, LinkSpec
from hil.links.tx_backlog import TxBacklog

log = logging.getLogger("hil.links")

RECV_CHUNK = 65536
# Cap one receive() so a fast sender cannot starve the caller's loop.
MAX_BYTES_PER_RECEIVE = 1 << 20

# A peer vanishing mid-write shows up as one of these; they mean "connection
# gone", not "bug", and are handled as a disconnect.
_DISCONNECT_ERRNOS = frozenset({errno.EPIPE, errno.ECONNRESET, errno.ECONNABORTED, errno.ETIMEDOUT})


def _recv_available(sock: socket.socket) -> tuple[bytes, bool]:
    """Read what is queued without blocking; return (data, peer_closed)."""
    chunks: list[bytes] = []
    total = 0
    while total < MAX_BYTES_PER_RECEIVE:
        try:
            data = sock.recv(RECV_CHUNK)
        except BlockingIOError:
            break
        except OSError as exc:
            if exc.errno in _DISCONNECT_ERRNOS:
                return b"".join(chunks), True
            raise
        if not data:
            return b"".join(chunks), True
        chunks.append(data)
        total += len(data)
    return b"".join(chunks), False


def _tune(sock: socket.socket) -> None:
    sock.setblocking(False)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class TcpServerLink(LinkBase):
    """``tcpin:HOST:PORT``: listen and serve one client at a time.

    Accepting is non-blocking and happens inside ``receive()``/``send()``.
    When the client disconnects the link goes back to waiting and the next
    client is accepted; a second client that connects meanwhile waits in the
    kernel's listen backlog until then. Frames sent with no client are
    dropped and counted in ``stats.dropped_no_peer``.

    ``fileno()`` is an epoll descriptor watching whichever socket matters
    right now (listening socket or client), so it stays the same across
    reconnects and can be registered with a selector once. Linux only.
    """

    def __init__(self, spec: LinkSpec, label: str = "") -> None:
        super().__init__()
        assert spec.host is not None and spec.port is not None
        self.spec = spec
        self._label = label
        family, sockaddr = resolve(spec.host, spec.port, socket.SOCK_STREAM, f"{label}{spec.text!r}")
        listener = socket.socket(family, socket.SOCK_STREAM)
        # A restarted plant must be able to rebind while the previous run's
        # connection sits in TIME_WAIT.
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind(sockaddr)
            listener.listen(1)
        except OSError as exc:
            listener.close()
            raise LinkError(
                f"{label}{spec.text!r}: cannot listen on TCP {format_addr(sockaddr)}: {exc}"
            ) from exc
        listener.setblocking(False)
        self._listener = listener
        self._local: SockAddr = listener.getsockname()
        self._poller = select.epoll()
        self._poller.register(listener.fileno(), select.EPOLLIN)
        self._client: socket.socket | None = None
        self._client_addr: SockAddr | None = None
        self._backlog = TxBacklog()
        self.listening_note, self.exposed_to_network = listening_note(f"{label}tcpin ", self._local)

    @property
    def local_address(self) -> tuple[str, int]:
        """(host, port) the server listens on; use it after binding port 0."""
        return self._local[0], self._local[1]

    @property
    def client_address(self) -> tuple[str, int] | None:
        return None if self._client_addr is None else (self._client_addr[0], self._client_addr[1])

    @property
    def description(self) -> str:
        if self._closed:
            state = "closed"
        elif self._client_addr is not None:
            state = f"client {format_addr(self._client_addr)}"
        else:
            state = "waiting for client"
        return f"{self._label}tcpin {format_addr(self._local)} ({state})"

    @property
    def peer_connected(self) -> bool:
        """True while a client is connected, as of the last send()/receive()."""
        return self._client is not None

    def fileno(self) -> int:
        self._check_open()
        return self._poller.fileno()

    def send(self, frame: bytes) -> None:
        frame = check_frame(frame, self.description)
        self._check_open()
        self._accept_pending()
        if self._client is None:
            self.stats.dropped_no_peer += 1
            return
        try:
            accepted = self._backlog.submit(frame, self._client.send)
        except OSError as exc:
            self._drop_client(f"send failed: {exc}")
            self.stats.dropped_no_peer += 1
            return
        if accepted:
            self._count_sent(frame)
        else:
            self.stats.dropped_overflow += 1

    def receive(self, timeout_s: float) -> bytes:
        timeout_s = check_timeout(timeout_s, self.description)
        self._check_open()
        deadline = time.monotonic() + timeout_s
        while True:
            self._accept_pending()
            if self._client is not None:
                data = self._service_client()
                if data:
                    return self._count_received(data)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return b""
            self._poller.poll(remaining)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._client is not None:
            self._client.close()
            self._client = None
        self._listener.close()
        self._poller.close()

    def _service_client(self) -> bytes:
        assert self._client is not None
        try:
            self._backlog.flush(self._client.send)
            data, peer_closed = _recv_available(self._client)
        except OSError as exc:
            self._drop_client(f"I/O error: {exc}")
            return b""
        if peer_closed:
            self._drop_client("client disconnected")
        return data

    def _accept_pending(self) -> None:
        if self._client is not None:
            return
        try:
            client, addr = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            # ECONNABORTED etc.: that client gave up before we accepted it.
            log.info("%s: accept failed: %s", self.description, exc)
            return
        _tune(client)
        self._client, self._client_addr = client, addr
        # Stop watching the listener while served, or a queued second client
        # would keep fileno() readable and spin the caller's select loop.
        self._poller.unregister(self._listener.fileno())
        self._poller.register(client.fileno(), select.EPOLLIN)
        log.info("%s: client connected", self.description)

    def _drop_client(self, reason: str) -> None:
        assert self._client is not None
        description = self.description
        self._poller.unregister(self._client.fileno())
        self._client.close()
        self._client, self._client_addr = None, None
        # Unsent bytes belonged to the old client's stream; a new client must
        # start at a frame boundary.
        self._backlog.clear()
        self._poller.register(self._listener.fileno(), select.EPOLLIN)
        log.info("%s: %s; waiting for the next client", description, reason)


class TcpClientLink(LinkBase):
    """``tcp:HOST:PORT[?timeout=S]``: connect once at open.

    Raises LinkError if the connect fails or, later, when the server goes
    away; reconnecting (opening a new link) is the caller's decision.
    """

    def __init__(self, spec: LinkSpec, label: str = "") -> None:
        super().__init__()
        assert spec.host is not None and spec.port is not None
        self.spec = spec
        self._label = label
        context = f"{label}{spec.text!r}"
        family, self._remote = resolve(spec.host, spec.port, socket.SOCK_STREAM, context)
        timeout_s = spec.connect_timeout_s or DEFAULT_TCP_CONNECT_TIMEOUT_S
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.settimeout(timeout_s)
        try:
            sock.connect(self._remote)
        except OSError as exc:
            sock.close()
            reason = "timed out" if isinstance(exc, TimeoutError) else str(exc)
            raise LinkError(
                f"{context}: cannot connect to TCP {format_addr(self._remote)} "
                f"within {timeout_s:g} s: {reason} (is a tcpin: server listening there?)"
            ) from exc
        _tune(sock)
        self._sock = sock
        self._local: SockAddr = sock.getsockname()
        self._connected = True
        self._backlog = TxBacklog()

    @property
    def description(self) -> str:
        state = " (closed)" if self._closed else ("" if self._connected else " (disconnected)")
        return (
            f"{self._label}tcp {format_addr(self._remote)} (from {format_addr(self._local)}){state}"
        )

    @property
    def local_address(self) -> tuple[str, int]:
        """(host, port) of this end of the connection."""
        return self._local[0], self._local[1]

    @property
    def peer_connected(self) -> bool:
        return self._connected and not self._closed

    def fileno(self) -> int:
        self._check_open()
        return self._sock.fileno()

    def send(self, frame: bytes) -> None:
        frame = check_frame(frame, self.description)
        self._check_connected()
        try:
            accepted = self._backlog.submit(frame, self._sock.send)
        except OSError as exc:
            self._connected = False
            raise LinkError(f"{self.description}: send failed: {exc}") from exc
        if accepted:
            self._count_sent(frame)
        else:
            self.stats.dropped_overflow += 1

    def receive(self, timeout_s: float) -> bytes:
        timeout_s = check_timeout(timeout_s, self.description)
        self._check_connected()
        ready, _, _ = select.select([self._sock], [], [], timeout_s)
        try:
            self._backlog.flush(self._sock.send)
            data, peer_closed = _recv_available(self._sock) if ready else (b"", False)
        except OSError as exc:
            self._connected = False
            raise LinkError(f"{self.description}: receive failed: {exc}") from exc
        if peer_closed:
            self._connected = False
            if not data:
                self._check_connected()
        return self._count_received(data)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._sock.close()

    def _check_connected(self) -> None:
        self._check_open()
        if not self._connected:
            raise LinkError(
                f"{self.description}: the server closed the connection; open a new link to reconnect"
            )
