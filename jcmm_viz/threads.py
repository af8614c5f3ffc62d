"""Process-wide settings numba reads when it starts: its worker threads' wait policy and,
where it could write none, a folder for its cache. Applied explicitly, never on import.

OpenMP (numba's threading layer here) reads its settings once, when numba starts its threads:
at the first parallel kernel call or ``numba.get_num_threads()``. So they must be in the
environment before then, and this module sets them only when asked: the CLI does first thing
(its group callback), and :func:`jcmm_viz.likelihood.rect_histograms` just before it first
shares rectangles among threads, so library users get the same. This module imports nothing
heavy, so the CLI can call it without loading numba.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["configure_threads", "numba_cache_fallback", "thread_setting_problem"]


def configure_threads() -> None:
    """Make numba's OpenMP threads wait for work by sleeping, not spinning
    (``OMP_WAIT_POLICY=PASSIVE``), unless the variable is already set: the user's value wins.

    The default spin keeps the second core busy between the tracker's kernel calls, taking it
    from the thread that decodes the next frame and from the recording's encoder. Idempotent;
    once numba's threads run it changes nothing they do.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def numba_cache_fallback() -> None:
    """Give numba a cache folder it can write when it has none, before numba is imported.

    Numba caches compiled kernels in the package's ``__pycache__`` or, failing that, under
    the user's ``~/.cache``; where it can write neither (another user running a shared
    install with a read-only home) it refuses to define a cached kernel at all ("cannot
    cache function ...: no locator available"). Then a folder of this user's own under the
    temporary directory holds the cache. ``NUMBA_CACHE_DIR`` set by the user wins.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    package = Path(__file__).resolve().parent
    in_tree = package / "__pycache__"
    if os.access(in_tree if in_tree.exists() else package, os.W_OK | os.X_OK):
        return
    cache = Path(os.path.expanduser("~")) / ".cache"
    nearest = cache if cache.exists() else cache.parent
    if os.access(nearest, os.W_OK | os.X_OK):
        return
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    os.environ["NUMBA_CACHE_DIR"] = os.path.join(tempfile.gettempdir(), f"jcmm-viz-numba-{uid}")


#: The thread counts numba reads from the environment when it starts.
THREAD_VARIABLES = ("NUMBA_NUM_THREADS",)


def thread_setting_problem() -> str | None:
    """What is wrong with a thread count the environment sets for numba, or None.

    Numba reads ``NUMBA_NUM_THREADS`` when the tracker first loads it: ``0`` stops it with a
    ``ValueError`` there (which the commands could only call a bug), and a word such as
    ``abc`` is ignored with a warning nobody sees, so a run would not use the count the user
    asked for. Either is said before any work instead.
    """
    for name in THREAD_VARIABLES:
        value = os.environ.get(name)
        if value is None:
            continue
        text = value.strip()
        if not text:  # set but empty: numba reads it as unset, and so does a shell user
            continue
        if not (text.isascii() and text.isdigit() and int(text) >= 1):
            return (
                f"the environment's {name}={value!r} is not a number of threads (a whole "
                f"number, 1 or more); unset it or set it to one"
            )
    return None
