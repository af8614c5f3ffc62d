"""``jcmm-viz CLIP``: the record command, end to end."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rerun as rr
from click.testing import CliRunner

from jcmm_viz.cli.main import cli
from jcmm_viz.synth import write_clip

FRAMES = 240  # long enough to be stopped part-way (after the first 64-frame send)
QUICK = ["-n", "8", "--frames", "0:5"]


def rerun_binary() -> str:
    return str((Path(rr.__file__).parent.parent / "rerun_cli" / "rerun").resolve())


def verify(path: Path) -> None:
    proc = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr


def frames_of(path: Path, entity: str) -> list[int]:
    store = rr.chunk.RrdReader(str(path)).store().stream().collect()
    table = store.reader(index="frame", contents=entity).to_arrow_table()
    return sorted(table.column("frame").to_pylist())


def fail_at_frame_3(monkeypatch, error: BaseException) -> None:
    """Make the pipeline's frame loop raise ``error`` when it reaches the fourth frame."""
    import jcmm_viz.pipeline as pipeline

    real_track = pipeline.track

    def failing_track(*args, **kwargs):
        for i, item in enumerate(real_track(*args, **kwargs)):
            if i == 3:
                raise error
            yield item

    monkeypatch.setattr(pipeline, "track", failing_track)


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bundle")
    write_clip(out, frames=FRAMES, seed=1, name="walk")
    return out


@pytest.fixture
def clip(clip_dir, tmp_path) -> Path:
    """A private copy of the bundle (the recording is written beside it)."""
    for name in ("walk.avi", "walk.json"):
        (tmp_path / name).write_bytes((clip_dir / name).read_bytes())
    return tmp_path / "walk.avi"


def invoke(*args: str):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_records_beside_the_clip(clip):
    result = invoke(str(clip), *QUICK)
    assert result.exit_code == 0, result.output
    rrd = clip.with_suffix(".rrd")
    assert f"wrote {rrd}" in result.output
    assert "right_wrist" in result.output and "Mean" in result.output  # the table
    verify(rrd)
    assert frames_of(rrd, "/world/particles/right_wrist") == [0, 1, 2, 3, 4]
    assert [p.name for p in clip.parent.iterdir() if p.name.startswith(".")] == []


def test_output_option_replaces_an_existing_file(clip, tmp_path):
    out = tmp_path / "sub" / "mine.rrd"
    out.parent.mkdir()
    out.write_bytes(b"old")
    result = invoke(str(clip), "-o", str(out), "--no-video", "--seed", "2", *QUICK)
    assert result.exit_code == 0, result.output
    verify(out)
    assert frames_of(out, "/world/estimate") == [0, 1, 2, 3, 4]
    assert not clip.with_suffix(".rrd").exists()
    store = rr.chunk.RrdReader(str(out)).store().stream().collect()
    names = store.reader(index="frame", contents="/world/camera/**").to_arrow_table().schema.names
    assert not any("EncodedImage" in n for n in names)
    props = store.reader(index=None, contents="/__properties/**").to_arrow_table().to_pylist()[0]
    assert props["property:tracker:seed"] == [2] and props["property:tracker:particles"] == [8]


@pytest.mark.parametrize("where", ["missing_dir", "under_a_file", "a_directory"])
def test_unwritable_output_is_one_line(clip, tmp_path, where):
    target = {
        "missing_dir": tmp_path / "nope" / "x.rrd",
        "under_a_file": clip / "x.rrd",
        "a_directory": tmp_path,
    }[where]
    result = CliRunner().invoke(cli, [str(clip), "-o", str(target), *QUICK])
    assert result.exit_code != 0
    assert isinstance(result.exception, SystemExit)
    text = result.output.strip()
    assert "Traceback" not in text
    assert len(text.splitlines()) == 1 and str(target) in text, text


def test_bad_connect_url_is_one_line(clip):
    result = CliRunner().invoke(cli, [str(clip), "--connect", "nowhere", *QUICK])
    assert result.exit_code != 0 and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not clip.with_suffix(".rrd").exists()


def test_compare_has_both_roots(clip):
    result = invoke(str(clip), "--compare", "-n", "6", "--frames", "0:4")
    assert result.exit_code == 0, result.output
    assert "[jcmm/]" in result.output and "[spf/]" in result.output
    rrd = clip.with_suffix(".rrd")
    verify(rrd)
    store = rr.chunk.RrdReader(str(rrd)).store().stream().collect()
    paths = store.schema().entity_paths()
    for root in ("jcmm", "spf"):
        assert f"/{root}/world/particles/right_elbow" in paths
        assert f"/{root}/summary" in paths
    assert frames_of(rrd, "/spf/world/particles/right_elbow") == [0, 1, 2, 3]
    assert frames_of(rrd, "/world/camera/image/video") == [0, 1, 2, 3]
    assert "/world/ground_truth" in paths and "/jcmm/world/ground_truth" not in paths


def test_compare_refuses_an_algorithm(clip):
    result = CliRunner().invoke(cli, [str(clip), "--compare", "--algorithm", "spf", *QUICK])
    assert result.exit_code == 2 and "--compare" in result.output


def test_ctrl_c_part_way_leaves_a_valid_recording(clip):
    out = clip.parent / "stopped.rrd"
    out.write_bytes(b"an older recording")
    cmd = [sys.executable, "-m", "jcmm_viz.cli.main", str(clip), "-o", str(out), "-n", "150"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 40
        # wait for the temporary file to hold a few frames (it grows as batches are sent)
        while time.monotonic() < deadline and proc.poll() is None:
            temps = [p for p in clip.parent.iterdir() if p.name.startswith(".stopped.rrd.")]
            if temps and temps[0].stat().st_size > 400_000:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        assert out.read_bytes() == b"an older recording"
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=40)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    last = stderr.strip().splitlines()[-1]
    match = re.fullmatch(r"interrupted after (\d+) frames; wrote (.+)", last)
    assert match, stderr
    n = int(match.group(1))
    assert 0 < n < FRAMES and match.group(2) == str(out)
    assert "Traceback" not in stderr
    verify(out)
    frames = frames_of(out, "/world/particles/right_wrist")
    assert frames == list(range(n))
    assert frames_of(out, "/world/camera/image/video") == list(range(n))
    store = rr.chunk.RrdReader(str(out)).store().stream().collect()
    text = (
        store.reader(index=None, contents="/summary")
        .to_arrow_table()
        .to_pylist()[0]["/summary:TextDocument:text"][0]
    )
    assert f"Interrupted after {n} frames" in text
    assert [p for p in os.listdir(clip.parent) if p.startswith(".")] == []


def test_error_part_way_is_one_line_and_keeps_the_frames(clip, monkeypatch):
    """A library error after 3 frames: one line, exit 1, a valid file with those frames."""
    from jcmm_viz.errors import TrackingError

    fail_at_frame_3(
        monkeypatch, TrackingError("the estimate of right_wrist became non-finite at frame 3")
    )
    result = CliRunner().invoke(cli, [str(clip), *QUICK])
    assert result.exit_code == 1
    rrd = clip.with_suffix(".rrd")
    last = result.output.strip().splitlines()[-1]
    assert last == (
        "Error: the estimate of right_wrist became non-finite at frame 3 "
        f"(stopped after 3 frames; wrote {rrd})"
    )
    assert "Traceback" not in result.output
    verify(rrd)
    assert frames_of(rrd, "/world/particles/right_wrist") == [0, 1, 2]


def test_metrics_are_what_track_writes(clip, tmp_path):
    """`record --metrics` writes the document `track --metrics` writes for the same run."""
    import json

    recorded, tracked = tmp_path / "recorded.json", tmp_path / "tracked.json"
    result = invoke(str(clip), "--metrics", str(recorded), "--seed", "4", *QUICK)
    assert result.exit_code == 0, result.output
    assert f"wrote {recorded}" in result.output
    assert (
        invoke("track", str(clip), "--metrics", str(tracked), "--seed", "4", *QUICK).exit_code == 0
    )
    ours, theirs = json.loads(recorded.read_text()), json.loads(tracked.read_text())
    for timing in ("ms_per_frame", "background_s"):
        ours.pop(timing), theirs.pop(timing)
    assert ours == theirs
    assert ours["frames"] == 5 and ours["clip"] == "walk.avi" and ours["seed"] == 4
    assert ours["per_joint"]["right_wrist"]["mean_3d"] > 0


def test_compare_metrics_have_one_document_per_algorithm(clip, tmp_path):
    import json

    out = tmp_path / "both.json"
    result = invoke(str(clip), "--compare", "-n", "6", "--frames", "0:4", "--metrics", str(out))
    assert result.exit_code == 0, result.output
    document = json.loads(out.read_text())
    assert sorted(document) == ["jcmm", "spf"]
    assert [document[root]["algorithm"] for root in ("jcmm", "spf")] == ["jcmm", "spf"]
    assert document["spf"]["frames"] == 4 and "right_elbow" in document["spf"]["per_joint"]


def test_metrics_clashing_with_the_recording_is_refused_before_work(clip):
    rrd = clip.with_suffix(".rrd")
    result = CliRunner().invoke(cli, [str(clip), "--metrics", str(rrd), *QUICK])
    assert result.exit_code != 0 and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1 and str(rrd) in result.output
    assert not rrd.exists()


def test_error_part_way_still_writes_the_metrics(clip, tmp_path, monkeypatch):
    import json

    from jcmm_viz.errors import TrackingError

    fail_at_frame_3(
        monkeypatch, TrackingError("the estimate of right_wrist became non-finite at frame 3")
    )
    out = tmp_path / "m.json"
    result = CliRunner().invoke(cli, [str(clip), "--metrics", str(out), *QUICK])
    assert result.exit_code == 1
    rrd = clip.with_suffix(".rrd")
    assert result.output.strip().splitlines()[-1] == (
        "Error: the estimate of right_wrist became non-finite at frame 3 "
        f"(stopped after 3 frames; wrote {rrd} and {out})"
    )
    document = json.loads(out.read_text())
    assert document["frames"] == 3 and document["interrupted"] == "TrackingError"


def test_a_disk_filling_up_stops_the_run_with_a_whole_recording(clip, monkeypatch):
    """The disk has room for one batch and no more: the run stops at the next frame with
    one line, and the file is whole (verified) with every frame processed in it."""
    import jcmm_viz.recording as recording

    monkeypatch.setattr(recording, "_free_bytes", lambda folder: 2 * 2**20)
    result = CliRunner().invoke(cli, [str(clip), "-n", "8", "--frames", "0:100"])
    assert result.exit_code == 1 and "Traceback" not in result.output
    rrd = clip.with_suffix(".rrd")
    last = result.output.strip().splitlines()[-1]
    assert re.fullmatch(
        rf"Error: {re.escape(str(rrd))}: the disk is nearly full \(2\.0 MiB free, the next "
        rf"frames need about [0-9.]+ MiB\), so the recording stops here \(stopped after "
        rf"64 frames; wrote {re.escape(str(rrd))}\)",
        last,
    ), last
    verify(rrd)
    assert frames_of(rrd, "/world/estimate") == list(range(64))


def test_a_recording_cut_short_is_removed_and_said(clip, monkeypatch):
    """A file the writer could not finish (no footer: the disk filled under it) is not
    renamed into place: one line says so, the old target stays, no temporary file is left."""
    import jcmm_viz.recording as recording

    rrd = clip.with_suffix(".rrd")
    rrd.write_bytes(b"the recording from before")
    monkeypatch.setattr(recording, "_has_footer", lambda path: False)
    monkeypatch.setattr(recording, "_free_bytes", lambda folder: 0)  # at close: full
    monkeypatch.setattr(recording.Recording, "check_room", lambda self, needed: None)
    result = CliRunner().invoke(cli, [str(clip), *QUICK])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert result.output.strip().splitlines()[-1] == (
        f"Error: {rrd}: cannot write the recording (no space left on the device); "
        "5 frames tracked, none kept"
    )
    assert "right_wrist" in result.output  # the table of what was tracked
    assert rrd.read_bytes() == b"the recording from before"
    assert [p.name for p in clip.parent.iterdir() if p.name.startswith(".")] == []


@pytest.mark.skipif(
    not (Path("/dev/full").exists() and Path("/dev/full").is_char_device()),
    reason="needs /dev/full, a character device",
)
def test_a_device_that_takes_nothing_is_one_line(clip):
    result = CliRunner().invoke(cli, [str(clip), "-o", "/dev/full", *QUICK])
    assert result.exit_code == 1 and "Traceback" not in result.output
    text = result.output.strip()
    assert len(text.splitlines()) == 1, text
    assert text.startswith("Error: /dev/full: cannot write the recording (") and "space" in text
    assert Path("/dev/full").is_char_device()


def test_our_recordings_end_with_the_footer_the_check_expects(clip):
    """The footer check reads Rerun 0.41's layout: a recording of ours must pass it, and the
    same bytes cut short must not (a Rerun upgrade that moves the footer fails here)."""
    from jcmm_viz.recording import _has_footer

    assert invoke(str(clip), *QUICK).exit_code == 0
    rrd = clip.with_suffix(".rrd")
    assert _has_footer(rrd)
    cut = clip.parent / "cut.rrd"
    cut.write_bytes(rrd.read_bytes()[:-100])
    assert not _has_footer(cut)


@pytest.mark.parametrize("command", ["record", "track"])
def test_a_bug_part_way_keeps_every_frame_and_says_it_is_one(clip, tmp_path, monkeypatch, command):
    """An exception that is not the library's (a bug) stops the run like an error: the
    table, --metrics and the recording with the frames tracked, then one line naming it."""
    import json

    fail_at_frame_3(monkeypatch, ZeroDivisionError("float division by zero"))
    monkeypatch.delenv("JCMM_VIZ_TRACEBACK", raising=False)
    metrics = tmp_path / "m.json"
    args = [str(clip), *QUICK, "--metrics", str(metrics)]
    result = CliRunner().invoke(cli, ["track", *args] if command == "track" else args)
    assert result.exit_code == 1 and "Traceback" not in result.output
    rrd = clip.with_suffix(".rrd")
    wrote = f"wrote {rrd} and {metrics}" if command == "record" else f"wrote {metrics}"
    assert result.output.strip().splitlines()[-1] == (
        "Error: internal error: ZeroDivisionError: float division by zero (a bug: please "
        "report it with the recording, docs/bug-reports.md; JCMM_VIZ_TRACEBACK=1 shows "
        f"where) (stopped after 3 frames; {wrote})"
    )
    assert "right_wrist" in result.output  # the table
    assert json.loads(metrics.read_text())["interrupted"] == "ZeroDivisionError"
    if command == "record":
        verify(rrd)
        assert frames_of(rrd, "/world/particles/right_wrist") == [0, 1, 2]


def test_a_sidecars_synth_block_cannot_unlog_the_tracker_configuration(clip):
    """The synth block is the sidecar's: keys named as the configuration's with other
    types (a string seed, an int preset) are kept apart, so replay still finds them."""
    import json

    from jcmm_viz.rrd import open_recording

    sidecar = clip.with_suffix(".json")
    data = json.loads(sidecar.read_text())
    data["synth"].update(seed="x", preset=3, particles="many")
    sidecar.write_text(json.dumps(data))
    assert invoke(str(clip), *QUICK, "--seed", "5").exit_code == 0
    rrd = clip.with_suffix(".rrd")
    recorded = open_recording(rrd)
    assert recorded.runs[0].tracker["seed"] == 5 and recorded.runs[0].tracker["particles"] == 8
    assert recorded.synth["seed"] == "x" and recorded.synth["preset"] == 3
    replayed = invoke("replay", str(rrd))
    assert replayed.exit_code == 0 and "identical" in replayed.output, replayed.output


def test_joint_names_are_escaped_in_entity_paths(clip):
    """A joint named with a backslash or a space (a sidecar may) gets its own entities, as
    escaped path parts, and the readers find them by the name: before, 'a\\\\b' and 'ab'
    shared theirs."""
    import json

    from jcmm_viz.rrd import open_recording

    sidecar = clip.with_suffix(".json")
    data = json.loads(sidecar.read_text())
    data["joints"] = ["ab", "a\\b", "right wrist"]
    data["parents"] = [None, "ab", "a\\b"]
    sidecar.write_text(json.dumps(data))
    result = invoke(str(clip), *QUICK)
    assert result.exit_code == 0, result.output
    rrd = clip.with_suffix(".rrd")
    store = rr.chunk.RrdReader(str(rrd)).store().stream().collect()
    paths = store.schema().entity_paths()
    assert {"/world/particles/a\\\\b", "/world/particles/right\\ wrist"} <= set(paths)
    assert "/metrics/error/a\\\\b" in paths and "/metrics/error/ab" in paths
    recorded = open_recording(rrd)
    for joint in ("a\\b", "right wrist"):
        frames, errors = recorded.errors_3d("", joint)
        assert frames == [0, 1, 2, 3, 4] and errors[0] == 0.0
    assert set(recorded.components("", "right wrist", 3)) == {"colour"}


@pytest.mark.parametrize(
    "block", [{"seed": 0, "noise": None, "frames": 30}, {"seed": "x", "noise": 2, "frames": 5}]
)
def test_inspect_reads_a_synth_block_it_did_not_write(clip, block):
    """A sidecar's synth block of other types: inspect shows no regenerate line rather than
    a traceback, in text and JSON."""
    import json

    sidecar = clip.with_suffix(".json")
    data = json.loads(sidecar.read_text())
    data["synth"] = block
    sidecar.write_text(json.dumps(data))
    assert invoke(str(clip), *QUICK).exit_code == 0
    rrd = clip.with_suffix(".rrd")
    text = CliRunner().invoke(cli, ["inspect", str(rrd)])
    assert text.exit_code == 0 and "regenerate" not in text.output, text.output
    as_json = CliRunner().invoke(cli, ["inspect", str(rrd), "--json"])
    assert as_json.exit_code == 0 and json.loads(as_json.output)["regenerate"] is None


def test_a_bug_before_the_frame_loop_is_one_line(clip, monkeypatch):
    """Outside the frame loop (the background pass) a bug is the same one line, no
    traceback, and nothing written."""
    import jcmm_viz.pipeline as pipeline

    def broken(*args, **kwargs):
        raise KeyError("views")

    monkeypatch.setattr(pipeline, "timed_background_pass", broken)
    monkeypatch.delenv("JCMM_VIZ_TRACEBACK", raising=False)
    result = CliRunner().invoke(cli, [str(clip), *QUICK])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert result.output.strip().splitlines() == [
        "Error: internal error: KeyError: 'views' (a bug: please report it with the "
        "recording, docs/bug-reports.md; JCMM_VIZ_TRACEBACK=1 shows where)"
    ]
    assert not clip.with_suffix(".rrd").exists()


def test_inspect_and_replay_turn_a_bug_into_one_line(clip, monkeypatch):
    import jcmm_viz.cli.inspect as inspecting
    import jcmm_viz.cli.replay as replaying

    assert invoke(str(clip), *QUICK).exit_code == 0
    rrd = clip.with_suffix(".rrd")

    def broken(*args, **kwargs):
        raise IndexError("list index out of range")

    monkeypatch.delenv("JCMM_VIZ_TRACEBACK", raising=False)
    monkeypatch.setattr(inspecting, "describe", broken)
    monkeypatch.setattr(replaying, "compare_run", broken)
    line = (
        "Error: internal error: IndexError: list index out of range (a bug: please report it "
        "with the recording, docs/bug-reports.md; JCMM_VIZ_TRACEBACK=1 shows where)"
    )
    for command in ("inspect", "replay"):
        result = CliRunner().invoke(cli, [command, str(rrd)])
        assert result.exit_code == 1 and "Traceback" not in result.output
        assert result.output.strip().splitlines()[-1] == line


def test_inspect_says_cannot_read_for_a_series_it_cannot_read(clip, monkeypatch):
    import jcmm_viz.cli.inspect as inspecting
    from jcmm_viz.rrd import RecordingReadError

    assert invoke(str(clip), *QUICK).exit_code == 0
    rrd = clip.with_suffix(".rrd")

    def damaged(*args, **kwargs):
        raise RecordingReadError(f"{rrd}: cannot read /metrics/error/right_wrist")

    monkeypatch.setattr(inspecting, "describe", damaged)
    result = CliRunner().invoke(cli, ["inspect", str(rrd)])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert result.output.strip().splitlines()[-1] == (
        f"Error: {rrd}: cannot read /metrics/error/right_wrist"
    )


@pytest.mark.parametrize("command", ["track", "record"])
def test_spf_is_counted_with_a_moving_root_tracked(make_clip, tmp_path, command):
    """A clip whose root moves tracks it (K = 3, not 2): SPF's N^K was checked with the root
    held, passed, and `record --compare` stopped at SPF's start after JCMMPF's whole run.
    Now it is refused before anything is read or written."""
    clip = make_clip(8)  # its root drifts 10 mm a frame: past the bound at frame 6
    out = tmp_path / "out.rrd"
    args = ["-n", "10", "--max-combinations", "500"]  # 10^2 = 100 fits, 10^3 = 1000 does not
    if command == "track":
        args = ["track", str(clip.video), "--algorithm", "spf", *args]
    else:
        args = ["record", str(clip.video), "--compare", "-o", str(out), *args]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2, result.output
    assert "SPF needs 10^3 = 1000 combinations, over the limit of 500" in result.output
    assert not out.exists()
    held = CliRunner().invoke(cli, [*args, "--track-moving-root", "off"])
    assert held.exit_code == 0, held.output  # with the root held, 10^2 fits
