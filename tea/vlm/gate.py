"""The request limiter: one window per server, shared by every role and thread that talks to it.

The window's limit is the **largest** ``max_concurrency`` of the roles using the server; each role's own one caps
its requests in flight (``RoleShare``), and a freed slot wakes one waiter of the next role (round robin) with room
under its cap. A push-back (HTTP 429 / 503) pauses every role for the delay and halves the window; every ``window``
successes widen it by one, up to the limit. docs/performance.md says why (largest, not the sum or the smallest).
"""

from __future__ import annotations

import threading
import time
import weakref


class RoleShare:
    """One role's part of a ``ServerGate``: its cap and what it has in flight (guarded by the gate's lock)."""

    def __init__(self, gate: "ServerGate", cap: int):
        self.gate, self.cap = gate, max(1, int(cap))
        self.in_flight = self.max_in_flight = self.waiting = 0
        self.cond = threading.Condition(gate._lock)


class ServerGate:
    """``acquire(share)`` blocks while the window is full, the role is at its cap or the pool is paused;
    ``release(share, ok)`` frees the slot; ``push_back(delay)`` pauses everyone and halves the window."""

    def __init__(self, limit: int):
        self.limit = self.window = max(1, int(limit))
        self.in_flight = self.max_in_flight = self.pushbacks = self._ok = self._next = 0
        self.paused_until = 0.0
        self._lock = threading.Lock()
        self._shares: list[weakref.ref] = []

    def share(self, cap: int) -> RoleShare:
        """A new role's share; the limit grows to the largest cap (the window too, unless a push-back narrowed it)."""
        s = RoleShare(self, cap)
        with self._lock:
            self._shares = [r for r in self._shares if r() is not None] + [weakref.ref(s)]
            if s.cap > self.limit:
                self.window = s.cap if self.window == self.limit else self.window
                self.limit = s.cap
        return s

    def acquire(self, share: RoleShare, stop: threading.Event | None = None) -> bool:
        """Take a slot for ``share``'s role; ``False`` (none taken) once ``stop`` is set (``wake()`` ends the wait)."""
        with self._lock:
            share.waiting += 1
            try:
                while not (stop is not None and stop.is_set()):
                    wait = self.paused_until - time.monotonic()
                    if wait > 0:
                        share.cond.wait(wait)
                    elif self.in_flight < self.window and share.in_flight < share.cap:
                        self.in_flight += 1
                        share.in_flight += 1
                        self.max_in_flight = max(self.max_in_flight, self.in_flight)
                        share.max_in_flight = max(share.max_in_flight, share.in_flight)
                        share.waiting -= 1
                        self._hand_on()  # a slot may still be free: pass the wake-up on
                        share.waiting += 1
                        return True
                    else:
                        share.cond.wait()
                return False
            finally:
                share.waiting -= 1

    def _hand_on(self) -> None:
        """Wake one waiter that can take a free slot now (lock held): one per slot, never the whole herd."""
        if self.in_flight >= self.window:
            return
        shares = [s for s in (r() for r in self._shares) if s is not None]
        for i in range(len(shares)):
            s = shares[(self._next + i) % len(shares)]
            if s.waiting and s.in_flight < s.cap:
                self._next = (self._next + i + 1) % len(shares)
                s.cond.notify()
                return

    def release(self, share: RoleShare, ok: bool = True) -> None:
        with self._lock:
            self.in_flight -= 1
            share.in_flight -= 1
            if ok and self.window < self.limit:
                self._ok += 1
                if self._ok >= self.window:
                    self.window, self._ok = self.window + 1, 0
            self._hand_on()

    def push_back(self, delay: float) -> None:
        with self._lock:
            self.pushbacks += 1
            self.paused_until = max(self.paused_until, time.monotonic() + max(0.0, delay))
            self.window, self._ok = max(1, self.window // 2), 0
            self._wake_all()

    def wake(self) -> None:
        """Wake every waiter (a cancelled backend's threads leave ``acquire``; the others wait on)."""
        with self._lock:
            self._wake_all()

    def _wake_all(self) -> None:
        for s in (r() for r in self._shares):
            if s is not None:
                s.cond.notify_all()

    def stats(self) -> dict[str, int]:
        with self._lock:
            return {"limit": self.limit, "window": self.window, "in_flight": self.in_flight,
                    "max_in_flight": self.max_in_flight, "pushbacks": self.pushbacks}


_GATES: dict[str, ServerGate] = {}
_GATES_LOCK = threading.Lock()


def server_gate(url: str) -> ServerGate:
    """The one gate of the server at ``url`` (every model it serves: one GPU, or one account's endpoint)."""
    with _GATES_LOCK:
        return _GATES.setdefault(url.rstrip("/"), ServerGate(1))  # its limit grows as roles join


def reset_gates() -> None:
    """Forget every gate (a fresh server on a reused port: tests, benchmarks)."""
    with _GATES_LOCK:
        _GATES.clear()
