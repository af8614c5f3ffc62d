"""``jcmm-viz track`` and ``jcmm-viz synth`` from the command line: success and error paths.

Bad input must give one line naming the file and what is wrong, a non-zero exit, and no
traceback; some cases run in a real subprocess to see exactly what a user sees.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from jcmm_viz import synth
from jcmm_viz.cli.main import cli
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.pipeline import run


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    video, sidecar = synth.write_clip(
        tmp_path_factory.mktemp("cli"), frames=12, seed=3, motion="frontal"
    )
    return video, sidecar


def _invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def test_track_prints_the_table_and_writes_metrics(sample, tmp_path):
    video, _ = sample
    out = tmp_path / "m.json"
    result = _invoke("track", video, "-n", "20", "--seed", "3", "--metrics", out)
    assert result.exit_code == 0, result.output
    assert "right_wrist" in result.output and "Mean" in result.output and "Std" in result.output
    doc = json.loads(out.read_text())
    assert doc["algorithm"] == "jcmm" and doc["preset"] == "robust"
    assert doc["particles_per_joint"] == 20 and doc["frames"] == 12 and doc["seed"] == 3
    wrist = doc["per_joint"]["right_wrist"]
    assert set(wrist) >= {"mean", "std", "mean_3d", "max_3d", "mean_px", "lost_fraction"}
    assert doc["ms_per_frame"]["total"] > 0 and doc["ms_per_frame"]["tracking"] > 0
    # The same run through the library gives the same figures (the tracker is deterministic).
    direct = run(load_clip(video), preset("robust", particles=20, seed=3)).metrics.summary()
    assert wrist["mean_3d"] == pytest.approx(direct["right_wrist"].mean_3d, rel=1e-12)
    assert wrist["mean"] == pytest.approx(list(direct["right_wrist"].mean), rel=1e-12)


def test_track_options_reach_the_config(sample, tmp_path):
    video, _ = sample
    out = tmp_path / "m.json"
    args = ["track", video, "--preset", "paper", "--algorithm", "spf", "-n", "5", "--frames", "2:8"]
    result = _invoke(
        *args, "--sigma", "90", "--arm-height", "8", "--speed-window", "4", "--metrics", out
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    cfg = doc["config"]
    assert (cfg["algorithm"], cfg["preset"], cfg["particles"]) == ("spf", "paper", 5)
    assert (cfg["sigma"], cfg["arm_height"], cfg["speed_window"]) == (90.0, 8.0, 4)
    assert cfg["colour_space"] == "rgb"  # the rest of the paper preset stays
    assert doc["frames"] == 6


@pytest.mark.parametrize(
    ("args", "phrase"),
    [
        (["-n", "0"], "must be at least 1"),
        (["--frames", "9:3"], "is empty (it needs A < B)"),
        (["--frames", "-2:3"], "negative frame numbers"),
        (["--frames", "abc"], "must look like A:B"),
        (["--frames", "50:60"], "starts at frame 50, but the video has 12 frames"),
        (["--frames", "2:13"], "stops at 13, but the video has 12 frames"),
        (["--sigma", "-1"], "must be >= 0"),
        (["--sigma", "inf"], "must be a finite number >= 0, got inf"),  # it said "must be >= 0"
        (["--sigma", "nan"], "must be a finite number >= 0, got nan"),
        (["--resample-threshold", "-inf"], "must be a finite number between 0 and 1, got -inf"),
        (["--preset", "fast"], "Invalid value for '--preset'"),
        (["--resample-threshold", "2"], "between 0 and 1"),
        # Python reads 1_000 as 1000; no option does (as --frames never did)
        (["--seed", "1_000"], "'1_000' is not a whole number (no underscores)"),
        (["-n", "2_0"], "'2_0' is not a whole number (no underscores)"),
        (["--sigma", "1_600"], "'1_600' is not a number (no underscores)"),
        (["--hs-bins", "1_2x4"], "is not HUExSAT"),
    ],
)
def test_track_bad_options(sample, args, phrase):
    video, sidecar = sample
    result = CliRunner().invoke(cli, ["track", str(video), *args])
    assert result.exit_code == 2, result.output
    assert phrase in result.output
    assert "Traceback" not in result.output


def _write_bad(tmp_path, sample, mutate):
    video, sidecar = sample
    data = json.loads(sidecar.read_text())
    mutate(data)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    return video, bad


def _gt0_nan(d):
    d["ground_truth"][0][2][1] = math.nan


MALFORMED = [
    ("missing-key", lambda d: d.pop("camera"), "missing key 'camera'"),
    ("wrong-shape", lambda d: d["camera"].__setitem__("K", [[1, 0], [0, 1]]), "3x3"),
    ("nan", _gt0_nan, "NaN"),
    (
        "frame0-incomplete",
        lambda d: d["ground_truth"][0].__setitem__(2, None),
        "frame 0 must be complete",
    ),
    ("unknown-parent", lambda d: d["parents"].__setitem__(2, "left_elbow"), "unknown parent"),
    (
        "cycle",
        lambda d: d.__setitem__("parents", [None, "right_wrist", "right_elbow"]),
        "cycle",
    ),
    ("bad-schema", lambda d: d.__setitem__("schema", "jcmm-clip/9"), "schema"),
    ("too-much-gt", lambda d: d["ground_truth"].extend(d["ground_truth"]), "frames"),
    (
        "degenerate-bone",
        lambda d: d["ground_truth"][0].__setitem__(1, d["ground_truth"][0][0]),
        "bone",
    ),
    (
        "behind-camera",
        lambda d: d["camera"].__setitem__("t", [0.0, 0.0, -1e5]),
        "behind the camera",
    ),
]


@pytest.mark.parametrize(("name", "mutate", "phrase"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_sidecar_gives_one_line(sample, tmp_path, name, mutate, phrase):
    video, bad = _write_bad(tmp_path, sample, mutate)
    result = CliRunner().invoke(cli, ["track", str(video), "--sidecar", str(bad)])
    assert result.exit_code == 1, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    assert lines[0].startswith("Error: ") and "bad.json" in lines[0]
    assert phrase in lines[0], lines[0]
    assert not isinstance(result.exception, Exception) or isinstance(result.exception, SystemExit)


def _run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "jcmm_viz.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_errors_in_a_real_process_have_no_traceback(sample, tmp_path):
    video, _ = sample
    _, bad = _write_bad(tmp_path, sample, lambda d: d["ground_truth"][0].__setitem__(1, None))
    cases = [
        (["track", video, "--sidecar", bad], "bad.json"),
        (["track", tmp_path / "missing.avi"], "missing"),
    ]
    garbage = tmp_path / "garbage.avi"
    garbage.write_bytes(b"not a video at all" * 100)
    (tmp_path / "garbage.json").write_text(json.loads(json.dumps(sample[1].read_text())))
    cases.append((["track", garbage], "garbage.avi"))
    for args, name in cases:
        proc = _run_cli(*args)
        assert proc.returncode == 1, proc.stderr
        assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
        errors = [line for line in proc.stderr.splitlines() if line.startswith("Error: ")]
        assert len(errors) == 1 and name in errors[0], proc.stderr


def test_unwritable_metrics_path(sample, tmp_path):
    video, _ = sample
    target = tmp_path / "no" / "such" / "dir" / "m.json"
    result = CliRunner().invoke(cli, ["track", str(video), "-n", "5", "--metrics", str(target)])
    assert result.exit_code == 2  # a path problem: a usage error, before any work
    assert result.output.strip() == (
        f"Error: --metrics {target}: the folder {target.parent} does not exist"
    )


def test_missing_ground_truth_frames_are_skipped(sample, tmp_path):
    def drop(d):
        d["ground_truth"][4] = None
        d["ground_truth"][5][2] = None
        del d["ground_truth"][9:]

    video, bad = _write_bad(tmp_path, sample, drop)
    out = tmp_path / "m.json"
    result = _invoke("track", video, "--sidecar", bad, "-n", "10", "--metrics", out)
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["frames"] == 12
    # 11 tracked frames, minus frame 4 (no entry) and 9-11 (beyond the ground truth)
    assert doc["per_joint"]["right_elbow"]["frames"] == 7
    assert doc["per_joint"]["right_wrist"]["frames"] == 6


def test_synth_then_track(tmp_path):
    result = _invoke(
        "synth", tmp_path / "out", "--frames", "6", "--seed", "2", "--motion", "frontal"
    )
    assert result.exit_code == 0, result.output
    clip = load_clip(tmp_path / "out" / "clip.avi")
    assert clip.frame_count == 6 and np.isfinite(clip.ground_truth).all()
    tracked = _invoke("track", tmp_path / "out" / "clip.avi", "-n", "10")
    assert tracked.exit_code == 0, tracked.output


def test_synth_offers_every_motion():
    from jcmm_viz.cli.synth import MOTION_CHOICES

    assert set(MOTION_CHOICES) == set(synth.MOTIONS)


@pytest.mark.parametrize(
    "command",
    [
        ["track", "{video}", "--algorithm", "spf", "-n", "5000"],
        ["{video}", "--algorithm", "spf", "-n", "5000", "-o", "{out}/x.rrd"],
        ["{video}", "--compare", "-n", "5000", "-o", "{out}/x.rrd"],
        ["bench", "{video}", "--particles", "5000", "--out", "{out}/bench"],
    ],
    ids=["track", "record", "compare", "bench"],
)
def test_spf_over_its_limit_is_the_same_usage_error_in_every_command(sample, tmp_path, command):
    video, _ = sample
    args = [a.format(video=video, out=tmp_path) for a in command]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("Error: ")]
    assert len(errors) == 1, result.output
    assert "--particles" in errors[0] and "5000^2 = 25000000 combinations" in errors[0]
    assert "over the limit of 2000000" in errors[0]
    assert "Traceback" not in result.output and not list(tmp_path.iterdir())


def _moved_root(d):
    """The ground truth's shoulder 80 mm off its frame-0 place from frame 6 on."""
    for frame in d["ground_truth"][6:]:
        frame[0][0] += 80.0


@pytest.mark.parametrize("command", ["track", "record"])
def test_one_view_that_tracks_its_root_says_depth_is_not_seen(sample, tmp_path, command):
    video, sidecar = sample
    note = "note: one view sees no depth: the tracked root follows the body across"
    _, moved = _write_bad(tmp_path, sample, _moved_root)
    args = [command, video, "-n", "6", "--frames", "0:3"]
    if command == "record":
        args += ["--no-video", "-o", tmp_path / "r.rrd"]
    still = _invoke(*args)
    assert still.exit_code == 0 and note not in still.output
    result = _invoke(*args, "--sidecar", moved)
    assert result.exit_code == 0, result.output
    assert result.output.count(note) == 1
    assert "(docs/real-footage.md#what-still-fails-and-why)" in result.output
    assert note in _invoke(*args, "--track-root", "on").output  # asked for: the same limit
    held = _invoke(*args, "--sidecar", moved, "--preset", "paper")  # the paper holds the root
    assert held.exit_code == 0 and note not in held.output


def test_a_recording_says_what_the_clip_changed_in_its_configuration(sample, tmp_path):
    """The stored ``tracker`` is what was asked (replay asks the same); ``applied`` is what
    the run tracked with beyond it: a moving ground-truth root is tracked."""
    from jcmm_viz.pipeline import ROOT_MOVES_REASON
    from jcmm_viz.rrd import open_recording

    video, _ = sample
    _, moved = _write_bad(tmp_path, sample, _moved_root)
    args = [video, "-n", "6", "--frames", "0:3", "--no-video"]
    out = tmp_path / "moved.rrd"
    assert _invoke("record", *args, "--sidecar", moved, "-o", out).exit_code == 0
    (run,) = open_recording(out).runs
    assert run.tracker["track_root"] is False and run.tracker["root_sigma"] == 40.0
    assert run.applied == {
        "reason": ROOT_MOVES_REASON,
        "root_follow_flow": True,
        "root_max_step": 72.0,  # moving_root_max_speed's 1800 mm/s at this clip's 25 fps
        "root_sigma": 400.0,
        "track_root": True,
    }
    assert ROOT_MOVES_REASON == "the clip's ground-truth root moves more than 50 mm"
    summary = open_recording(out).summary_text("")
    assert (
        f"Applied to this clip, because {ROOT_MOVES_REASON}: `track_root` `True`, "
        "`root_sigma` `400.0`, `root_follow_flow` `True`, `root_max_step` `72.0`." in summary
    )
    shown = _invoke("inspect", out).output
    assert f"run: applied to this clip, because {ROOT_MOVES_REASON}\n" in shown
    assert "  track_root        on\n" in shown.split("run: applied")[1]
    assert json.loads(_invoke("inspect", out, "--json").output)["runs"][0]["applied"] == run.applied
    still = tmp_path / "still.rrd"
    assert _invoke("record", *args, "-o", still).exit_code == 0
    assert open_recording(still).runs[0].applied == {}
    assert "applied to this clip" not in _invoke("inspect", still).output
    assert "Applied to this clip" not in open_recording(still).summary_text("")
    assert json.loads(_invoke("inspect", still, "--json").output)["runs"][0]["applied"] is None
    both = tmp_path / "both.rrd"
    compare = ["record", video, "-n", "3", "--frames", "0:3", "--no-video", "--compare"]
    assert _invoke(*compare, "--sidecar", moved, "-o", both).exit_code == 0
    runs = open_recording(both).runs
    assert [r.root for r in runs] == ["jcmm", "spf"]
    assert [r.applied for r in runs] == [run.applied, run.applied]


def test_a_scoring_level_too_small_for_the_arm_is_one_line(sample):
    """--max-image-side 16 halves a 640x480 clip to 10x8 px, where a frame-0 rectangle
    covers no pixel: one line naming the joint, the level and the option (was a traceback)."""
    video, sidecar = sample
    result = CliRunner().invoke(cli, ["track", str(video), "-n", "5", "--max-image-side", "16"])
    assert result.exit_code == 1 and "Traceback" not in result.output
    line = result.output.strip().splitlines()[-1]
    assert re.fullmatch(
        rf"Error: {re.escape(str(sidecar))}: frame 0's rectangle of right_\w+ covers no pixel "
        r"of the image scored at "
        r"10x8 px \(the 640x480 frames halved to --max-image-side 16\): raise it, or 0 "
        r"scores the full size",
        line,
    ), line


def test_numpy_warnings_stay_out_of_a_commands_output(sample, tmp_path):
    """An absurd --sigma overflows inside numpy: the command's own lines only, unless
    JCMM_VIZ_TRACEBACK asks for more (a real process: the filter is set in main)."""
    import os

    video, _ = sample
    args = [sys.executable, "-m", "jcmm_viz", "track", str(video), "-n", "5", "--sigma", "1e308"]
    env = {k: v for k, v in os.environ.items() if k != "JCMM_VIZ_TRACEBACK"}
    quiet = subprocess.run(args, capture_output=True, text=True, timeout=120, env=env)
    assert quiet.returncode == 0 and "RuntimeWarning" not in quiet.stderr, quiet.stderr
    loud = subprocess.run(
        args, capture_output=True, text=True, timeout=120, env={**env, "JCMM_VIZ_TRACEBACK": "1"}
    )
    assert "RuntimeWarning: overflow" in loud.stderr

    def table(out: str) -> list[str]:  # the timings differ from run to run
        return [line for line in out.splitlines() if not line.startswith("time per frame")]

    assert table(quiet.stdout) == table(loud.stdout)


@pytest.mark.skipif(
    not (pathlib.Path("/dev/full").exists() and pathlib.Path("/dev/full").is_char_device()),
    reason="needs /dev/full",
)
def test_a_full_standard_output_is_one_line(sample):
    """`jcmm-viz synth --help > /dev/full`: one line on stderr, exit 1, no traceback."""
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "jcmm_viz", "synth", "--help"],
            stdout=full, stderr=subprocess.PIPE, text=True, timeout=120,
        )  # fmt: skip
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        "Error: standard output: cannot write (No space left on device)"
    ]


@pytest.mark.skipif(
    not (pathlib.Path("/dev/full").exists() and pathlib.Path("/dev/full").is_char_device()),
    reason="needs /dev/full",
)
def test_a_full_standard_output_is_named_by_a_command(sample):
    """`jcmm-viz track clip > /dev/full`: the table's write fails inside the command, whose
    one-line error names standard output (it said only "No space left on device")."""
    video, _ = sample
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "jcmm_viz", "track", str(video), "-n", "5", "--frames", "0:3"],
            stdout=full, stderr=subprocess.PIPE, text=True, timeout=120,
        )  # fmt: skip
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        "Error: standard output: cannot write (No space left on device)"
    ]


def _with_closed(fd: int):
    return lambda: os.close(fd)


def test_a_closed_standard_output_is_one_line_and_keeps_the_recording(sample, tmp_path):
    """`jcmm-viz CLIP -o x.rrd >&-`: Python makes sys.stdout None, and click dropped the
    table without a word (and main's flush printed a traceback). Now the table's write fails
    as on a full disk; the recording, finished before it, is kept."""
    video, _ = sample
    out = tmp_path / "x.rrd"
    proc = subprocess.run(
        [sys.executable, "-m", "jcmm_viz", str(video), "-n", "5", "--frames", "0:3", "-o", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=120,
        preexec_fn=_with_closed(1),
    )  # fmt: skip
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        "Error: standard output: cannot write (it is closed)"
    ]
    from jcmm_viz.rrd import open_recording

    assert open_recording(out).runs[0].frames == [0, 1, 2]


def test_a_closed_standard_error_leaves_the_run_alone(sample):
    """`2>&-` asks for no diagnostics: the progress check asked None for isatty and the run
    ended in an internal error, printed on stdout."""
    video, _ = sample
    proc = subprocess.run(
        [sys.executable, "-m", "jcmm_viz", "track", str(video), "-n", "5", "--frames", "0:3"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, timeout=120,
        preexec_fn=_with_closed(2),
    )  # fmt: skip
    assert proc.returncode == 0
    assert proc.stdout.splitlines()[0].startswith(f"{video.name}  algorithm=jcmm")
    assert "Error" not in proc.stdout


def test_a_closed_descriptor_is_never_a_file_the_command_opens(monkeypatch):
    """With descriptor 1 closed, the next file opened would become "standard output" for
    FFmpeg's and Rerun's C and Rust code; /dev/null holds it instead."""
    from jcmm_viz.cli import main as main_module

    saved = os.dup(1)
    try:
        os.close(1)
        monkeypatch.setattr(sys, "stdout", None)
        main_module.hold_standard_descriptors()
        assert os.path.samefile("/proc/self/fd/1", os.devnull)
        assert isinstance(sys.stdout, main_module.ClosedOutput)
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def test_a_clip_whose_ground_truth_is_frame_0s_alone_says_what_the_images_show(tmp_path):
    from jcmm_viz.rrd import open_recording

    _, sidecar = synth.write_clip(tmp_path / "still", frames=12, seed=3, motion="frontal")
    data = json.loads(sidecar.read_text())
    data["ground_truth"] = data["ground_truth"][:1]
    sidecar.write_text(json.dumps(data))
    held = _invoke("track", sidecar, "-n", "8")
    assert held.exit_code == 0, held.output
    (note,) = [line for line in held.stderr.splitlines() if "frame 0 only" in line]
    assert note.startswith("note: the ground truth gives frame 0 only; the images show the body ")
    assert (
        "staying put (" in note and "so its root is held (--root-motion moving tracks it)" in note
    )
    assert note.endswith("(docs/tracker.md#a-body-that-moves)")
    assert "right_shoulder   held (not estimated)" in held.stdout
    out = tmp_path / "moving.rrd"
    moving = _invoke(sidecar, "-n", "8", "--root-motion", "moving", "-o", out, "--no-video")
    assert moving.exit_code == 0, moving.output
    assert "frame 0 only" not in moving.stderr
    (run_,) = open_recording(out).runs
    assert run_.applied["reason"] == "root_motion is 'moving'" and run_.applied["track_root"]
    assert run_.tracker["root_motion"] == "moving"
    wrong = _invoke("track", sidecar, "--root-motion", "sometimes")
    assert wrong.exit_code == 2 and "--root-motion" in wrong.output


def test_spf_is_counted_as_the_images_judge_a_body_the_ground_truth_cannot(tmp_path):
    # Before the pass an unjudged body counts as still (the least N^K); after it, as seen.
    def first_only(folder, **kwargs):
        _, sidecar = synth.write_clip(tmp_path / folder, frames=12, seed=3, **kwargs)
        data = json.loads(sidecar.read_text())
        data["ground_truth"] = data["ground_truth"][:1]
        sidecar.write_text(json.dumps(data))
        return sidecar

    args = ["--algorithm", "spf", "-n", "200", "--frames", "0:2"]
    still = _invoke("track", first_only("still", motion="frontal"), *args)
    assert still.exit_code == 0, still.output
    assert "staying put" in still.stderr
    moving = _invoke("track", first_only("lunge", motion="frontal", body="lunge"), *args)
    assert moving.exit_code == 2, moving.output
    assert "200^3 = 8000000 combinations" in moving.output
