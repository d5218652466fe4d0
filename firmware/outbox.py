"""Work that must never run inside the period: printing, files, the black box.

An ``Outbox`` is a bounded queue served by its own thread. The loop only puts
a job in (never blocking: when the queue is full the job is dropped and
counted); the thread runs it. A job that fails (an I/O error: a full disk, a
removed directory; or any other error) turns the outbox off with one line on stderr, and the
loop never notices: the crane keeps working without that function.
"""
from __future__ import annotations

import queue
import sys
import threading
from collections.abc import Callable


class Outbox:
    def __init__(self, name: str, maxsize: int = 4096, on_error: Callable[[str], None] | None = None):
        self.name = name
        self._queue: queue.Queue = queue.Queue(maxsize)
        self.dropped = 0
        self.failed: str | None = None  # why it turned off
        self._on_error = on_error or (lambda text: print(text, file=sys.stderr, flush=True))
        self._closers: list[Callable[[], None]] = []
        self._thread = threading.Thread(target=self._serve, name=f"outbox-{name}", daemon=True)
        self._thread.start()

    @property
    def enabled(self) -> bool:
        return self.failed is None

    def put(self, job: Callable, *args) -> bool:
        """Queue ``job(*args)``; False when it was dropped (full, or turned off). Never blocks."""
        if self.failed is not None:
            return False
        try:
            self._queue.put_nowait((job, args))
            return True
        except queue.Full:
            self.dropped += 1
            return False

    def on_close(self, closer: Callable[[], None]) -> None:
        """Run ``closer`` on the thread after the last job (close a file)."""
        self._closers.append(closer)

    def _serve(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                break
            if self.failed is not None:
                continue
            job, args = item
            try:
                job(*args)
            except Exception as exc:  # anything: the function turns off, the thread and the loop go on
                self._fail(exc)
        for closer in self._closers:
            try:
                closer()
            except Exception as exc:
                if self.failed is None:
                    self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        self.failed = f"{type(exc).__name__}: {getattr(exc, 'strerror', None) or exc}"
        self._on_error(f"crane-firmware: {self.name}: {self.failed}; turned off, the crane keeps working")

    def close(self, timeout_s: float = 5.0) -> None:
        """Finish what is queued (for at most ``timeout_s``), then stop the thread."""
        try:
            self._queue.put(None, timeout=timeout_s)
        except queue.Full:
            pass
        self._thread.join(timeout_s)
