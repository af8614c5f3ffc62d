"""The exit statuses of every ``jcmm-viz`` command: one table (README.md, docs/recording.md).

| status | meaning |
|---|---|
| 0 | done |
| 1 | bad data: an input that cannot be read or tracked, or a failure while running |
| 2 | bad usage: an option, an argument or an output path the user can change |
| 3 | tracking lost (``--fail-on-lost``) |
| 129 / 130 / 143 | interrupted by SIGHUP / SIGINT (Ctrl-C) / SIGTERM (128 + the signal) |
"""

from __future__ import annotations

import signal

__all__ = [
    "DONE",
    "BAD_DATA",
    "USAGE",
    "TRACKING_LOST",
    "STOP_SIGNALS",
    "INTERRUPTED",
    "interrupted",
]

DONE = 0
#: An input that cannot be read or tracked (a malformed sidecar, an undecodable frame, a
#: frame-0 pose outside the image), or a failure while running. click.ClickException's code.
BAD_DATA = 1
#: A bad option or argument, or an output path that must not or cannot be written (another
#: path fixes it). click.UsageError's code.
USAGE = 2
#: Reserved for ``--fail-on-lost``: the run completed but lost the arm.
TRACKING_LOST = 3
#: The signals that stop a run like Ctrl-C does (at a frame boundary, keeping what it did).
STOP_SIGNALS = (signal.SIGHUP, signal.SIGINT, signal.SIGTERM)
#: Exit status after each of them: 128 + the signal number, as shells report it.
INTERRUPTED = {int(s): 128 + int(s) for s in STOP_SIGNALS}


def interrupted(signum: int = signal.SIGINT) -> int:
    """The exit status of a run stopped by ``signum`` (129, 130 or 143)."""
    return 128 + int(signum)
