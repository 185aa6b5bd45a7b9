"""Dynamic batching: many threads submit single items, one worker thread runs them in batches (local model calls,
``tea.vlm.scheduler``; the SAM 2 image encoder, ``tea.segment.sam2``).

Each caller (an episode's thread) submits one item and blocks on a future. A batch holds items of one group only
(``key``: e.g. generation settings, since one ``generate`` call takes one config); an exception of a batch goes to
every caller of that batch and to no one else. A batch is sent when, in order: the oldest item's group is full; the
scheduler is closing; the oldest item has waited ``max_wait_ms`` counted from its submit or from the end of the
previous batch, whichever is later (callers are closed loops: a partial batch that queued up while the worker was
busy gets ``max_wait_ms`` of idle worker time to fill, instead of locking the callers into alternating half
batches); every caller that could submit is waiting already (``expected()``). An item thus waits at most the
running batch's time plus ``max_wait_ms``.

The worker is a daemon thread started on the first submit (an unclosed scheduler never holds up interpreter exit);
``close()`` flushes what is queued and joins it. A worker idle for ``idle_exit_s`` ends, so a finished run's
scheduler holds no thread, nor its thread a reference to the model (a sweep builds a new model per job).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from concurrent.futures import Future
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Generic, Hashable, Iterator, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class InFlight:
    """A thread-safe count of callers that may submit (e.g. episodes running in this process)."""

    def __init__(self) -> None:
        self._n = 0
        self._lock = threading.Lock()

    def __call__(self) -> int:
        return self._n

    @contextmanager
    def track(self) -> Iterator[None]:
        with self._lock:
            self._n += 1
        try:
            yield
        finally:
            with self._lock:
                self._n -= 1


# Episodes running in this process: the runner enters ``EPISODES.track()`` around each episode, and the
# schedulers built by the registry / the SAM 2 segmenter flush early when that many callers are waiting.
EPISODES = InFlight()


@dataclass
class _Pending:
    item: Any
    key: Hashable
    future: Future
    t: float  # time.monotonic() at submit


@dataclass
class BatchStats:
    batches: int = 0
    items: int = 0
    errors: int = 0  # batches whose function raised
    sizes: Counter = field(default_factory=Counter)  # batch size -> how many batches
    flush: Counter = field(default_factory=Counter)  # why batches were sent: full | wait | all_waiting | close
    wait_s: float = 0.0  # summed queueing time of all items (submit -> batch start)

    @property
    def mean_batch(self) -> float:
        return self.items / self.batches if self.batches else 0.0

    def to_json(self) -> dict[str, Any]:
        return {"batches": self.batches, "items": self.items, "errors": self.errors,
                "mean_batch": round(self.mean_batch, 3), "sizes": dict(sorted(self.sizes.items())),
                "flush": dict(self.flush), "mean_wait_ms": round(1000 * self.wait_s / self.items, 3) if self.items else 0.0}


class BatchScheduler(Generic[T, R]):
    """Gather items submitted from many threads into batches for ``fn``.

    Args:
        fn: list of items (one group, at most ``batch_size``) -> list of results, same length and order.
        batch_size: most items per call of ``fn``.
        max_wait_ms: longest an item waits for companions before its batch is sent (0: send what is queued now).
        key: item -> group key; only items with equal keys share a batch (default: all one group).
        expected: -> how many callers could submit right now (0 or None: unknown); when that many items are
            queued nobody else can join, so the batch goes at once.
        name: for the worker thread's name and messages.
        idle_exit_s: an idle worker thread ends after this long (the next submit starts another).
    """

    def __init__(
        self,
        fn: Callable[[list[T]], Sequence[R]],
        batch_size: int = 8,
        max_wait_ms: float = 10.0,
        key: Callable[[T], Hashable] | None = None,
        expected: Callable[[], int] | None = None,
        name: str = "batch",
        idle_exit_s: float = 2.0,
    ) -> None:
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size!r}")
        if float(max_wait_ms) < 0:
            raise ValueError(f"max_wait_ms must be >= 0, got {max_wait_ms!r}")
        self.fn = fn
        self.batch_size = int(batch_size)
        self.max_wait_s = float(max_wait_ms) / 1000.0
        self.key = key
        self.expected = expected
        self.name = name
        self.idle_exit_s = float(idle_exit_s)
        self.stats = BatchStats()
        self._pending: list[_Pending] = []
        self._cond = threading.Condition()
        self._closed = False
        self._thread: threading.Thread | None = None
        self._free_since = 0.0  # time.monotonic() when the last batch finished

    def __repr__(self) -> str:
        return (f"BatchScheduler({self.name!r}, batch_size={self.batch_size}, "
                f"max_wait_ms={self.max_wait_s * 1000:g}, queued={len(self._pending)})")

    # ------------------------------------------------------------------ callers

    def submit(self, item: T) -> "Future[R]":
        """Queue one item; the future holds its result (or the exception of its batch)."""
        k = self.key(item) if self.key is not None else None  # a bad item fails here, in its caller's thread
        fut: Future = Future()
        with self._cond:
            if self._closed:
                raise RuntimeError(f"{self.name}: scheduler is closed")
            self._pending.append(_Pending(item, k, fut, time.monotonic()))
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name=f"{self.name}-scheduler", daemon=True)
                self._thread.start()
            self._cond.notify()
        return fut

    def __call__(self, item: T) -> R:
        """Submit and wait: the result for this item."""
        return self.submit(item).result()

    def close(self, timeout: float | None = 10.0) -> None:
        """Send what is queued, stop the worker and wait for it (at most ``timeout`` seconds)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
            t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout)

    # ------------------------------------------------------------------ worker

    def _take(self) -> tuple[list[_Pending], str] | None:
        """Block until a batch is due; remove and return it (None: closed and drained). Holds the condition."""
        with self._cond:
            while True:
                if not self._pending:
                    if self._closed:
                        return None
                    if not self._cond.wait(self.idle_exit_s) and not self._pending:
                        self._thread = None  # idle: end; submit() starts a new worker
                        return None
                    continue
                oldest = self._pending[0]
                group = [p for p in self._pending if p.key == oldest.key]
                now = time.monotonic()
                due = max(oldest.t, self._free_since) + self.max_wait_s
                why = None
                if len(group) >= self.batch_size:
                    why = "full"
                elif self._closed:
                    why = "close"
                elif now >= due:
                    why = "wait"
                elif self.expected is not None and 0 < self.expected() <= len(self._pending):
                    why = "all_waiting"
                if why is not None:
                    batch = group[: self.batch_size]
                    taken = {id(p) for p in batch}
                    self._pending = [p for p in self._pending if id(p) not in taken]
                    return batch, why
                self._cond.wait(due - now)

    def _loop(self) -> None:
        while True:
            got = self._take()
            if got is None:
                return
            batch, why = got
            t0 = time.monotonic()
            live = [p for p in batch if p.future.set_running_or_notify_cancel()]
            if not live:
                continue
            error = None
            try:
                results = list(self.fn([p.item for p in live]))
                if len(results) != len(live):
                    raise RuntimeError(f"{self.name}: batch function returned {len(results)} results "
                                       f"for {len(live)} items")
            except BaseException as exc:  # never let the worker die: every caller of this batch gets the error
                error = exc
            st = self.stats
            st.batches += 1
            st.items += len(live)
            st.errors += error is not None
            st.sizes[len(live)] += 1
            st.flush[why] += 1
            st.wait_s += sum(t0 - p.t for p in live)
            for i, p in enumerate(live):
                if error is not None:
                    p.future.set_exception(error)
                else:
                    p.future.set_result(results[i])
            with self._cond:
                self._free_since = time.monotonic()
