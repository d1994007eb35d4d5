"""Baud-rate emulation: deliver bytes no faster than an 8N1 serial line would.

A pseudo-terminal moves bytes as fast as memory copies, which hides the real
bottleneck of a serial MAVLink link (a 280-byte frame takes 24 ms at
115200 baud). ``WirePacer`` keeps a schedule of when this side's transmit line
becomes free and a thread releases each chunk only once its last bit would
have left the wire. The caller of ``submit`` never waits for the line.
"""

from __future__ import annotations

import collections
import select
import threading
import time
from typing import Callable

from hil.links.tx_backlog import TxBacklog, WriteSome

BITS_PER_BYTE = 10
"""8N1: one start bit, eight data bits, one stop bit."""

DEFAULT_MAX_BACKLOG_S = 1.0
"""Seconds of queued line time beyond which new frames are dropped (a real
sender would have to stall; a HIL bench that far behind has already failed)."""

DEFAULT_CHUNK_S = 0.002
"""Release granularity in seconds: bytes arrive in ~2 ms bursts, like a UART
FIFO, not in one lump at the end of a long frame."""


def line_time_s(n_bytes: int, baud: int) -> float:
    """Seconds an 8N1 line at ``baud`` bits/s is busy sending ``n_bytes``."""
    return n_bytes * BITS_PER_BYTE / baud


class WirePacer:
    """Releases submitted frames to ``write_some`` on an 8N1 schedule at ``baud``.

    baud: bits per second.
    write_some: non-blocking writer (returns count, or raises BlockingIOError).
    fileno: descriptor to wait on for writability when ``write_some`` would block.
    max_backlog_s: seconds of scheduled-but-unsent line time allowed.
    """

    def __init__(
        self,
        baud: int,
        write_some: WriteSome,
        fileno: int,
        name: str,
        *,
        max_backlog_s: float = DEFAULT_MAX_BACKLOG_S,
        chunk_s: float = DEFAULT_CHUNK_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if baud <= 0:
            raise ValueError(f"baud must be > 0 bits/s, got {baud}")
        self._baud = baud
        self._write_some = write_some
        self._fileno = fileno
        self._max_backlog_s = max_backlog_s
        self._chunk_bytes = max(1, int(baud / BITS_PER_BYTE * chunk_s))
        self._clock = clock
        self._line_free_at = 0.0
        self._queue: collections.deque[tuple[float, bytes]] = collections.deque()
        self._cond = threading.Condition()
        self._closing = False
        self.error: BaseException | None = None
        """The OSError that stopped the writer thread, if any; the link re-raises it."""
        self._thread = threading.Thread(target=self._run, name=f"wire-time {name}", daemon=True)
        self._thread.start()

    @property
    def backlog_s(self) -> float:
        """Seconds until everything submitted so far has left the (emulated) wire."""
        return max(0.0, self._line_free_at - self._clock())

    def submit(self, frame: bytes) -> float | None:
        """Schedule ``frame``; return the line time it occupies (s), or None if dropped."""
        with self._cond:
            now = self._clock()
            start = max(now, self._line_free_at)
            if start - now > self._max_backlog_s:
                return None
            for begin in range(0, len(frame), self._chunk_bytes):
                end = min(len(frame), begin + self._chunk_bytes)
                # A chunk is released when its last byte has fully left the
                # wire, so the reader can never see a byte early.
                release_at = start + line_time_s(end, self._baud)
                self._queue.append((release_at, frame[begin:end]))
            busy = line_time_s(len(frame), self._baud)
            self._line_free_at = start + busy
            self._cond.notify()
            return busy

    def close(self) -> None:
        """Stop the writer thread; bytes still on the emulated wire are discarded."""
        with self._cond:
            self._closing = True
            self._queue.clear()
            self._cond.notify()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        try:
            while True:
                with self._cond:
                    while not self._queue and not self._closing:
                        self._cond.wait()
                    if self._closing:
                        return
                    release_at, chunk = self._queue[0]
                    delay = release_at - self._clock()
                    if delay > 0:
                        # Re-check after waking: close() may have cleared the queue.
                        self._cond.wait(timeout=delay)
                        continue
                    self._queue.popleft()
                self._write_fully(chunk)
        except OSError as exc:
            self.error = exc

    def _write_fully(self, chunk: bytes) -> None:
        view = memoryview(chunk)
        while view and not self._closing:
            try:
                n = self._write_some(view)
            except BlockingIOError:
                n = 0
            if n > 0:
                view = view[n:]
            else:
                # The reader is behind (kernel buffer full); wait briefly so
                # close() is still noticed.
                select.select([], [self._fileno], [], 0.05)


class LineTransmitter:
    """Transmit path of a serial-like line (serial port, pty master).

    With ``wire=True`` frames go through a WirePacer; otherwise straight to the
    kernel through a TxBacklog. Either way ``submit`` returns the line time
    the frame occupies at ``baud`` (0.0 if the baud is unknown), so
    utilisation can be reported for real UARTs as well as emulated ones.
    """

    def __init__(
        self, write_some: WriteSome, fileno: int, baud: int | None, *, wire: bool, name: str
    ) -> None:
        if wire and baud is None:
            raise ValueError("wire-time emulation needs a baud rate")
        self._write_some = write_some
        self._baud = baud
        self._pacer = WirePacer(baud, write_some, fileno, name) if wire and baud else None
        self._backlog = TxBacklog()

    @property
    def emulating(self) -> bool:
        return self._pacer is not None

    def submit(self, frame: bytes) -> float | None:
        """Queue ``frame``; return its line time in seconds, or None if it was dropped (backlog full).

        Raises the OSError that stopped the pacer thread, if any.
        """
        if self._pacer is not None:
            self.raise_pending_error()
            return self._pacer.submit(frame)
        if not self._backlog.submit(frame, self._write_some):
            return None
        return line_time_s(len(frame), self._baud) if self._baud else 0.0

    def flush(self) -> None:
        if self._pacer is None:
            self._backlog.flush(self._write_some)
        else:
            self.raise_pending_error()

    def raise_pending_error(self) -> None:
        if self._pacer is not None and self._pacer.error is not None:
            raise self._pacer.error

    def close(self) -> None:
        if self._pacer is not None:
            self._pacer.close()
        self._backlog.clear()
