"""Read-ahead: an iterator's items produced by a background thread, a bounded number ahead.

:class:`ReadAhead` owns a bounded queue and the daemon thread that fills it from the source
iterator. It yields the source's items in order; an exception of the source is re-raised to
the consumer in its place, after every item before it. Closing it (:meth:`ReadAhead.close`,
``with``, garbage collection, or the interpreter exiting) stops the thread after the item it
is on, closes the source in that thread and joins the thread before returning.

The join matters at exit: a daemon thread still inside native code (an OpenCV decode) when
the interpreter finalises is torn down under it, which can abort the process ("FATAL:
exception not rethrown"). So every live read-ahead is also closed by an ``atexit`` hook.
"""

from __future__ import annotations

import atexit
import queue
import threading
from collections.abc import Iterator
from typing import Generic, TypeVar

__all__ = ["ReadAhead", "THREAD_NAME"]

T = TypeVar("T")

#: The name of every read-ahead thread (to find them in ``threading.enumerate()``).
THREAD_NAME = "jcmm-viz-read-ahead"

_END = object()
# How often a closing consumer looks again whether the producer has finished.
_POLL_S = 0.05


class _Worker:
    """The producer thread, its queue and its stop flag: what must outlive a dropped
    :class:`ReadAhead` until it is joined (so it holds no reference back to it)."""

    live: set[_Worker] = set()
    lock = threading.Lock()

    def __init__(self, items: Iterator, depth: int) -> None:
        self.items = items
        self.slots: queue.Queue = queue.Queue(maxsize=depth)
        self.stopping = threading.Event()
        self.joined = False
        self.thread = threading.Thread(target=self._produce, name=THREAD_NAME, daemon=True)
        with _Worker.lock:
            _Worker.live.add(self)
        self.thread.start()

    def _produce(self) -> None:
        try:
            for item in self.items:
                self.slots.put((item, None))
                if self.stopping.is_set():
                    break
            else:
                self.slots.put((_END, None))
        except BaseException as exc:  # handed to the consumer, raised there
            self.slots.put((None, exc))
        finally:
            close = getattr(self.items, "close", None)
            if close is not None:
                close()

    def stop(self) -> None:
        """Stop the producer and join it (from its own thread, only ask it to stop)."""
        if self.joined:  # e.g. by the atexit hook, before a late __del__
            return
        self.stopping.set()
        if threading.current_thread() is self.thread:
            return
        while self.thread.is_alive():
            try:  # a producer blocked on the full queue needs a free slot to see the flag
                self.slots.get(timeout=_POLL_S)
            except queue.Empty:
                pass
        self.thread.join()
        self.joined = True
        with _Worker.lock:
            _Worker.live.discard(self)


class ReadAhead(Generic[T]):
    """Iterate ``items`` with a daemon thread running up to ``depth`` items ahead.

    The thread starts at the first ``next()`` (or :meth:`start`). Use it as an iterator, or as
    a context manager to close it on leaving the block.
    """

    def __init__(self, items: Iterator[T], depth: int) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._items: Iterator[T] | None = items
        self._depth = depth
        self._worker: _Worker | None = None

    def __iter__(self) -> ReadAhead[T]:
        return self

    def start(self) -> None:
        """Start the thread now rather than at the first ``next()`` (several read-aheads
        then fill together). Does nothing once started or closed."""
        if self._worker is None and self._items is not None:
            self._worker = _Worker(self._items, self._depth)
            self._items = None

    def __next__(self) -> T:
        if self._worker is None:
            if self._items is None:
                raise StopIteration
            self.start()
        item, exc = self._worker.slots.get()
        if exc is not None:
            self.close()
            raise exc
        if item is _END:
            self.close()
            raise StopIteration
        return item

    def close(self) -> None:
        """Stop and join the thread (the source is closed in it); later ``next()`` calls
        raise StopIteration. Closing again does nothing."""
        worker, self._worker = self._worker, None
        items, self._items = self._items, None
        if worker is not None:
            worker.stop()
        elif items is not None and hasattr(items, "close"):
            items.close()  # never started: nothing ran in a thread

    def __enter__(self) -> ReadAhead[T]:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __del__(self) -> None:
        # A consumer that drops the iterator without closing it (an exception, a break)
        # must not leave the thread decoding behind it.
        if hasattr(self, "_worker"):
            self.close()


@atexit.register
def _stop_all() -> None:
    with _Worker.lock:
        workers = list(_Worker.live)
    for worker in workers:
        worker.stop()
