"""jcmm_viz.readahead.ReadAhead: order, errors in place, and a thread that is always joined."""

from __future__ import annotations

import gc
import threading
import time

import pytest

from jcmm_viz.readahead import THREAD_NAME, ReadAhead


def _threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.name == THREAD_NAME}


class Source:
    """A generator's worth of items that records which thread closed it."""

    def __init__(self, n: int, fail_at: int | None = None, delay_s: float = 0.0) -> None:
        self.n, self.fail_at, self.delay_s = n, fail_at, delay_s
        self.produced: list[int] = []
        self.ran_in: threading.Thread | None = None
        self.closed_in: threading.Thread | None = None
        self.items = self._run()

    def _run(self):
        self.ran_in = threading.current_thread()
        try:
            for i in range(self.n):
                if i == self.fail_at:
                    raise RuntimeError(f"item {i} failed")
                time.sleep(self.delay_s)
                self.produced.append(i)
                yield i
        finally:
            self.closed_in = threading.current_thread()


def _started(reader: ReadAhead, source: Source) -> tuple[object, threading.Thread]:
    """The first item and the thread that the first ``next()`` started."""
    first = next(reader)
    thread = source.ran_in
    assert thread is not threading.current_thread() and thread.name == THREAD_NAME
    return first, thread


@pytest.mark.parametrize("depth", [1, 2, 5, 50])
def test_items_in_order_and_the_thread_joined(depth) -> None:
    source = Source(20)
    reader = ReadAhead(source.items, depth)
    first, thread = _started(reader, source)
    assert [first, *reader] == list(range(20))
    assert not thread.is_alive()
    assert source.closed_in is thread  # the source is closed where it ran
    assert next(reader, "done") == "done"


def test_start_begins_before_the_first_next() -> None:
    source = Source(5)
    reader = ReadAhead(source.items, 2)
    reader.start()
    deadline = time.monotonic() + 10
    while len(source.produced) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert source.produced[:2] == [0, 1] and source.ran_in.name == THREAD_NAME
    reader.start()  # once started, nothing more
    assert list(reader) == [0, 1, 2, 3, 4]
    assert not source.ran_in.is_alive()
    reader.start()  # closed: nothing
    assert next(reader, "done") == "done"


def test_empty_source() -> None:
    assert list(ReadAhead(iter(()), 3)) == []
    assert not _threads()


def test_depth_must_be_positive() -> None:
    with pytest.raises(ValueError, match="depth must be >= 1"):
        ReadAhead(iter(range(3)), 0)


def test_producer_error_is_raised_at_its_item() -> None:
    source = Source(10, fail_at=4)
    reader = ReadAhead(source.items, 3)
    first, thread = _started(reader, source)
    got = [first, next(reader), next(reader), next(reader)]
    assert got == [0, 1, 2, 3]  # every item before the failure arrives first
    with pytest.raises(RuntimeError, match="item 4 failed"):
        next(reader)
    assert not thread.is_alive()
    assert source.closed_in is thread
    assert next(reader, "done") == "done"  # like a generator that raised


def test_close_stops_a_producer_blocked_on_the_full_queue() -> None:
    source = Source(1000)
    reader = ReadAhead(source.items, 2)
    _, thread = _started(reader, source)
    deadline = time.monotonic() + 5
    while len(source.produced) < 4 and time.monotonic() < deadline:  # queue full, one in hand
        time.sleep(0.01)
    reader.close()
    assert not thread.is_alive()
    assert source.closed_in is thread
    assert len(source.produced) < 10  # it stopped, it did not run on to the end
    assert next(reader, "done") == "done"
    reader.close()  # closing twice is harmless


def test_close_waits_for_the_item_in_progress() -> None:
    # The producer is inside a slow item (as in a decode) when the consumer closes.
    source = Source(100, delay_s=0.2)
    reader = ReadAhead(source.items, 4)
    _, thread = _started(reader, source)
    reader.close()
    assert not thread.is_alive()
    assert source.closed_in is thread


def test_consumer_abandoning_early_joins_the_thread() -> None:
    source = Source(1000)
    reader = ReadAhead(source.items, 2)
    _, thread = _started(reader, source)
    del reader  # no close(): dropping the last reference is enough
    gc.collect()
    assert not thread.is_alive()
    assert source.closed_in is thread


def test_break_out_of_a_for_loop_then_drop() -> None:
    source = Source(1000)
    before = _threads()

    def consume() -> list[int]:
        out = []
        for item in ReadAhead(source.items, 3):
            out.append(item)
            if item == 5:
                break
        return out

    assert consume() == [0, 1, 2, 3, 4, 5]
    assert _threads() == before
    assert source.closed_in is not None


def test_exception_in_the_consumer_joins_the_thread() -> None:
    source = Source(1000)
    before = _threads()

    def consume() -> None:
        for item in ReadAhead(source.items, 3):
            if item == 2:
                raise KeyError("consumer failed")

    with pytest.raises(KeyError, match="consumer failed"):
        consume()
    assert _threads() == before
    assert source.closed_in is not None


def test_context_manager_closes() -> None:
    source = Source(1000)
    with ReadAhead(source.items, 2) as reader:
        _, thread = _started(reader, source)
    assert not thread.is_alive()
    assert source.closed_in is thread


def test_never_started_starts_no_thread_and_closes_the_source() -> None:
    source = Source(5)
    next(source.items)  # a started generator has a finally to run
    reader = ReadAhead(source.items, 2)
    assert not _threads()
    reader.close()
    assert source.closed_in is threading.current_thread()
    assert next(reader, "done") == "done"
    assert not _threads()


def test_interpreter_exit_joins_a_read_ahead_left_open(fresh_python) -> None:
    """A read-ahead still running at exit is stopped and joined before finalisation."""
    script = """
import sys, time
from jcmm_viz.readahead import ReadAhead

def items():
    try:
        for i in range(10_000):
            time.sleep(0.01)  # the producer is busy in every item, as in a decode
            yield i
    finally:
        print("source closed", flush=True)

reader = ReadAhead(items(), 2)  # a module global: alive until the interpreter exits
assert next(reader) == 0
print("leaving", flush=True)
"""
    done = fresh_python(script)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["leaving", "source", "closed"], done.stdout
