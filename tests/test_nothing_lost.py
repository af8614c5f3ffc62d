"""Nothing lost: no input overwritten, devices and FIFOs written through, signals handled like
Ctrl-C, debris of killed runs cleaned, nothing written before the first frame, one table of
exit codes (docs/recording.md), FFmpeg's log kept off the terminal."""

from __future__ import annotations

import json
import os
import re
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import click
import cv2
import numpy as np
import pytest
import rerun as rr
from click.testing import CliRunner
from conftest import ARM_JOINTS, ARM_PARENTS, ARM_POSITIONS, CLIP_SIZE, clip_camera, write_video

from jcmm_viz import outputs
from jcmm_viz.cli import exits
from jcmm_viz.cli.main import cli
from jcmm_viz.cli.options import DeferredStop, Interrupted
from jcmm_viz.cli.outputs import Output, check_output, check_outputs
from jcmm_viz.recording import Recording

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
for _name in ("OPENCV_FFMPEG_LOGLEVEL", "OPENCV_LOG_LEVEL"):  # in-process runs set them
    ENV.pop(_name, None)
QUICK = ["-n", "8", "--frames", "0:3"]
#: Frame 0's joints far to the right of the 64x48 image: the tracker fails before frame 0.
OFF_IMAGE = [[3200.0, 0.0, 1400.0], [3260.0, 0.0, 1100.0], [3300.0, -200.0, 900.0]]
BVH = """HIERARCHY
ROOT hips
{
\tOFFSET 0.0 90.0 0.0
\tCHANNELS 3 Xposition Yposition Zposition
\tEnd Site
\t{
\t\tOFFSET 0.0 -25.0 0.0
\t}
}
MOTION
Frames: 1
Frame Time: 0.04
0.0 0.0 0.0
"""


def rerun_binary() -> str:
    return str((Path(rr.__file__).parent.parent / "rerun_cli" / "rerun").resolve())


def verify(path: Path) -> None:
    done = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr


def frames_of(path: Path, entity: str = "/world/estimate") -> list[int]:
    store = rr.chunk.RrdReader(str(path)).store().stream().collect()
    table = store.reader(index="frame", contents=entity).to_arrow_table()
    return sorted(table.column("frame").to_pylist())


def summary_of(path: Path) -> str:
    store = rr.chunk.RrdReader(str(path)).store().stream().collect()
    row = store.reader(index=None, contents="/summary").to_arrow_table().to_pylist()[0]
    return row["/summary:TextDocument:text"][0]


def invoke(*args) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args])


def one_error(result, code: int) -> str:
    """The one line of a failed in-process command (exit ``code``)."""
    assert result.exit_code == code, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    return lines[0]


def dot_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def cli_process(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "jcmm_viz.cli.main", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        **kwargs,
    )


# ---------------------------------------------------------------------------------------------
# No input is ever overwritten; one check of every output, the same in every command


def _links(clip, tmp_path: Path) -> dict[str, Path]:
    sym = tmp_path / "sym.json"
    sym.symlink_to(clip.sidecar)
    hard = tmp_path / "hard.json"
    os.link(clip.sidecar, hard)
    return {"sidecar": clip.sidecar, "video": clip.video, "symlink": sym, "hard link": hard}


@pytest.mark.parametrize("command", ["track", "record"])
@pytest.mark.parametrize("which", ["sidecar", "video", "symlink", "hard link"])
def test_an_input_is_never_an_output(make_clip, tmp_path, command, which):
    clip = make_clip()
    target = _links(clip, tmp_path)[which]
    before = {p: p.read_bytes() for p in (clip.video, clip.sidecar)}
    args = (
        ["track", clip.video, "--metrics", target]
        if command == "track"
        else [clip.video, "-o", target]
    )
    line = one_error(invoke(*args, *QUICK), exits.USAGE)
    assert f"{target}: is an input of this run" in line and "choose another path" in line
    assert {p: p.read_bytes() for p in before} == before
    assert dot_files(tmp_path) == []


def test_the_default_recording_is_never_the_clip(make_clip, tmp_path):
    clip = make_clip()
    video = clip.video.rename(tmp_path / "clip.rrd")  # a video named .rrd: CLIP.rrd is CLIP
    data = video.read_bytes()
    line = one_error(invoke(video, "--sidecar", clip.sidecar, *QUICK), exits.USAGE)
    assert line == f"Error: {video}: is an input of this run; choose another path"
    assert video.read_bytes() == data


def test_bench_and_synth_never_write_over_an_input(make_clip, tmp_path):
    # bench writes OUT/<preset>/results.json: here that is the sidecar of the clip it reads.
    out = tmp_path / "out"
    clip = make_clip(name="results")
    (out / "robust").mkdir(parents=True)
    video = clip.video.rename(out / "robust" / "results.avi")
    sidecar = clip.sidecar.rename(out / "robust" / "results.json")
    data = sidecar.read_bytes()
    args = ["bench", video, "--presets", "robust", "-n", "4", "--out", out]
    line = one_error(invoke(*args), exits.USAGE)
    assert f"--out {sidecar}: is an input of this run" in line
    assert sidecar.read_bytes() == data
    # synth writes OUT/NAME.avi and NAME.json: here NAME.avi is the --bvh file it reads.
    bvh = out / "motion.avi"
    bvh.write_text(BVH)
    line = one_error(
        invoke("synth", out, "--name", "motion", "--bvh", bvh, "--frames", "3"), exits.USAGE
    )
    assert f"OUT_DIR {bvh}: is an input of this run" in line
    assert bvh.read_text() == BVH


@pytest.mark.parametrize("command", ["track", "record", "bench", "synth"])
def test_unwritable_outputs_are_the_same_usage_error_in_every_command(make_clip, tmp_path, command):
    clip = make_clip()
    blocker = tmp_path / "blocker"
    blocker.write_text("a file")
    if command in ("track", "record"):
        flag = "--metrics" if command == "track" else "--output"
        head = ["track", clip.video, "--metrics"] if command == "track" else [clip.video, "-o"]
        cases = {
            tmp_path: f"Error: {flag} {tmp_path}: is a folder; name a file",
            tmp_path / "no" / "x.out": (
                f"Error: {flag} {tmp_path / 'no' / 'x.out'}: the folder {tmp_path / 'no'} "
                "does not exist"
            ),
            blocker / "x.out": (
                f"Error: {flag} {blocker / 'x.out'}: cannot be written: {blocker} is not a folder"
            ),
        }
        tail = QUICK
    else:
        flag = "--out" if command == "bench" else "OUT_DIR"
        head = ["bench", clip.video, "--out"] if command == "bench" else ["synth"]
        cases = {
            blocker: f"Error: {flag} {blocker}: is a regular file, not a folder",
            blocker
            / "x": f"Error: {flag} {blocker / 'x'}: cannot create it: {blocker} is not a folder",
        }
        tail = ["-n", "4"] if command == "bench" else ["--frames", "3"]
    for target, message in cases.items():
        assert one_error(invoke(*head, target, *tail), exits.USAGE) == message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker", "clip.avi", "clip.json"]


@pytest.mark.skipif(not Path("/proc/version").is_file(), reason="needs Linux's /proc")
@pytest.mark.parametrize("command", ["track", "record", "bench"])
@pytest.mark.parametrize("mode_checked", [True, False], ids=["by-mode", "by-probe"])
def test_a_folder_that_takes_no_new_file_is_refused_before_work(
    make_clip, monkeypatch, command, mode_checked
):
    """/proc's permissions say root may write there, but nothing can be created in it. Its
    mode (555) says so first; where a folder's mode allows writing but it takes no file (a
    read-only mount), the check tries (a probe made and removed) instead of trusting the
    permissions: shown here by ignoring /proc's mode."""
    from jcmm_viz.cli import outputs

    if not mode_checked:
        monkeypatch.setattr(outputs, "_read_only_folder", lambda path: False)
    why = "it is read-only by its mode" if mode_checked else "No such file or directory"
    clip = make_clip()
    if command == "bench":
        args, message = (
            ["bench", clip.video, "--out", "/proc/x", "-n", "4"],
            f"Error: --out /proc/x: cannot create it in /proc ({why})",
        )
    else:
        flag = "--metrics" if command == "track" else "--output"
        head = ["track", clip.video, "--metrics"] if command == "track" else [clip.video, "-o"]
        args, message = (
            [*head, "/proc/x", *QUICK],
            f"Error: {flag} /proc/x: cannot write in the folder /proc ({why})",
        )
    if os.access("/proc", os.W_OK):  # root: the mode, or the probe, is what refuses it
        assert one_error(invoke(*args), exits.USAGE) == message
    else:
        assert invoke(*args).exit_code == exits.USAGE


def test_bench_checks_its_seed_as_track_does(make_clip):
    clip = make_clip()
    for seed in ("-1", str(2**63)):
        result = invoke("bench", clip.video, "-n", "4", "--seed", seed)
        assert result.exit_code == exits.USAGE and "Traceback" not in result.output
        assert "Invalid value for '--seed': must be in [0, 2^63)" in result.output


def test_two_outputs_of_one_run_are_refused(tmp_path):
    a = tmp_path / "a.json"
    with click.Context(click.Command("x")) as ctx:
        with pytest.raises(click.ClickException, match="is also the --metrics output"):
            check_outputs(extra=[Output(a, "--metrics"), Output(a, "--trajectory")], ctx=ctx)
    assert check_output(a, inputs=[tmp_path / "b.json"]) == a


# ---------------------------------------------------------------------------------------------
# Devices and FIFOs are written through, never replaced


class FifoReader(threading.Thread):
    """Reads a FIFO to its end (opening it blocks until a writer comes)."""

    def __init__(self, path: Path) -> None:
        super().__init__(daemon=True)
        self.path, self.data = path, b""

    def run(self) -> None:
        with open(self.path, "rb") as fifo:
            self.data = fifo.read()


def test_a_fifo_is_written_through(make_clip, tmp_path):
    clip = make_clip()
    fifo = tmp_path / "stream.rrd"
    os.mkfifo(fifo)
    line = one_error(invoke(clip.video, "-o", fifo, *QUICK), exits.USAGE)  # nobody reads it
    assert (
        line == f"Error: --output {fifo}: is a FIFO that no process reads; start its reader first"
    )
    for args in ([clip.video, "-o", fifo, "--no-video"], ["track", clip.video, "--metrics", fifo]):
        reader = FifoReader(fifo)
        reader.start()
        # Wait for the reader to open it, and keep it open: closing this end would end the
        # reader's input; the command takes it over (as it does from its own check).
        while outputs.hold_fifo(fifo) is None:
            time.sleep(0.01)
        result = invoke(*args, *QUICK)
        reader.join(30)
        assert result.exit_code == 0, result.output
        assert stat.S_ISFIFO(fifo.stat().st_mode) and reader.data
        if args[0] == "track":
            assert reader.data.startswith(b"{") and b'"frames": 3' in reader.data
        else:
            copy = tmp_path / "copy.rrd"
            copy.write_bytes(reader.data)
            verify(copy)
            assert frames_of(copy) == [0, 1, 2]
    assert dot_files(tmp_path) == []


def test_dev_null_stays_a_device(make_clip, tmp_path):
    clip = make_clip()
    for args in ([clip.video, "-o", "/dev/null"], ["track", clip.video, "--metrics", "/dev/null"]):
        result = invoke(*args, *QUICK)
        assert result.exit_code == 0, result.output
        assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert "wrote /dev/null\n" in invoke(clip.video, "-o", "/dev/null", *QUICK).output
    # inside an output folder a device is refused: synth's video cannot be streamed
    link = tmp_path / "clip.avi"
    link.unlink()
    link.symlink_to("/dev/null")
    line = one_error(invoke("synth", tmp_path, "--frames", "3"), exits.USAGE)
    assert line == f"Error: OUT_DIR {link}: is a character device; choose a regular file"
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_write_text_follows_links_and_replaces_whole(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    outputs.write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"
    assert dot_files(tmp_path) == []


# ---------------------------------------------------------------------------------------------
# Nothing written before the first frame; an existing target untouched


def test_a_run_that_fails_before_its_first_frame_writes_nothing(make_clip, tmp_path):
    clip = make_clip(positions=OFF_IMAGE)
    old = tmp_path / "old.rrd"
    old.write_bytes(b"an older recording")
    metrics = tmp_path / "m.json"
    metrics.write_text("older metrics")
    for args in ([clip.video, "-o", old], ["track", clip.video, "--metrics", metrics]):
        line = one_error(invoke(*args, "-n", "8"), exits.BAD_DATA)
        assert line == (
            f"Error: {clip.sidecar}: frame 0 shows right_shoulder, right_elbow, right_wrist "
            "outside the image: no appearance to learn"
        )
    assert old.read_bytes() == b"an older recording" and metrics.read_text() == "older metrics"
    assert one_error(invoke(clip.video, "-n", "8"), exits.BAD_DATA)
    assert not clip.video.with_suffix(".rrd").exists() and dot_files(tmp_path) == []


def test_early_failure_exits_1_every_time_without_abort(make_clip, tmp_path):
    """Ten fresh processes failing before frame 0, recording and tracking in turn (the
    recorder's threads and the decoding thread at exit): exit 1 each, never SIGABRT."""
    clip = make_clip(positions=OFF_IMAGE)
    runs = [
        cli_process(clip.video, "-n", "8", "-o", tmp_path / f"r{i}.rrd")
        if i % 2
        else cli_process("track", clip.video, "-n", "8", "--metrics", tmp_path / f"m{i}.json")
        for i in range(10)
    ]
    for proc in runs:
        _, stderr = proc.communicate(timeout=120)
        assert proc.returncode == exits.BAD_DATA, stderr
        assert stderr.strip().splitlines() == [
            f"Error: {clip.sidecar}: frame 0 shows right_shoulder, right_elbow, right_wrist "
            "outside the image: no appearance to learn"
        ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.avi", "clip.json"]


def test_a_lazy_recording_closed_before_it_began_writes_nothing(tmp_path):
    target = tmp_path / "x.rrd"
    target.write_bytes(b"keep me")
    with Recording(target, lazy=True) as recording:
        recording.stream.log("a", rr.TextLog("never written"))
    assert recording.close() is None and target.read_bytes() == b"keep me"
    assert dot_files(tmp_path) == []


# ---------------------------------------------------------------------------------------------
# SIGINT, SIGTERM and SIGHUP are Ctrl-C; SIGKILL leaves debris the next run removes


@pytest.fixture(scope="module")
def stopped_runs(tmp_path_factory):
    """Four recordings of a long tiny clip, run at once: SIGINT, SIGTERM, SIGHUP and SIGKILL
    each sent to one once its first frames reached the temporary file."""
    folder = tmp_path_factory.mktemp("stopped")
    frames = 4000
    camera = clip_camera()
    uv, _ = camera.project(np.array(ARM_POSITIONS))
    image = np.full((CLIP_SIZE[1], CLIP_SIZE[0], 3), 90, np.uint8)
    for a, b in ((0, 1), (1, 2)):
        cv2.line(image, tuple(map(int, uv[a])), tuple(map(int, uv[b])), (0, 0, 255), 3)
    write_video(folder / "long.avi", frames, CLIP_SIZE, lambda i: image)
    sidecar = {
        "schema": "jcmm-clip/1",
        "video": "long.avi",
        "fps": 25.0,
        "units": "mm",
        "camera": {
            "image_size": list(camera.image_size),
            "K": camera.K.tolist(),
            "dist": [0.0] * 5,
            "R": camera.R.tolist(),
            "t": camera.t.tolist(),
        },
        "joints": ARM_JOINTS,
        "parents": ARM_PARENTS,
        "ground_truth": [ARM_POSITIONS],
    }
    (folder / "long.json").write_text(json.dumps(sidecar))
    names = {signal.SIGINT: "int", signal.SIGTERM: "term", signal.SIGHUP: "hup"}
    names[signal.SIGKILL] = "kill"
    procs = {}
    for signum, name in names.items():
        (folder / f"{name}.rrd").write_bytes(b"an older recording")
        # A still picture: saying so keeps stderr to the one line checked below.
        args = [folder / "long.avi", "-n", "8", "--no-video", "--root-motion", "still"]
        args += ["-o", folder / f"{name}.rrd"]
        procs[signum] = cli_process(*args)
    pending = dict(procs)
    deadline = time.monotonic() + 60
    sizes: dict[int, int] = {}
    while pending and time.monotonic() < deadline:
        for signum, proc in list(pending.items()):
            assert proc.poll() is None, "the run ended before it could be stopped"
            temps = list(folder.glob(f".{names[signum]}.rrd.{proc.pid}.*.tmp"))
            size = temps[0].stat().st_size if temps else 0
            # sent once the file has grown past its start: the first batch of frames is in
            if size and sizes.setdefault(signum, size) < size:
                proc.send_signal(signum)
                del pending[signum]
        time.sleep(0.02)
    results = {}
    for signum, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=60)
        results[signum] = (proc, stdout, stderr)
    assert not pending
    return folder, names, results


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_stop_signal_closes_a_valid_recording(stopped_runs, signum):
    folder, names, results = stopped_runs
    proc, _, stderr = results[signum]
    assert proc.returncode == {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129}[signum]
    assert proc.returncode == exits.interrupted(signum)
    out = folder / f"{names[signum]}.rrd"
    match = re.fullmatch(r"interrupted after (\d+) frames; wrote (.+)", stderr.strip())
    assert match and match.group(2) == str(out), stderr
    n = int(match.group(1))
    assert 0 < n < 4000
    verify(out)
    assert frames_of(out) == list(range(n))
    why = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
    assert f"Interrupted after {n} frames** ({why})" in summary_of(out)
    assert not list(folder.glob(f".{names[signum]}.rrd.*"))


def test_sigkill_leaves_debris_that_the_next_run_removes(stopped_runs, make_clip):
    folder, _, results = stopped_runs
    proc, _, _ = results[signal.SIGKILL]
    assert proc.returncode == -signal.SIGKILL
    debris = list(folder.glob(f".kill.rrd.{proc.pid}.*.tmp"))
    assert len(debris) == 1 and debris[0].stat().st_size > 0
    assert (folder / "kill.rrd").read_bytes() == b"an older recording"
    alive = folder / f".other.rrd.{os.getpid()}.0123abcd.tmp"  # a live run's: kept
    alive.write_bytes(b"")
    clip = make_clip()
    done = subprocess.run(
        [sys.executable, "-m", "jcmm_viz.cli.main", "track", clip.video, *QUICK]
        + ["--metrics", folder / "m.json"],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines() == [
        f"removed 1 temporary file left by a run that died: {debris[0]}"
    ]
    assert not debris[0].exists() and alive.exists()
    alive.unlink()


def test_debris_is_recognised_by_name_and_a_dead_pid(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    name = outputs.temp_name(tmp_path / "x.rrd", pid=dead.pid)
    assert re.fullmatch(rf"\.x\.rrd\.{dead.pid}\.[0-9a-f]{{8}}\.tmp", name)
    mine = outputs.reserve_temp(tmp_path / "x.rrd")
    assert mine.name.startswith(f".x.rrd.{os.getpid()}.")
    for other in (name, ".x.rrd.0123abcd.tmp", ".x.rrd.tmp", "x.rrd.1.0123abcd.tmp"):
        (tmp_path / other).write_bytes(b"")
    assert outputs.remove_debris(tmp_path) == [tmp_path / name]
    assert sorted(dot_files(tmp_path)) == sorted([mine.name, ".x.rrd.0123abcd.tmp", ".x.rrd.tmp"])


def test_a_temporary_file_still_locked_is_never_debris(tmp_path):
    """A writer in another PID namespace (a container) has a pid that looks dead from here:
    its lock on the file says it is in use, and the file stays until the lock is gone."""
    import fcntl

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    temp = tmp_path / outputs.temp_name(tmp_path / "x.rrd", pid=dead.pid)
    temp.write_bytes(b"being written")
    holder = os.open(temp, os.O_RDONLY)  # as the other namespace's writer holds it
    fcntl.flock(holder, fcntl.LOCK_EX)
    assert not outputs.is_debris(temp) and outputs.remove_debris(tmp_path) == []
    os.close(holder)
    assert outputs.is_debris(temp) and outputs.remove_debris(tmp_path) == [temp]
    # and this process's own temporary files carry the lock until released
    mine = outputs.reserve_temp(tmp_path / "y.rrd")
    probe = os.open(mine, os.O_RDONLY)
    with pytest.raises(BlockingIOError):
        fcntl.flock(probe, fcntl.LOCK_EX | fcntl.LOCK_NB)
    outputs.release_temp(mine)
    fcntl.flock(probe, fcntl.LOCK_EX | fcntl.LOCK_NB)
    os.close(probe)


def test_deferred_stop_handles_the_three_signals_alike():
    before = {s: signal.getsignal(s) for s in exits.STOP_SIGNALS}
    for signum in exits.STOP_SIGNALS:
        with DeferredStop() as stop:
            os.kill(os.getpid(), signum)
            assert stop.signum == signum  # noted, nothing raised yet
            with pytest.raises(Interrupted) as info:
                stop(None, None)  # the next frame boundary
            assert info.value.exit_code == 128 + signum
            with pytest.raises(Interrupted):  # a second signal stops at once
                os.kill(os.getpid(), signum)
    assert {s: signal.getsignal(s) for s in exits.STOP_SIGNALS} == before
    with DeferredStop(at_once=True), pytest.raises(Interrupted):
        os.kill(os.getpid(), signal.SIGTERM)


def test_a_second_signal_waits_while_the_files_are_written(capsys):
    with DeferredStop() as stop:
        stop(None, None)  # a frame was tracked: there is something to keep
        with stop.writing("out.rrd and m.json"):
            os.kill(os.getpid(), signal.SIGTERM)  # the first: noted, and told why it waits
            assert stop.signum == signal.SIGTERM
            assert capsys.readouterr().err == (
                "stopping: still writing out.rrd and m.json, which keeps every frame tracked; "
                "SIGTERM again stops at once and loses it\n"
            )
            with pytest.raises(Interrupted) as info:  # the next one stops at once
                os.kill(os.getpid(), signal.SIGINT)
            assert info.value.exit_code == 143  # the first signal's status
    with DeferredStop() as stop:
        stop(None, None)
        os.kill(os.getpid(), signal.SIGINT)  # during the frames: noted, nothing said
        assert capsys.readouterr().err == ""
        with stop.writing("out.rrd"):
            os.kill(os.getpid(), signal.SIGINT)  # the second waits for the file
            assert "Ctrl-C again stops at once" in capsys.readouterr().err
            with stop.tracking(), pytest.raises(Interrupted):  # inside a frame loop: at once
                os.kill(os.getpid(), signal.SIGINT)
            with pytest.raises(Interrupted):  # and the third, after the wait was told
                os.kill(os.getpid(), signal.SIGINT)
    with DeferredStop() as stop, stop.writing(""):  # nothing to write: nothing waits
        stop(None, None)
        os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(Interrupted):
            os.kill(os.getpid(), signal.SIGINT)
    # before the first frame nothing is tracked, so nothing waits: the recording is not
    # being written, whatever the block says (record's setup before its first frame)
    with DeferredStop() as stop, stop.writing("out.rrd"):
        os.kill(os.getpid(), signal.SIGINT)
        assert capsys.readouterr().err == ""
        with pytest.raises(Interrupted):
            os.kill(os.getpid(), signal.SIGINT)


@pytest.mark.parametrize(
    "command, said",
    [
        ("record", "interrupted after 0 frames; nothing written"),
        ("track", "interrupted after 0 frames"),
    ],
)
def test_a_signal_during_the_background_pass_stops_it_at_once(
    make_clip, tmp_path, monkeypatch, command, said
):
    """Nothing is tracked before the first frame, so Ctrl-C there stops at once: the pass's
    workers stop at their next frame instead of decoding the rest (seconds on 1080p)."""
    from jcmm_viz.clip import Clip

    clip = make_clip(40)  # its root moves: the foreground cue learns a background first
    real = Clip.sampled_frames
    decoded = []

    def sampled_then_signalled(self, v, indices):
        for i, item in enumerate(real(self, v, indices)):
            if i == 2:
                os.kill(os.getpid(), signal.SIGTERM)
            if i >= 2:
                time.sleep(0.02)  # time enough for the main thread to be told
            decoded.append(item[0])
            yield item

    monkeypatch.setattr(Clip, "sampled_frames", sampled_then_signalled)
    out = tmp_path / "out.rrd"
    args = [clip.video, "-o", out] if command == "record" else ["track", clip.video]
    result = invoke(*args, "-n", "8")
    assert result.exit_code == 143, result.output
    assert result.output.strip().splitlines()[-1] == said
    assert 3 <= len(decoded) < 10  # of the 40 the pass decodes (and keeps for tracking)
    assert not out.exists() and dot_files(tmp_path) == []


def test_a_signal_noted_before_the_pass_stops_on_entering_it(capsys):
    with DeferredStop() as stop:
        os.kill(os.getpid(), signal.SIGHUP)  # noted: no frame boundary yet
        with pytest.raises(SystemExit) as info, stop.preparing("interrupted after 0 frames"):
            raise AssertionError("not reached")
        assert info.value.code == 129
    assert capsys.readouterr().err == "interrupted after 0 frames\n"


def _signal_before(monkeypatch, owner, name, signum, times=1):
    """Make ``owner.name`` send ``signum`` to this process ``times`` times on its first call,
    before doing its work."""
    real = getattr(owner, name)
    calls = []

    def patched(*args, **kwargs):
        if not calls:
            calls.append(1)
            for _ in range(times):
                os.kill(os.getpid(), signum)
        return real(*args, **kwargs)

    monkeypatch.setattr(owner, name, patched)


def test_ctrl_c_twice_keeps_the_recording_and_the_metrics(make_clip, tmp_path, monkeypatch):
    """People press Ctrl-C twice: the first stops at a frame boundary, the second lands while
    the recording is closed. The recording still holds every frame tracked."""
    import jcmm_viz.pipeline as pipeline

    clip = make_clip(frames=8)
    _kill_self_after(pipeline, "track", monkeypatch, signal.SIGINT)
    _signal_before(monkeypatch, Recording, "close", signal.SIGINT)
    out, metrics = tmp_path / "out.rrd", tmp_path / "m.json"
    result = invoke(clip.video, "-n", "8", "--no-video", "-o", out, "--metrics", metrics)
    assert result.exit_code == 130, result.output
    assert (
        f"stopping: still writing {out} and {metrics}, which keeps every frame tracked; "
        "Ctrl-C again stops at once and loses it"
    ) in result.output
    assert result.output.strip().splitlines()[-1] == (
        f"interrupted after 2 frames; wrote {out} and {metrics}"
    )
    verify(out)
    assert frames_of(out) == [0, 1]
    assert "Interrupted after 2 frames** (Ctrl-C)" in summary_of(out)
    assert json.loads(metrics.read_text())["frames"] == 2
    assert dot_files(tmp_path) == []


def test_a_third_signal_stops_at_once_and_keeps_the_older_file(make_clip, tmp_path, monkeypatch):
    import jcmm_viz.pipeline as pipeline

    clip = make_clip(frames=8)
    _kill_self_after(pipeline, "track", monkeypatch, signal.SIGINT)
    _signal_before(monkeypatch, Recording, "close", signal.SIGINT, times=2)
    out = tmp_path / "out.rrd"
    out.write_bytes(b"an older recording")
    result = invoke(clip.video, "-n", "8", "--no-video", "-o", out)
    assert result.exit_code == 130, result.output
    assert "Ctrl-C again stops at once and loses it" in result.output
    assert result.output.strip().splitlines()[-1] == (
        "interrupted before the recording was complete: nothing written"
    )
    assert out.read_bytes() == b"an older recording"


def test_track_writes_its_metrics_through_a_second_signal(make_clip, tmp_path, monkeypatch):
    import jcmm_viz.cli.track as track_command
    import jcmm_viz.pipeline as pipeline

    clip = make_clip(frames=8)
    _kill_self_after(pipeline, "track", monkeypatch, signal.SIGTERM, after=3)
    _signal_before(monkeypatch, track_command, "write_metrics", signal.SIGTERM)
    metrics, rows = tmp_path / "m.json", tmp_path / "t.csv"
    result = invoke("track", clip.video, "-n", "8", "--metrics", metrics, "--trajectory", rows)
    assert result.exit_code == 143, result.output
    assert f"still writing {metrics} and {rows}," in result.output
    assert result.output.strip().splitlines()[-1] == "interrupted after 3 frames"
    assert json.loads(metrics.read_text())["frames"] == 3
    frames = [line.split(",")[0] for line in rows.read_text().splitlines()[1:]]
    assert frames == [str(f) for f in range(3) for _ in range(3)]  # three joints a frame


def _kill_self_after(module, name, monkeypatch, signum, after=2):
    """Make ``module.name`` (a generator function) send ``signum`` to this process after
    ``after`` items."""
    real = getattr(module, name)

    def patched(*args, **kwargs):
        for i, item in enumerate(real(*args, **kwargs)):
            if i == after:
                os.kill(os.getpid(), signum)
            yield item

    monkeypatch.setattr(module, name, patched)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_track_stops_at_a_frame_boundary_on_a_signal(make_clip, tmp_path, monkeypatch, signum):
    import jcmm_viz.pipeline as pipeline

    clip = make_clip(frames=8)
    _kill_self_after(pipeline, "track", monkeypatch, signum)
    metrics = tmp_path / "m.json"
    result = CliRunner().invoke(
        cli, ["track", str(clip.video), "-n", "8", "--metrics", str(metrics)]
    )
    assert result.exit_code == exits.interrupted(signum), result.output
    assert result.output.strip().splitlines()[-1] == "interrupted after 2 frames"
    assert '"frames": 2' in metrics.read_text()


def test_track_keeps_what_it_tracked_when_an_error_stops_it(make_clip, tmp_path, monkeypatch):
    import jcmm_viz.pipeline as pipeline
    from jcmm_viz.errors import TrackingError

    real = pipeline.track

    def failing(*args, **kwargs):
        for i, item in enumerate(real(*args, **kwargs)):
            if i == 3:
                raise TrackingError("the estimate of right_wrist became non-finite at frame 3")
            yield item

    monkeypatch.setattr(pipeline, "track", failing)
    clip = make_clip(frames=8)
    metrics = tmp_path / "m.json"
    result = invoke("track", clip.video, "-n", "8", "--metrics", metrics)
    assert result.exit_code == exits.BAD_DATA
    assert "right_wrist" in result.output and "frames=3" in result.output  # the table
    assert result.output.strip().splitlines()[-1] == (
        "Error: the estimate of right_wrist became non-finite at frame 3 "
        f"(stopped after 3 frames; wrote {metrics})"
    )
    document = json.loads(metrics.read_text())
    assert document["frames"] == 3 and document["interrupted"] == "TrackingError"


def test_bench_and_synth_stop_on_a_signal_and_write_nothing(make_clip, tmp_path, monkeypatch):
    import jcmm_viz.bench as bench
    import jcmm_viz.synth as synth

    _kill_self_after(synth, "_render", monkeypatch, signal.SIGTERM)
    out = tmp_path / "synth"
    result = invoke("synth", out, "--frames", "10")
    assert result.exit_code == 143, result.output
    assert result.output.strip() == "interrupted: nothing written"
    assert list(out.iterdir()) == []  # write_clip removed its temporary files

    def interrupted_tasks(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGHUP)
        raise AssertionError("not stopped")

    monkeypatch.setattr(bench, "run_tasks", interrupted_tasks)
    clip = make_clip()
    result = invoke("bench", clip.video, "-n", "4", "--out", tmp_path / "bench")
    assert result.exit_code == 129, result.output
    assert result.output.strip() == "interrupted: nothing written"
    assert not (tmp_path / "bench").exists()


# ---------------------------------------------------------------------------------------------
# One table of exit codes


def test_the_exit_code_table_is_documented_once_and_matches_the_constants():
    text = (ROOT / "docs" / "recording.md").read_text()
    rows = dict(re.findall(r"^\| `([0-9 /]+)` \| (.+?) \|$", text, re.M))
    assert rows.keys() == {"0", "1", "2", "3", "129 / 130 / 143"}, rows
    assert (exits.DONE, exits.BAD_DATA, exits.USAGE, exits.TRACKING_LOST) == (0, 1, 2, 3)
    assert sorted(exits.INTERRUPTED.values()) == [129, 130, 143]
    assert exits.interrupted(signal.SIGTERM) == 143 and exits.interrupted(signal.SIGHUP) == 129


@pytest.mark.parametrize("command", ["track", "record", "bench", "synth"])
def test_exit_codes_in_every_command(make_clip, tmp_path, monkeypatch, command):
    """0 done, 1 bad data, 2 bad usage; the interrupted codes are the signal tests above
    (bench's 0: tests/test_bench.py)."""
    clip = make_clip(frames=4)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    out = tmp_path / "out"
    quick = ["-n", "4", "--frames", "0:3"]
    cases = {
        "track": {
            exits.DONE: ["track", clip.video, "--metrics", out, *quick],
            exits.BAD_DATA: ["track", clip.video, "--sidecar", bad],
            exits.USAGE: ["track", clip.video, "--particles", "0"],
        },
        "record": {
            exits.DONE: [clip.video, "-o", out, *quick],
            exits.BAD_DATA: [clip.video, "--sidecar", bad],
            exits.USAGE: [clip.video, "--particles", "0"],
        },
        "bench": {
            exits.BAD_DATA: ["bench", clip.video, bad, "--out", out],
            exits.USAGE: ["bench", clip.video, "--particles", "0", "--out", out],
        },
        "synth": {
            exits.DONE: ["synth", out, "--frames", "3"],
            exits.USAGE: ["synth", out, "--frames", "2"],
            exits.BAD_DATA: ["synth", out, "--frames", "3"],
        },
    }[command]
    for code, args in cases.items():
        if command == "synth" and code == exits.BAD_DATA:
            import jcmm_viz.synth as synth
            from jcmm_viz.errors import ClipError

            def bad_data(*args, **kwargs):
                raise ClipError("motion.bvh", "the wrist leaves the camera's view at frame 2")

            monkeypatch.setattr(synth, "write_clip", bad_data)
        result = invoke(*args)
        assert result.exit_code == code, (args, result.output)


# ---------------------------------------------------------------------------------------------
# FFmpeg's own log lines stay off the terminal


def test_a_damaged_video_gives_one_line_on_stderr(make_clip):
    clip = make_clip(frames=20)
    data = bytearray(clip.video.read_bytes())
    frame10 = [m.start() for m in re.finditer(b"\xff\xd8", data)][10]
    for i in range(frame10 + 150, frame10 + 400, 5):  # FFmpeg: "huffman table decode error"
        data[i] = 0xFF
    clip.video.write_bytes(bytes(data))
    done = subprocess.run(
        [sys.executable, "-m", "jcmm_viz.cli.main", "track", clip.video, "-n", "5"],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=120,
    )
    assert done.returncode == exits.BAD_DATA
    assert done.stderr.splitlines() == [
        f"Error: {clip.video}: frame 10 cannot be decoded but later frames can: the video is "
        "damaged"
    ]


def test_a_background_or_a_cal_file_is_never_an_output(make_clip, tmp_path):
    """Not only the video and the sidecar: a view's background (and a hard link to it) and
    the .cal of --camera are inputs too, refused as -o / --metrics before any work."""
    from conftest import two_view_sidecar
    from test_clip2 import cal_text

    from jcmm_viz.clip import load_clip

    files = make_clip()
    background = tmp_path / "bg.png"
    assert cv2.imwrite(str(background), np.full((CLIP_SIZE[1], CLIP_SIZE[0], 3), 90, np.uint8))
    sidecar = two_view_sidecar(files, tmp_path, second={"background": "bg.png"})
    hard = tmp_path / "also_bg.rrd"
    os.link(background, hard)
    data = background.read_bytes()
    for target, which in ((background, ""), (hard, f" ({background})")):
        line = one_error(invoke(sidecar, "-o", target, *QUICK), exits.USAGE)
        assert line == (
            f"Error: --output {target}: is an input of this run{which}; choose another path"
        )
    assert background.read_bytes() == data
    cal = tmp_path / "cam.cal"
    cal.write_text(cal_text(load_clip(files.video).camera))
    text = cal.read_text()
    line = one_error(
        invoke("track", files.video, "--camera", cal, "--metrics", cal, *QUICK), exits.USAGE
    )
    assert f"--metrics {cal}: is an input of this run" in line
    assert cal.read_text() == text
    assert dot_files(tmp_path) == []


def test_a_humaneva_trials_own_files_are_never_outputs(tree, tmp_path):
    """A trial read in place reads its .cal, .ofs and background files: none may be -o."""
    trial = tree.copy(tmp_path)
    calibration = trial.subject / "Calibration_Data" / "C1.cal"
    targets = [calibration, trial.ofs("C1"), trial.background("C1")]
    assert all(target.exists() for target in targets)
    for target in targets:
        data = target.read_bytes()
        result = invoke(trial.video("C1"), "-o", target, *QUICK)
        assert result.exit_code == exits.USAGE and "Traceback" not in result.output
        lines = result.output.strip().splitlines()  # the trial's notes, then the one error
        assert lines[-1] == (
            f"Error: --output {target}: is an input of this run; choose another path"
        )
        assert all(line.startswith("note: ") for line in lines[:-1])
        assert target.read_bytes() == data
