"""Process-wide settings of numba's worker threads, applied explicitly, never on import.

OpenMP (numba's threading layer here) reads its settings once, when numba starts its threads:
at the first parallel kernel call or ``numba.get_num_threads()``. So they must be in the
environment before then, and this module sets them only when asked: the CLI does first thing
(its group callback), and :func:`jcmm_viz.likelihood.rect_histograms` just before it first
shares rectangles among threads, so library users get the same. This module imports nothing
heavy, so the CLI can call it without loading numba.
"""

from __future__ import annotations

import os

__all__ = ["configure_threads"]


def configure_threads() -> None:
    """Make numba's OpenMP threads wait for work by sleeping, not spinning
    (``OMP_WAIT_POLICY=PASSIVE``), unless the variable is already set: the user's value wins.

    The default spin keeps the second core busy between the tracker's kernel calls, taking it
    from the thread that decodes the next frame and from the recording's encoder. Idempotent;
    once numba's threads run it changes nothing they do.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
