"""The ``jcmm-viz`` group: ``jcmm-viz CLIP`` records; subcommands track, synth, bench."""

from __future__ import annotations

import errno
import os
import sys
import warnings

import click

from jcmm_viz import __version__
from jcmm_viz.cli import exits
from jcmm_viz.cli.outputs import CommandError
from jcmm_viz.errors import JcmmError
from jcmm_viz.threads import configure_threads, thread_setting_problem


class DefaultToRecord(click.Group):
    """A group whose first argument, when it is not a subcommand, is a clip to record."""

    default_command = "record"

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            args = [self.default_command, *args]
        elif args and args[0].startswith("-") and args[0] not in ("--help", "-h", "--version"):
            args = [self.default_command, *args]
        return super().parse_args(ctx, args)


class ThreadSettingError(CommandError):
    """An environment variable numba reads that it cannot use: one line, exit status 2
    (another setting fixes it)."""

    exit_code = exits.USAGE


@click.group(
    cls=DefaultToRecord,
    context_settings={"help_option_names": ["-h", "--help"]},
    epilog="Examples:\n\n  jcmm-viz recordings/sample.avi\n\n  jcmm-viz track clip.avi --preset paper",
)
@click.version_option(__version__, prog_name="jcmm-viz")
def cli() -> None:
    """Track the right arm in a calibrated clip and see inside the particle filter.

    `jcmm-viz CLIP` tracks CLIP and writes CLIP.rrd (a Rerun recording) beside it.
    """
    problem = thread_setting_problem()
    if problem is not None:
        raise ThreadSettingError(problem)
    configure_threads()  # before any command starts numba's threads
    quiet_video_logs()  # before any command imports cv2


#: OpenCV's own log and FFmpeg's (``[mjpeg @ 0x...] overread 8``), which its FFmpeg backend
#: prints from C on stderr: off, so that a damaged video gives the command's one-line error
#: alone. Set the variables to see them (e.g. OPENCV_FFMPEG_LOGLEVEL=24, OPENCV_LOG_LEVEL=INFO).
QUIET_VIDEO_LOGS = {"OPENCV_FFMPEG_LOGLEVEL": "-8", "OPENCV_LOG_LEVEL": "SILENT"}
#: The Rerun SDK's own log (``ERROR re_log_encoding ... No space left on device``), which it
#: prints from Rust on stderr: off, for the same reason; the command says what happened in
#: its own line. RUST_LOG=warn shows it again.
QUIET_RERUN_LOG = {"RUST_LOG": "off"}


def quiet_video_logs() -> None:
    """Silence OpenCV's and FFmpeg's logging unless the user set the variables. They are read
    when cv2 starts (the commands import it later), and inherited by bench's workers."""
    for name, value in {**QUIET_VIDEO_LOGS, **QUIET_RERUN_LOG}.items():
        os.environ.setdefault(name, value)


def _register() -> None:
    from jcmm_viz.cli import inspect, record, replay, synth, track

    cli.add_command(record.record)
    cli.add_command(track.track)
    cli.add_command(synth.synth)
    cli.add_command(inspect.inspect)
    cli.add_command(replay.replay)
    try:
        from jcmm_viz.cli import bench
    except ImportError:  # bench lands with issue 4
        return
    cli.add_command(bench.bench)


_register()


def quiet_numeric_warnings() -> None:
    """numpy's RuntimeWarnings (an overflow with --sigma 1e308) off: the command's checks
    judge the outcome and say it in one line, and a warning's source line means nothing to a
    user. JCMM_VIZ_TRACEBACK=1 shows them, with the traceback of an internal error."""
    from jcmm_viz.cli.options import TRACEBACK_ENV

    if not os.environ.get(TRACEBACK_ENV):
        warnings.filterwarnings("ignore", category=RuntimeWarning)


class StandardOutputError(JcmmError):
    """Standard output could not be written (``> /dev/full``, a closed pipe)."""

    def __init__(self, exc: OSError) -> None:
        super().__init__(f"standard output: cannot write ({exc.strerror or exc})")


class NamedStandardOutput:
    """``sys.stdout``, except that a write or flush that fails says it was standard output
    that failed: a bare OSError (``No space left on device``) names no file, and the
    commands' one-line errors would name none either."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise StandardOutputError(exc) from None

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            raise StandardOutputError(exc) from None

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


class ClosedOutput:
    """Standard output when its descriptor was closed (``jcmm-viz track clip.avi >&-``):
    Python leaves ``sys.stdout`` None and print and click drop what is written without a
    word, so the table a user asked for would vanish; here writing fails as on a full disk."""

    def write(self, text: str) -> int:
        raise OSError(errno.EBADF, "it is closed")

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def hold_standard_descriptors() -> None:
    """Put /dev/null on a closed descriptor 0, 1 or 2. Otherwise the next file opened (the
    recording, a video) would get that number, and whatever writes to "standard output"
    from C or Rust (FFmpeg, Rerun's log) would write into it. A closed stderr (``2>&-``)
    asks for no diagnostics: they go to /dev/null; a closed stdout is :class:`ClosedOutput`."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            held = os.open(os.devnull, os.O_RDWR)
            if held != fd:
                os.dup2(held, fd)
                os.close(held)
    if sys.stderr is None:
        sys.stderr = open(os.devnull, "w")  # for the rest of the process
    if sys.stdout is None:
        sys.stdout = ClosedOutput()


def main() -> None:
    quiet_numeric_warnings()
    hold_standard_descriptors()
    if not isinstance(sys.stdout, NamedStandardOutput):
        sys.stdout = NamedStandardOutput(sys.stdout)
    try:
        cli.main(prog_name="jcmm-viz")
    except (OSError, StandardOutputError) as exc:  # what the commands' handling cannot
        _stdout_failed(exc)
    finally:
        try:
            sys.stdout.flush()
        except (OSError, StandardOutputError) as exc:
            _stdout_failed(exc)


def _stdout_failed(exc: OSError | StandardOutputError) -> None:
    """One line on stderr for an output that could not be written (``> /dev/full``), and
    exit 1 at once: Python's own flush at exit would print a traceback of the same."""
    if isinstance(exc, OSError):
        exc = StandardOutputError(exc)
    try:
        sys.stderr.write(f"Error: {exc}\n")
        sys.stderr.flush()
    finally:
        os._exit(exits.BAD_DATA)


if __name__ == "__main__":
    sys.exit(main())
