"""Stop means stop: the first Ctrl-C (SIGINT) or SIGTERM asks the run to stop (no new requests or retries, in-flight
requests cancelled where the backend can, finished episodes kept, the summary marked interrupted); a second one
exits at once, without a traceback. The exit status is 128 + the signal: 130 for SIGINT, 143 for SIGTERM."""

from __future__ import annotations

import logging
import os
import signal
import threading
from typing import Callable

log = logging.getLogger("tea")
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """Installs the handlers while the run's episodes go (only from the main thread, where Python allows it)."""

    def __init__(self, stop: threading.Event, on_stop: Callable[[], None]):
        self.stop, self.on_stop = stop, on_stop
        self.signum: int | None = None
        self._saved: dict[int, object] = {}

    @property
    def exit_code(self) -> int:
        return 128 + int(self.signum or signal.SIGINT)

    def request(self, signum: int = signal.SIGINT, why: str | None = None) -> None:
        """Stop the run (a signal, or a KeyboardInterrupt raised in a worker)."""
        if self.signum is not None:
            return
        self.signum = signum
        self.stop.set()
        log.warning("%s: stopping: no new requests or retries, in-flight ones cancelled where the backend can; finished "
                    "episodes are kept (rerun the same command to resume; %s again exits at once)",
                    why or signal.Signals(signum).name,
                    "Ctrl-C" if signum == signal.SIGINT else "the signal")
        self.on_stop()

    def _handle(self, signum, frame) -> None:
        if self.signum is None:
            self.request(signum)
            return
        # the second signal: out now, no summary, no traceback (os._exit skips atexit joins of stuck threads)
        os.write(2, f"\ntea: {signal.Signals(signum).name} again: exiting now\n".encode())
        os._exit(128 + signum)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._saved[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._saved.items():
            signal.signal(s, old)
        self._saved.clear()
