"""The one exception family users see: bad input, reported as one line naming the file."""

from __future__ import annotations


class JcmmError(Exception):
    """Base of every error the CLI reports as a single line (and a non-zero exit)."""


class ClipError(JcmmError):
    """A clip bundle (sidecar or video) is missing, unreadable or malformed.

    The message names the file and says what is wrong.
    """

    def __init__(self, path, message: str) -> None:
        self.path = str(path)
        self.reason = message
        super().__init__(f"{path}: {message}")


class TrackingError(JcmmError):
    """The tracker cannot go on (for example the state became non-finite)."""
