"""One check of every output path, for every command, before any work.

Rules (each a one-line error with exit status 2, :data:`jcmm_viz.cli.exits.USAGE`: another
path fixes it):

* an output is never an input of the run: the same path once links are followed
  (``os.path.realpath``), or the same file (``os.path.samefile``: hard links);
* a file output is never a folder, and its folder exists (the missing one is named); a
  folder output is not a file (it is created with its parents when missing);
* a file output that is a character device or a FIFO is written straight through (a FIFO
  needs a reader), never replaced; inside an output folder such files are refused, as are
  block devices and sockets anywhere;
* two outputs of one run are never the same file;
* ``-`` is refused (most tools read it as standard output; here it would be a file called
  ``-``): ``/dev/stdout`` is written through;
* an existing file that is read-only (to this user, or to everyone by its mode) is never
  replaced, though renaming into place would need only the folder's permission;
* nothing is written into a folder that is read-only by its mode (``chmod a-w``: a data
  folder someone protects), also as root, whom permissions do not stop.

Use it on a new option like this::

    @output_file_option("--trajectory", metavar="FILE.csv", help="...")

and, in the command, once the inputs are known and before any work::

    check_outputs(inputs=clip.input_files)

``check_outputs`` checks every option declared with :func:`output_file` /
:func:`output_folder` (and the ``extra`` outputs a command derives, e.g. ``CLIP.rrd``)
against the inputs, and removes from their folders the temporary files that runs which died
left there (:func:`jcmm_viz.outputs.remove_debris`), saying so in one line on stderr.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import click

from jcmm_viz import outputs as files
from jcmm_viz.cli import exits

__all__ = [
    "CommandError",
    "Output",
    "OutputError",
    "check_output",
    "check_outputs",
    "output_file",
    "output_file_option",
    "output_folder",
]

_META_KEY = "jcmm_viz.outputs"


#: Control characters (C0 and DEL, but the tab) as Python writes them in a string: a line
#: break would split the one line, an ESC could drive the terminal.
_CONTROLS = {c: repr(chr(c))[1:-1] for c in [*range(32), 127] if c != 9}


def one_line(message: str) -> str:
    """``message`` printable on one line: control characters (a file name from a sidecar may
    hold a line break) written as Python writes them (``\\n``, ``\\x1b``), and the bytes
    of a file name that is not valid UTF-8 as ``\\xff``."""
    raw = message.encode("utf-8", "surrogateescape")
    return raw.decode("utf-8", "backslashreplace").translate(_CONTROLS)


class CommandError(click.ClickException):
    """A command's error, printed as ``Error: MESSAGE`` on one line (:func:`one_line`: a file
    name in it may hold a line break), exit status 1."""

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message))


class OutputError(CommandError):
    """An output path that must not or cannot be written: one line, exit status 2."""

    exit_code = exits.USAGE


@dataclass(frozen=True)
class Output:
    """An output of a run: its path, the option that named it (for messages), whether it is
    a folder, whether a character device or FIFO there is written through (``through``) or
    refused, whether the writer creates the file's folder (``parents``: a file inside an
    output folder), and what ends a refusal (``remedy``: for an output the command derived,
    the option that moves it)."""

    path: Path
    hint: str = ""
    folder: bool = False
    through: bool = True
    parents: bool = False
    remedy: str = ""


def _same_file(a: Path, b: Path) -> bool:
    if files.real_target(a) == files.real_target(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist
        return False


def _folder_of(path: Path) -> Path:
    return Path(os.path.dirname(os.fspath(path)) or ".")


def _problem(path: Path, *, folder: bool, through: bool, parents: bool) -> str | None:
    """What is wrong with writing ``path`` on its own (no inputs), or None."""
    if os.fspath(path) == "-":
        # Most tools read '-' as standard output; these options take file names, so a
        # run would leave a file called '-' behind (and the next such run replace it).
        if folder:
            return "would be a folder called '-'; name the folder"
        return "would be a file called '-'; for standard output give /dev/stdout"
    try:
        kind = files.target_kind(path)
    except OSError as exc:  # e.g. a loop of links, a folder that cannot be searched
        return f"cannot be written ({exc.strerror or exc})"
    if folder:
        if kind == "folder":
            if _read_only_folder(path):
                return "is read-only by its mode; make it writable or choose another folder"
            return None if os.access(path, os.W_OK | os.X_OK) else "cannot write in this folder"
        if kind != files.MISSING:
            return f"is a {kind}, not a folder"
        ancestor = Path(os.path.abspath(path)).parent
        while not ancestor.exists() and ancestor != ancestor.parent:
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            return f"cannot create it: {ancestor} is not a folder"
        why = _cannot_write_in(ancestor, folder=True)
        return f"cannot create it in {ancestor} ({why})" if why else None
    if kind == "folder":
        return "is a folder; name a file"
    if kind in files.THROUGH:
        if not through:
            return f"is a {kind}; choose a regular file"
        if not os.access(path, os.W_OK):
            return f"cannot write to this {kind} (permission denied)"
        if kind == files.FIFO and files.hold_fifo(path) is None:
            return "is a FIFO that no process reads; start its reader first"
        return None
    if kind not in (files.REGULAR, files.MISSING):
        return f"is a {kind}; choose a regular file"
    if kind == files.REGULAR and _read_only(path):
        return "is read-only, so it is not replaced; make it writable or choose another path"
    parent = _folder_of(path)
    if parents and not parent.exists():
        return _problem(parent, folder=True, through=False, parents=True)
    if not parent.exists():
        return f"the folder {parent} does not exist"
    if not parent.is_dir():
        return f"cannot be written: {parent} is not a folder"
    real_parent = files.real_target(path).parent
    why = _cannot_write_in(real_parent, folder=False)
    return f"cannot write in the folder {real_parent} ({why})" if why else None


def _read_only(path: Path) -> bool:
    """Whether the existing file ``path`` (links followed) is read-only to this user, or to
    everyone by its mode (``chmod a-w``: root, whom permissions do not stop, respects it too).
    Outputs are renamed into place, which the folder's permissions alone would allow: the
    file's own say whether someone meant to keep it."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not mode & 0o222 or not os.access(path, os.W_OK)


#: Why a folder whose mode lets no one write (``chmod a-w``) is not written into.
READ_ONLY_FOLDER = "it is read-only by its mode"


def _read_only_folder(path: Path) -> bool:
    """Whether the folder ``path`` is read-only to everyone by its mode: a data folder kept
    so on purpose, which root (whom permissions do not stop) would otherwise fill with
    outputs derived from the clips in it."""
    try:
        return not os.stat(path).st_mode & 0o222
    except OSError:
        return False


def _cannot_write_in(where: Path, *, folder: bool) -> str | None:
    """Why nothing (a folder when ``folder``, else a file) can be made in the existing
    folder ``where``: its permissions, its mode, or a probe's error. None when it can."""
    if not os.access(where, os.W_OK | os.X_OK):
        return "permission denied"
    if _read_only_folder(where):
        return READ_ONLY_FOLDER
    return _cannot_create_in(where, folder=folder)


def _cannot_create_in(where: Path, *, folder: bool) -> str | None:
    """Why nothing can be created in the folder ``where`` though its permissions allow it
    (``/proc``, a read-only mount, root's permissions ignored): a probe (a folder when
    ``folder``) is made there and removed at once. None when it can."""
    probe = where / files.temp_name("probe")
    try:
        if folder:
            os.mkdir(probe)
            os.rmdir(probe)
        else:
            os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            os.unlink(probe)
    except FileExistsError:
        return None
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def check_output(
    path: str | os.PathLike,
    *,
    inputs: Iterable[str | os.PathLike | None] = (),
    hint: str = "",
    folder: bool = False,
    through: bool = True,
    parents: bool = False,
    remedy: str = "",
) -> Path:
    """Refuse writing ``path`` (:class:`OutputError`, exit 2, one line starting with
    ``hint`` and the path) when it is one of ``inputs`` or cannot be written; return it.

    ``folder``: an output folder (created when missing) rather than a file. ``through``: a
    character device or a FIFO at ``path`` is written through (else refused). ``parents``:
    the writer creates the file's folder when missing (a file inside an output folder).
    ``remedy`` ends a refusal (for an output the command derived: which option moves it).
    """
    path = Path(os.fspath(path))
    label = f"{hint} {path}" if hint else str(path)
    for source in inputs:
        if source is not None and _same_file(path, Path(os.fspath(source))):
            source = Path(os.fspath(source))
            what = "" if os.path.abspath(source) == os.path.abspath(path) else f" ({source})"
            raise OutputError(f"{label}: is an input of this run{what}; choose another path")
    problem = _problem(path, folder=folder, through=through, parents=parents)
    if problem is not None:
        raise OutputError(f"{label}: {problem}{remedy}")
    return path


def _register(ctx: click.Context, output: Output) -> None:
    ctx.meta.setdefault(_META_KEY, []).append(output)
    # A FIFO the check opened stays open until its writer has it, or the command ends.
    ctx.call_on_close(functools.partial(files.release_fifo, output.path))


def _hint(param: click.Parameter) -> str:
    if isinstance(param, click.Option):
        return max(param.opts, key=len)
    return (param.human_readable_name or "").upper()


def output_file(ctx: click.Context, param: click.Parameter, value):
    """The click callback of a file output option: checks it at once (without the inputs)
    and registers it for :func:`check_outputs`."""
    if value is None:
        return None
    output = Output(Path(os.fspath(value)), _hint(param))
    check_output(output.path, hint=output.hint)
    _register(ctx, output)
    return output.path


def output_file_option(*declarations: str, **attrs):
    """A click option naming an output file (``--metrics``, ``--trajectory``, ``-o``): a path,
    checked by :func:`output_file`. ``attrs`` are click's (``metavar``, ``help``, ...)."""
    return click.option(
        *declarations, type=click.Path(path_type=Path), callback=output_file, **attrs
    )


def output_folder(ctx: click.Context, param: click.Parameter, value):
    """The click callback of a folder output (argument or option), like :func:`output_file`."""
    if value is None:
        return None
    output = Output(Path(os.fspath(value)), _hint(param), folder=True)
    check_output(output.path, hint=output.hint, folder=True)
    _register(ctx, output)
    return output.path


def check_outputs(
    inputs: Iterable[str | os.PathLike | None] = (),
    extra: Iterable[Output] = (),
    *,
    ctx: click.Context | None = None,
    clean: bool = True,
) -> list[Output]:
    """Check every registered output of the command (and ``extra``) against ``inputs`` and
    against each other; then (``clean``) remove what dead runs left in their folders,
    reporting it in one line on stderr. Call it before any work."""
    ctx = ctx or click.get_current_context()
    inputs = [Path(os.fspath(p)) for p in inputs if p is not None]
    checked: list[Output] = []
    extra = list(extra)
    for output in extra:
        ctx.call_on_close(functools.partial(files.release_fifo, output.path))
    for output in [*ctx.meta.get(_META_KEY, []), *extra]:
        check_output(
            output.path,
            inputs=inputs,
            hint=output.hint,
            folder=output.folder,
            through=output.through,
            parents=output.parents,
            remedy=output.remedy,
        )
        for other in checked:
            if not output.folder and not other.folder and _same_file(output.path, other.path):
                label = f"{output.hint} {output.path}" if output.hint else str(output.path)
                also = f"the {other.hint} output" if other.hint else f"an output ({other.path})"
                raise OutputError(f"{label}: is also {also}; choose another path")
        checked.append(output)
    if clean:
        folders = {
            files.real_target(o.path) if o.folder else files.real_target(o.path).parent
            for o in checked
        }
        removed = [p for folder in sorted(folders) for p in files.remove_debris(folder)]
        if removed:
            what = (
                "1 temporary file left by a run that died"
                if len(removed) == 1
                else f"{len(removed)} temporary files left by runs that died"
            )
            click.echo(f"removed {what}: {', '.join(map(str, removed))}", err=True)
    return checked
