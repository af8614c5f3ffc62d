"""How jcmm-viz writes an output file without ever losing one (no click, no Rerun here).

* A **regular file** (or a path that does not exist yet) is written under a temporary name
  beside it, ``.NAME.<pid>.<hex>.tmp``, and renamed onto it at the end: a reader never sees
  a half-written file under the final name, and an existing file is replaced whole or not
  at all. The pid in the name says which process owns the temporary file, so one left by a
  process that no longer runs (killed with SIGKILL, a power cut) is recognised and removed
  by the next run writing into that folder (:func:`remove_debris`).
* A **character device** (``/dev/null``) or a **FIFO** is written straight through: it is
  never replaced by a regular file. A FIFO must already have a reader: the check of the
  output opens it (:func:`hold_fifo`) and keeps it open until the writer has it.
* Anything else that is not a regular file (a folder, a block device, a socket) is refused.

Paths are followed through symbolic links: writing ``link.rrd -> runs/a.rrd`` replaces
``runs/a.rrd`` and keeps the link.
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import secrets
import stat
from pathlib import Path

__all__ = [
    "REGULAR",
    "MISSING",
    "DEVICE",
    "FIFO",
    "target_kind",
    "real_target",
    "hold_fifo",
    "release_fifo",
    "temp_name",
    "reserve_temp",
    "release_temp",
    "remove_temp",
    "move_into_place",
    "is_debris",
    "remove_debris",
    "write_text",
    "StreamedText",
]

#: What a target path is (:func:`target_kind`).
REGULAR = "regular file"
MISSING = "missing"
DEVICE = "character device"
FIFO = "FIFO"
#: Targets written straight through (never replaced).
THROUGH = (DEVICE, FIFO)

_TEMP = re.compile(r"^\.(?P<name>.+)\.(?P<pid>[1-9][0-9]*)\.(?P<hex>[0-9a-f]{8})\.tmp$")


def real_target(path: str | os.PathLike) -> Path:
    """``path`` with every symbolic link followed (the file that will be written)."""
    return Path(os.path.realpath(os.fspath(path)))


def target_kind(path: str | os.PathLike) -> str:
    """:data:`REGULAR`, :data:`MISSING`, :data:`DEVICE`, :data:`FIFO`, or another word
    (``"folder"``, ``"block device"``, ``"socket"``) for what cannot be written."""
    try:
        mode = os.stat(path).st_mode  # follows links
    except (FileNotFoundError, NotADirectoryError):
        return MISSING
    if stat.S_ISREG(mode):
        return REGULAR
    if stat.S_ISCHR(mode):
        return DEVICE
    if stat.S_ISFIFO(mode):
        return FIFO
    if stat.S_ISDIR(mode):
        return "folder"
    if stat.S_ISBLK(mode):
        return "block device"
    if stat.S_ISSOCK(mode):
        return "socket"
    return "special file"


#: FIFOs held open for writing by :func:`hold_fifo`, by real path.
_HELD: dict[str, int] = {}


def hold_fifo(path: str | os.PathLike) -> int | None:
    """Open the FIFO ``path`` for writing without blocking and keep it open; return the
    (blocking) descriptor, or None when no process reads the FIFO.

    Opening a FIFO to write blocks until it has a reader, and closing the last writer
    ends the reader's input; so the check of an output opens it once and holds it until the
    writer has its own descriptor (:func:`release_fifo`). Idempotent.
    """
    key = os.fspath(real_target(path))
    if key in _HELD:
        return _HELD[key]
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as exc:
        if exc.errno == errno.ENXIO:
            return None
        raise
    os.set_blocking(fd, True)
    _HELD[key] = fd
    return fd


def release_fifo(path: str | os.PathLike) -> None:
    """Close the descriptor :func:`hold_fifo` keeps for ``path`` (if any)."""
    fd = _HELD.pop(os.fspath(real_target(path)), None)
    if fd is not None:
        os.close(fd)


def temp_name(path: str | os.PathLike, pid: int | None = None) -> str:
    """A fresh temporary name for ``path``: ``.NAME.<pid>.<8 hex digits>.tmp``."""
    pid = os.getpid() if pid is None else pid
    return f".{Path(path).name}.{pid}.{secrets.token_hex(4)}.tmp"


#: Descriptors holding the lock on this process's temporary files, by path.
_LOCKS: dict[str, int] = {}


def reserve_temp(path: str | os.PathLike) -> Path:
    """Create (empty, exclusively) a temporary file beside ``path``'s real target and return
    it, locked (``flock``) until :func:`release_temp` or the process ends: the pid in its
    name is not enough to tell it is in use, for a process in another PID namespace (a
    container) has a pid this one cannot see. Raises OSError (with the folder as
    ``filename``) when it cannot be created."""
    target = real_target(path)
    for _ in range(100):
        temp = target.parent / temp_name(target)
        try:
            fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(target.parent)) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # a file system without locks: the pid alone tells
            pass
        _LOCKS[os.fspath(temp)] = fd
        return temp
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(target.parent))


def release_temp(temp: str | os.PathLike) -> None:
    """Let go of the lock :func:`reserve_temp` took (once the file is renamed or removed)."""
    fd = _LOCKS.pop(os.fspath(temp), None)
    if fd is not None:
        os.close(fd)


def move_into_place(temp: str | os.PathLike, path: str | os.PathLike) -> None:
    """Rename the temporary file ``temp`` onto ``path``'s real target, then drop its lock."""
    os.replace(temp, real_target(path))
    release_temp(temp)


def remove_temp(temp: str | os.PathLike) -> None:
    """Remove a temporary file of :func:`reserve_temp` (if it is still there) and its lock."""
    Path(temp).unlink(missing_ok=True)
    release_temp(temp)


def _in_use(path: str | os.PathLike) -> bool:
    """Whether a process holds the lock on the temporary file ``path``."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)  # and with it the lock just taken
    return False


def _running(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except OverflowError:
        return False
    return True


def is_debris(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a temporary file of this scheme whose process no longer runs."""
    match = _TEMP.match(Path(path).name)
    return bool(match) and not _running(int(match.group("pid"))) and not _in_use(path)


def remove_debris(folder: str | os.PathLike) -> list[Path]:
    """Remove from ``folder`` the temporary files (``.NAME.<pid>.<hex>.tmp``, regular files)
    that processes which no longer run left there; return them. Problems are ignored: the
    files stay and are tried again by the next run."""
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        if not _TEMP.match(entry.name):
            continue
        try:
            if not entry.is_file(follow_symlinks=False) or not is_debris(entry.path):
                continue
            os.unlink(entry.path)
        except OSError:
            continue
        removed.append(Path(folder) / entry.name)
    return sorted(removed)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path``: through a temporary file renamed into place for a
    regular file, straight through for a character device or a FIFO (:class:`StreamedText`).
    Raises OSError (the temporary file is removed) or ValueError for a target that cannot be
    written."""
    out = StreamedText(path)
    try:
        out.file.write(text)
    except BaseException:
        out.discard()
        raise
    out.commit()


class StreamedText:
    """A text output written as it goes (a run's CSV, row by row), by the rules of
    :func:`write_text`: a regular file under a temporary name beside its real target,
    renamed onto it by :meth:`commit`; a character device or a FIFO straight through, never
    replaced. Raises OSError (or ValueError for a target that cannot be written) when it
    cannot be opened; ``file`` is the open text file (``newline=""``, UTF-8)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(os.fspath(path))
        self.temp: Path | None = None
        kind = target_kind(path)
        if kind == FIFO:
            fd = hold_fifo(path)
            if fd is None:
                raise OSError(errno.ENXIO, "no process reads this FIFO", os.fspath(path))
            _HELD.pop(os.fspath(real_target(path)))
            self.file = open(fd, "w", newline="", encoding="utf-8")  # noqa: SIM115
        elif kind == DEVICE:
            self.file = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        elif kind in (REGULAR, MISSING):
            self.temp = reserve_temp(path)
            try:
                self.file = open(self.temp, "w", newline="", encoding="utf-8")  # noqa: SIM115
            except BaseException:
                remove_temp(self.temp)
                raise
        else:
            raise ValueError(f"{path} is a {kind}, not a file")

    def commit(self) -> None:
        """Close the file (its last bytes reach the target) and, for a regular file, rename
        it into place. Raises OSError, the temporary file removed, when that fails."""
        try:
            self.file.close()
            if self.temp is not None:
                move_into_place(self.temp, self.path)
        except BaseException:
            self.discard()
            raise

    def discard(self) -> None:
        """Close the file without raising and remove the temporary file (what was written
        through to a device or FIFO stays written)."""
        try:
            self.file.close()
        except OSError:
            pass
        if self.temp is not None:
            remove_temp(self.temp)
