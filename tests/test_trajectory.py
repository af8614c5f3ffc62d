"""The per-frame CSV (``--trajectory``), ``--fail-on-lost`` and what ``track`` prints without
ground truth, from the library and from the command line."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from jcmm_viz.cli.main import cli
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.lost import LostDetector
from jcmm_viz.pipeline import run
from jcmm_viz.synth import write_clip
from jcmm_viz.trajectory import HEADER, TrajectoryError, TrajectoryWriter

FRAMES = 12
N = 20
JOINTS = ["right_shoulder", "right_elbow", "right_wrist"]
HEADER_LINE = "frame,joint,x_mm,y_mm,z_mm,u_px,v_px,error_mm,ess,lost,lost_reason"


@pytest.fixture(scope="module")
def bundle(tmp_path_factory) -> Path:
    video, _ = write_clip(tmp_path_factory.mktemp("traj"), frames=FRAMES, seed=3, motion="frontal")
    return video


@pytest.fixture
def no_later_truth(bundle, tmp_path) -> Path:
    """The same clip with a sidecar whose ground truth is null after frame 0."""
    for suffix in (".avi", ".json"):
        (tmp_path / f"clip{suffix}").write_bytes(bundle.with_suffix(suffix).read_bytes())
    sidecar = tmp_path / "clip.json"
    data = json.loads(sidecar.read_text())
    data["ground_truth"] = [data["ground_truth"][0]] + [None] * (FRAMES - 1)
    sidecar.write_text(json.dumps(data))
    return tmp_path / "clip.avi"


def read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def test_rows_match_the_events(bundle, tmp_path):
    clip = load_clip(bundle)
    config = preset("robust", particles=N, seed=3)
    events = {}
    detector = LostDetector(config)
    target = tmp_path / "t.csv"
    with TrajectoryWriter(target, detector) as writer:
        run(
            clip,
            config,
            lost=detector,
            observers=[writer, lambda e, img: events.update({e.frame: e})],
        )
        assert not target.exists()  # under a temporary name until closed
    assert target.read_text().splitlines()[0] == HEADER_LINE == ",".join(HEADER)
    rows = read(target)
    assert len(rows) == FRAMES * len(JOINTS) == writer.rows
    assert [(int(r["frame"]), r["joint"]) for r in rows] == [
        (f, j) for f in range(FRAMES) for j in JOINTS
    ]
    for r in rows:
        event = events[int(r["frame"])]
        k = JOINTS.index(r["joint"])
        step = event.joints[k]
        xyz = [float(r[c]) for c in ("x_mm", "y_mm", "z_mm")]
        np.testing.assert_allclose(xyz, event.estimate[k], rtol=0, atol=5e-7)
        np.testing.assert_allclose(
            [float(r["u_px"]), float(r["v_px"])], event.estimate_px[k], rtol=0, atol=5e-7
        )
        error = np.linalg.norm(event.estimate[k] - event.ground_truth[k])
        assert float(r["error_mm"]) == pytest.approx(error, abs=5e-7)
        if r["joint"] == "right_shoulder":  # held: no particles, no ESS
            assert r["ess"] == "" and step.n_particles == 0
        else:
            assert float(r["ess"]) == pytest.approx(step.ess, abs=5e-7)
        assert r["lost"] == "0" and r["lost_reason"] == ""  # a good frontal track
    assert rows[1]["error_mm"] == "0.000000" and rows[1]["ess"] == f"{N:.6f}"  # the start
    assert [p.name for p in tmp_path.iterdir()] == ["t.csv"]


def test_an_interrupted_run_keeps_every_frame(bundle, tmp_path):
    config = preset("robust", particles=N, seed=3)
    detector = LostDetector(config)
    target = tmp_path / "t.csv"

    def stop_at_frame_5(event, image):
        if event.frame == 5:
            raise KeyboardInterrupt

    writer = TrajectoryWriter(target, detector)
    result = run(
        load_clip(bundle),
        config,
        lost=detector,
        observers=[writer, stop_at_frame_5],
        catch=(KeyboardInterrupt,),
    )
    # flushed per frame: the rows are on disk before the file is closed
    assert len(read(writer.temp_path)) == 6 * len(JOINTS)
    writer.close()
    assert result.frames == 5 and len(read(target)) == 6 * len(JOINTS)


def test_unwritable_paths_fail_at_once(tmp_path):
    detector = LostDetector()
    with pytest.raises(TrajectoryError, match="does not exist"):
        TrajectoryWriter(tmp_path / "missing" / "t.csv", detector)
    with pytest.raises(TrajectoryError, match="is a directory"):
        TrajectoryWriter(tmp_path, detector)
    assert list(tmp_path.iterdir()) == []


def test_track_writes_the_csv_and_the_lost_metrics(bundle, tmp_path):
    out, metrics = tmp_path / "run.csv", tmp_path / "m.json"
    result = invoke(
        "track", bundle, "-n", N, "--seed", 3, "--trajectory", out, "--metrics", metrics,
        "--fail-on-lost",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert f"wrote {out} ({FRAMES * 3} rows)" in result.output
    assert "lost frames (found from the tracker's evidence, not the ground truth):" in (
        result.output
    )
    assert "right_shoulder   held (not estimated)" in result.output
    assert "right_wrist         0 of 11 frames lost; median ESS" in result.output
    rows = read(out)
    assert len(rows) == FRAMES * 3 and list(rows[0]) == list(HEADER)
    doc = json.loads(metrics.read_text())
    wrist = doc["per_joint"]["right_wrist"]
    assert wrist["lost_frames"] == [] and wrist["first_lost"] is None
    assert wrist["median_ess"] == pytest.approx(
        float(np.median([float(r["ess"]) for r in rows[3 + 2 :: 3]])), abs=1e-6
    )
    assert doc["lost_detector"]["likelihood_drop"] == 0.6


def test_track_without_later_ground_truth(no_later_truth, tmp_path):
    out = tmp_path / "run.csv"
    result = invoke("track", no_later_truth, "-n", N, "--seed", 3, "--trajectory", out)
    assert result.exit_code == 0, result.output
    notes = [line for line in result.output.splitlines() if line.startswith("note: ")]
    assert [n[:40] for n in notes] == ["note: the ground truth gives frame 0 onl"]
    lines = [line for line in result.output.splitlines() if line not in notes]
    assert lines[1] == "no ground truth after the start frame: no accuracy figures"
    assert "Mean" not in result.output  # no empty table
    assert lines[2].startswith("lost frames")
    assert lines[3] == "  right_shoulder   held (not estimated)"
    for line in lines[4:6]:
        assert "of 11 frames lost" in line and "median ESS" in line, line
    rows = read(out)
    assert len(rows) == FRAMES * 3
    assert [r["error_mm"] for r in rows[:3]] == ["0.000000"] * 3  # frame 0 has ground truth
    assert all(r["error_mm"] == "" for r in rows[3:])
    assert all(r["ess"] == "" for r in rows if r["joint"] == "right_shoulder")
    assert all(r["ess"] != "" for r in rows if r["joint"] != "right_shoulder")


def test_fail_on_lost_exits_3_after_writing_everything(dark_clip, tmp_path):
    out, metrics = tmp_path / "dark.csv", tmp_path / "m.json"
    args = ["-n", N, "--seed", 1, "--trajectory", out, "--fail-on-lost"]
    result = invoke("track", dark_clip, *args, "--metrics", metrics)
    assert result.exit_code == 3, result.output
    rows = read(out)
    assert len(rows) == 24 * 3
    for r in rows:
        if int(r["frame"]) >= 11 and r["joint"] != "right_shoulder":
            assert r["lost"] == "1", r
            assert {"likelihood", "ess", "fallback"} & set(r["lost_reason"].split("+")), r
        if r["joint"] == "right_shoulder" or int(r["frame"]) == 0:
            assert r["lost"] == "0" and r["lost_reason"] == ""
    doc = json.loads(metrics.read_text())
    for joint in ("right_elbow", "right_wrist"):
        lost = doc["per_joint"][joint]["lost_frames"]
        assert set(range(11, 24)) <= set(lost)
        assert doc["per_joint"][joint]["first_lost"] == lost[0] <= 11
        flagged = [int(r["frame"]) for r in rows if r["joint"] == joint and r["lost"] == "1"]
        assert flagged == lost
    # without the flag the same run succeeds
    assert invoke("track", dark_clip, "-n", N, "--seed", 1).exit_code == 0


def test_record_writes_the_csv_and_fails_on_lost(dark_clip, tmp_path):
    out, rrd = tmp_path / "dark.csv", tmp_path / "dark.rrd"
    args = ["-n", N, "--seed", 1, "--no-video", "-o", rrd, "--trajectory", out]
    result = invoke(dark_clip, *args, "--fail-on-lost")
    assert result.exit_code == 3, result.output
    assert rrd.exists() and f"wrote {out} ({24 * 3} rows)" in result.output
    rows = read(out)
    assert len(rows) == 24 * 3
    assert all(r["lost"] == "1" for r in rows if int(r["frame"]) >= 11 and r["joint"] != JOINTS[0])
    assert invoke(dark_clip, *args).exit_code == 0
    assert sorted(os.listdir(tmp_path)) == ["dark.csv", "dark.rrd"]


def test_record_refuses_trajectory_with_compare(bundle, tmp_path):
    result = CliRunner().invoke(
        cli, [str(bundle), "--compare", "--trajectory", str(tmp_path / "t.csv")]
    )
    assert result.exit_code == 2 and "leave out --compare" in result.output
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [["track"], []])
def test_an_unwritable_trajectory_is_one_line_before_tracking(bundle, tmp_path, command):
    target = tmp_path / "missing" / "t.csv"
    args = [*command, str(bundle), "-n", "5", "-o", str(tmp_path / "r.rrd")]
    if command:
        args.remove("-o")
        args.remove(str(tmp_path / "r.rrd"))
    result = CliRunner().invoke(cli, [*args, "--trajectory", str(target)])
    assert result.exit_code == 2  # an output path the user can change: a usage error
    assert result.output.strip().splitlines() == [
        f"Error: --trajectory {target}: the folder {target.parent} does not exist"
    ]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [["track"], []])
def test_an_error_part_way_keeps_the_rows(bundle, tmp_path, monkeypatch, command):
    """A library error after 4 frames: exit 1, and the CSV holds those 4 frames."""
    import jcmm_viz.pipeline as pipeline
    from jcmm_viz.errors import TrackingError

    real_track = pipeline.track

    def failing_track(*args, **kwargs):
        for i, item in enumerate(real_track(*args, **kwargs)):
            if i == 4:
                raise TrackingError("the estimate became non-finite")
            yield item

    monkeypatch.setattr(pipeline, "track", failing_track)
    out = tmp_path / "t.csv"
    extra = [] if command else ["-o", str(tmp_path / "r.rrd"), "--no-video"]
    result = CliRunner().invoke(
        cli, [*command, str(bundle), "-n", "5", *extra, "--trajectory", str(out)]
    )
    assert result.exit_code == 1, result.output
    rows = read(out)
    assert sorted({int(r["frame"]) for r in rows}) == [0, 1, 2, 3]
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]
    assert math.isfinite(float(rows[-1]["x_mm"]))


FULL = Path("/dev/full")


def _is_device(path: Path) -> bool:
    import stat

    return path.exists() and stat.S_ISCHR(path.stat().st_mode)


def test_a_device_is_written_through_never_replaced(tmp_path):
    """/dev/null takes the rows as they come; no temporary file is made beside it."""
    writer = TrajectoryWriter(Path("/dev/null"), LostDetector())
    assert writer.temp_path is None
    assert writer.close() == Path("/dev/null")
    assert _is_device(Path("/dev/null"))


@pytest.mark.skipif(not _is_device(FULL), reason="needs /dev/full, a character device")
def test_a_full_disk_is_one_error_naming_the_file_and_the_device_stays():
    """Every write to /dev/full fails with ENOSPC: the header's already, so the writer fails
    before anything is tracked, naming the file, and /dev/full is still the device."""
    with pytest.raises(TrajectoryError) as caught:
        TrajectoryWriter(FULL, LostDetector())
    assert str(caught.value) == "/dev/full: cannot write the trajectory (No space left on device)"
    assert _is_device(FULL)


def test_a_header_that_cannot_be_written_leaves_no_temporary_file(tmp_path, monkeypatch):
    """A full disk at the first write: the error, and nothing left for a later run to call
    debris."""
    from jcmm_viz import outputs

    real_open = outputs.StreamedText.__init__

    def full_disk(self, path):
        real_open(self, path)
        real_flush = self.file.flush

        def flush():
            real_flush()
            raise OSError(28, "No space left on device")

        self.file.flush = flush

    monkeypatch.setattr(outputs.StreamedText, "__init__", full_disk)
    with pytest.raises(TrajectoryError, match="No space left on device"):
        TrajectoryWriter(tmp_path / "t.csv", LostDetector())
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_stops_the_run_and_removes_the_temporary_file(bundle, tmp_path):
    """A write failing part-way (as a disk filling up) is a TrajectoryError, which stops
    the run; close raises it again and leaves neither the target nor the temporary file."""
    from jcmm_viz.errors import JcmmError

    detector = LostDetector()
    target = tmp_path / "t.csv"
    writer = TrajectoryWriter(target, detector)
    real_flush = writer._file.flush
    calls = {"n": 0}

    def flush_then_fail():
        calls["n"] += 1
        if calls["n"] > 3:
            raise OSError(28, "No space left on device")
        real_flush()

    writer._file.flush = flush_then_fail
    result = run(
        load_clip(bundle),
        preset("robust", particles=10, seed=0),
        lost=detector,
        observers=[writer],
        catch=(JcmmError,),
    )
    assert isinstance(result.interrupted, TrajectoryError)
    assert (
        str(result.interrupted)
        == f"{target}: cannot write the trajectory (No space left on device)"
    )
    assert result.frames == 3  # frame 2 was tracked; its rows could not be written
    with pytest.raises(TrajectoryError, match="No space left on device"):
        writer.close()
    assert list(tmp_path.iterdir()) == []
