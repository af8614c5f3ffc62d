"""``jcmm-viz inspect`` and ``jcmm-viz replay``: a recording says what it was made from, and a
maintainer can track its clip again and check every frame bit for bit."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun as rr
from click.testing import CliRunner

from jcmm_viz.cli.main import cli
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.pipeline import run
from jcmm_viz.recording import Recorder
from jcmm_viz.rrd import estimate_column, open_recording
from jcmm_viz.synth import write_clip

FRAMES = 8
N = 12
SEED = 7


def invoke(*args: str):
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    return result


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rendered")
    write_clip(out, frames=FRAMES, seed=0, motion="frontal")
    return out


@pytest.fixture
def bundle(rendered, tmp_path) -> Path:
    """A private copy of the rendered clip: ``tmp_path/clip.avi`` and ``clip.json``."""
    for name in ("clip.avi", "clip.json"):
        shutil.copyfile(rendered / name, tmp_path / name)
    return tmp_path / "clip.avi"


def record(video: Path, *extra: str, argv: list[str] | None = None, monkeypatch=None) -> Path:
    target = video.with_suffix(".rrd")
    if monkeypatch is not None and argv is not None:
        monkeypatch.setattr(sys, "argv", argv)
    result = invoke(video, "-n", N, "--seed", SEED, "-o", target, *extra)
    assert result.exit_code == 0, result.output
    return target


@pytest.fixture
def recorded(bundle, monkeypatch) -> Path:
    argv = ["/usr/bin/python3 -m jcmm_viz.cli.main", str(bundle), "-n", str(N)]
    return record(bundle, argv=argv, monkeypatch=monkeypatch)


# ---------------------------------------------------------------------------------------------
# What the recording stores


def test_recording_stores_the_estimates_losslessly(bundle, tmp_path):
    clip = load_clip(bundle)
    config = preset("robust", particles=N, seed=SEED)
    path = tmp_path / "lossless.rrd"
    events = {}
    with Recorder(path, clip, config) as recorder:
        result = run(
            clip,
            config,
            observers=[recorder, lambda e, img: events.__setitem__(e.frame, e.estimate)],
        )
        recorder.finish(result)
    frames, estimates = open_recording(path).estimates("")
    assert frames.tolist() == list(range(FRAMES))
    assert estimates.dtype == np.float64 and estimates.shape == (FRAMES, 3, 3)
    for f in range(FRAMES):
        assert estimates[f].tobytes() == np.ascontiguousarray(events[f]).tobytes()
    # the Points3D positions beside them are float32: not bit-exact
    assert estimate_column("") == "/world/estimate:Estimate:xyz_f64"


def test_command_line_as_typed_and_synth_block(recorded, bundle):
    props = open_recording(recorded).properties
    assert props["command"]["command_line"] == f"jcmm-viz {bundle} -n {N}"
    assert props["command"]["cwd"] == os.getcwd()
    assert props["clip"]["video_path"] == str(bundle)
    synth = json.loads(bundle.with_suffix(".json").read_text())["synth"]
    assert json.loads(props["synth"]["json"]) == synth
    # for the viewer, each scalar as text (one type whatever a sidecar holds)
    assert props["synth"]["seed"] == "0" and props["synth"]["motion"] == "frontal"


def test_redact_leaves_out_cwd_and_command(bundle, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["jcmm-viz", str(bundle), "--redact"])
    monkeypatch.chdir(bundle.parent)
    path = record(Path(bundle.name), "--redact")
    recorded = open_recording(path)
    assert recorded.properties["command"] == {"redacted": True}
    assert recorded.properties["clip"]["video_path"] == "clip.avi"
    summary = recorded.summary_text("")
    assert "left out: --redact" in summary and str(bundle.parent) not in summary
    stored = json.dumps(recorded.properties, default=str)
    assert str(bundle.parent) not in stored and "jcmm-viz clip.avi" not in stored
    info = json.loads(invoke("inspect", path, "--json").output)
    assert info["command"] == {"redacted": True}
    assert "left out" in invoke("inspect", path).output


# ---------------------------------------------------------------------------------------------
# inspect


def test_inspect_text(recorded, bundle):
    result = invoke("inspect", recorded)
    assert result.exit_code == 0, result.output
    out = result.output
    digests = load_clip(bundle).sha256()
    assert digests["video"] in out and digests["sidecar"] in out
    assert f"jcmm-viz {bundle} -n {N}" in out
    lines = out.splitlines()
    assert any(line.split() == ["seed", str(SEED)] for line in lines)
    assert any(line.split() == ["particles", str(N)] for line in lines)
    assert any(line.split() == ["sigma", "1600.0"] for line in lines)
    assert any(line.split() == ["hs_bins", "12x4"] for line in lines)
    assert f"0-{FRAMES - 1}: {FRAMES} recorded of the clip's {FRAMES}" in out
    assert "right_wrist       Mean" in out  # the metrics table, as jcmm-viz track prints it
    # The lost-frame detector's series, one per tracked joint (the held shoulder has none).
    assert "lost frames\n  right_elbow lost: " in out and "  right_wrist lost: " in out
    assert "jcmm_viz 0.1.0" in out and f"rerun_sdk {rr.__version__}" in out
    assert (
        f"regenerate: jcmm-viz synth OUT_DIR --frames {FRAMES} --seed 0 --noise 2 "
        "--motion frontal --name clip"
    ) in out


def test_inspect_json(recorded, bundle):
    result = invoke("inspect", recorded, "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    expected = preset("robust", particles=N, seed=SEED).as_dict()
    (only,) = info["runs"]
    assert only["tracker"] == expected
    assert only["root"] == ""
    assert only["frames"] == {"first": 0, "last": FRAMES - 1, "count": FRAMES, "of": FRAMES}
    assert only["interrupted"] is None
    assert set(only["metrics"]) == {"right_shoulder", "right_elbow", "right_wrist"}
    assert only["metrics"]["right_wrist"]["frames"] == FRAMES - 1
    assert set(only["lost"]) == {"right_elbow lost", "right_wrist lost"}
    assert all(isinstance(frames, list) for frames in only["lost"].values())
    assert only["lossless_estimates"] is True
    digests = load_clip(bundle).sha256()
    assert info["clip"]["video_sha256"] == digests["video"]
    assert info["clip"]["sidecar_sha256"] == digests["sidecar"]
    assert info["clip"]["video"] == "clip.avi" and info["clip"]["sidecar"] == "clip.json"
    assert info["command"]["command_line"] == f"jcmm-viz {bundle} -n {N}"
    assert info["software"]["rerun_sdk"] == rr.__version__
    assert info["synth"]["seed"] == 0 and info["synth"]["frames"] == FRAMES
    assert info["bvh"] is None


def test_inspect_lists_the_detectors_lost_frames(dark_clip, tmp_path):
    """On a clip whose video goes black from frame 10, the recording's lost series (the
    detector's, per tracked joint) are what inspect lists, frame for frame."""
    from jcmm_viz.lost import LostDetector

    clip = load_clip(dark_clip)
    config = preset("robust", particles=N, seed=SEED)
    detector = LostDetector(config)
    path = tmp_path / "lost.rrd"
    with Recorder(path, clip, config, lost=detector) as recorder:
        recorder.finish(run(clip, config, observers=[recorder], lost=detector))
    info = json.loads(invoke("inspect", path, "--json").output)
    lost = info["runs"][0]["lost"]
    # The per-joint series, and the text log's entries (a frame where any joint was lost).
    assert set(lost) == {"right_elbow lost", "right_wrist lost", "/lost"}
    assert set(lost["/lost"]) == set(lost["right_elbow lost"]) | set(lost["right_wrist lost"])
    for joint in ("right_elbow", "right_wrist"):
        flagged = lost[f"{joint} lost"]
        assert flagged and min(flagged) >= 10  # the black frames, not the lit ones
        assert set(range(11, clip.frame_count)) <= set(flagged)
    assert "right_wrist lost: " in invoke("inspect", path).output


def test_inspect_reads_no_tracker(recorded, fresh_python):
    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from jcmm_viz.cli.main import cli\n"
        f"r = CliRunner().invoke(cli, ['inspect', {str(recorded)!r}, '--json'])\n"
        "assert r.exit_code == 0, r.output\n"
        "loaded = [m for m in ('jcmm_viz.filters', 'jcmm_viz.pipeline', 'jcmm_viz.likelihood',"
        " 'numba', 'cv2') if m in sys.modules]\n"
        "print(loaded)\n"
    )
    proc = fresh_python(code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


@pytest.mark.parametrize("command", ["inspect", "replay"])
@pytest.mark.parametrize("kind", ["missing", "garbage", "empty", "truncated", "directory", "other"])
def test_unreadable_recording_is_one_line(command, kind, recorded, tmp_path):
    path = tmp_path / f"{kind}.rrd"
    if kind == "garbage":
        path.write_bytes(b"not a recording\n" * 100)
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(recorded.read_bytes()[:20000])
    elif kind == "directory":
        path.mkdir()
    elif kind == "other":
        rec = rr.RecordingStream("someone_else")
        rec.save(str(path))
        rec.log("x", rr.Points3D([[0, 0, 0]]), static=True)
        rec.flush()
        rec.disconnect()
    result = invoke(command, path)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    (line,) = [line for line in result.output.splitlines() if line.strip()]
    assert line.startswith("Error: ") and str(path) in line


# ---------------------------------------------------------------------------------------------
# replay


def test_replay_identical(recorded):
    result = invoke("replay", recorded)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]


def test_replay_warns_of_other_versions_and_cpu_kernels(bundle, monkeypatch):
    """A recording made under another OpenCV on a CPU with AVX-512 kernels, replayed here:
    one warning each (their numbers may differ), then the verdict as usual."""
    from jcmm_viz import recording

    here = recording.versions()
    assert here["cpu_kernels"] == recording.cpu_kernels()
    assert set(here["cpu_kernels"].split()) <= {
        t.strip("*?") for t in cv2.getCPUFeaturesLine().split()
    }
    elsewhere = dict(here, opencv="4.8.0", cpu_kernels="SSE4.1 SSE4.2 AVX FP16 AVX2 AVX512-SKX")
    with monkeypatch.context() as patch:
        patch.setattr(recording, "versions", lambda: elsewhere)
        path = record(bundle)
    info = invoke("inspect", path).stdout
    assert "  cpu kernels SSE4.1 SSE4.2 AVX FP16 AVX2 AVX512-SKX" in info.splitlines()
    result = invoke("replay", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert warnings == [
        f"warning: recorded with opencv 4.8.0, replaying with {here['opencv']}: a difference "
        "may come from that",
        f"warning: recorded with cpu_kernels SSE4.1 SSE4.2 AVX FP16 AVX2 AVX512-SKX, replaying "
        f"with {here['cpu_kernels']}: a difference may come from that",
    ]
    assert "warning" not in invoke("replay", record(bundle)).stderr  # same machine: none


def test_replay_finds_the_clip_beside_the_recording(recorded, tmp_path):
    """The clip travels with the recording to another folder: the stored path is gone."""
    moved = tmp_path / "attached"
    moved.mkdir()
    for name in ("clip.avi", "clip.json", "clip.rrd"):
        shutil.move(tmp_path / name, moved / name)
    result = invoke("replay", moved / "clip.rrd")
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]


def test_replay_with_the_clip_given(recorded, tmp_path):
    other = tmp_path / "elsewhere"
    other.mkdir()
    for name in ("clip.avi", "clip.json"):
        shutil.copyfile(tmp_path / name, other / name)
    result = invoke("replay", recorded, other / "clip.avi")
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]


def test_replay_refuses_a_modified_sidecar(recorded, bundle):
    sidecar = bundle.with_suffix(".json")
    sidecar.write_text(sidecar.read_text() + "\n")
    result = invoke("replay", recorded)
    assert result.exit_code == 2, result.output
    (line,) = result.output.splitlines()
    assert "sidecar" in line and str(sidecar) in line and "video" not in line.split("differs")[0]


def test_replay_refuses_a_different_video(recorded, bundle, tmp_path):
    other = write_clip(tmp_path / "other", frames=FRAMES, seed=1, motion="frontal")[0]
    shutil.copyfile(other, bundle)
    result = invoke("replay", recorded)
    assert result.exit_code == 2, result.output
    (line,) = result.output.splitlines()
    assert f"the video {bundle}" in line and "sidecar" not in line


def test_replay_missing_clip_is_one_line(recorded, bundle):
    bundle.unlink()
    result = invoke("replay", recorded)
    assert result.exit_code == 2, result.output
    (line,) = result.output.splitlines()
    assert "cannot find the clip's video" in line and "travel with the recording" in line


def test_replay_names_the_first_difference(recorded, monkeypatch):
    """A replay under another seed departs at frame 1 (frame 0 is the given start pose)."""
    from jcmm_viz.cli import replay

    original = replay.config_from_recording
    monkeypatch.setattr(
        replay, "config_from_recording", lambda stored: original(stored).replace(seed=SEED + 1)
    )
    result = invoke("replay", recorded)
    assert result.exit_code == 1, result.output
    (line,) = result.stdout.splitlines()
    assert line.startswith("differs at frame 1, joint right_elbow: recorded (")
    assert "replayed (" in line


def test_ctrl_c_during_a_replay_says_how_far_it_got(recorded, monkeypatch):
    """A signal stops the replay at the next frame boundary (never inside numba's kernels,
    whose compiler left a traceback behind when interrupted), saying what was compared."""
    import signal

    import jcmm_viz.pipeline as pipeline

    real = pipeline.track

    def signalled(*args, **kwargs):
        for i, item in enumerate(real(*args, **kwargs)):
            if i == 3:
                os.kill(os.getpid(), signal.SIGINT)
            yield item

    monkeypatch.setattr(pipeline, "track", signalled)
    result = invoke("replay", recorded)
    assert result.exit_code == 130, result.output
    assert result.stdout == ""
    assert result.output.splitlines()[-1] == "interrupted: frames 0-2 identical so far (3 compared)"


def test_ctrl_c_before_the_first_frame_of_a_replay(recorded, monkeypatch):
    import signal

    import jcmm_viz.pipeline as pipeline

    def interrupted_pass(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("not stopped at once")

    monkeypatch.setattr(pipeline, "timed_backgrounds", interrupted_pass)
    result = invoke("replay", recorded)
    assert result.exit_code == 143, result.output
    assert result.output.splitlines()[-1] == "interrupted: no frame compared yet"


def test_replay_of_a_different_seed_recording(bundle, monkeypatch, tmp_path):
    """Two recordings of different seeds: each replays identical, and the estimates differ
    (what replay would report if one were checked against the other)."""
    a = record(bundle)
    b_video = tmp_path / "b" / "clip.avi"
    b_video.parent.mkdir()
    for name in ("clip.avi", "clip.json"):
        shutil.copyfile(tmp_path / name, b_video.parent / name)
    result = invoke(b_video, "-n", N, "--seed", SEED + 1, "-o", b_video.with_suffix(".rrd"))
    assert result.exit_code == 0, result.output
    for path in (a, b_video.with_suffix(".rrd")):
        assert invoke("replay", path).stdout.splitlines() == ["identical"]
    ea = open_recording(a).estimates("")[1]
    eb = open_recording(b_video.with_suffix(".rrd")).estimates("")[1]
    assert ea[0].tobytes() == eb[0].tobytes() and ea[1].tobytes() != eb[1].tobytes()


def test_replay_compare_recording(bundle):
    path = record(bundle, "--compare")
    result = invoke("replay", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["jcmm/: identical", "spf/: identical", "identical"]
    info = json.loads(invoke("inspect", path, "--json").output)
    assert [r["root"] for r in info["runs"]] == ["jcmm", "spf"]
    assert [r["tracker"]["algorithm"] for r in info["runs"]] == ["jcmm", "spf"]


def test_replay_of_a_frame_range(bundle):
    path = record(bundle, "--frames", "2:6")
    info = json.loads(invoke("inspect", path, "--json").output)
    assert info["runs"][0]["frames"] == {"first": 2, "last": 5, "count": 4, "of": FRAMES}
    result = invoke("replay", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]


def test_replay_refuses_a_recording_without_lossless_estimates(bundle, tmp_path):
    """A recording made before the float64 column: one clear line, nothing tracked."""
    clip = load_clip(bundle)
    config = preset("robust", particles=N, seed=SEED)
    path = tmp_path / "old.rrd"
    recorder = Recorder(path, clip, config)
    recorder._send_lossless = lambda *a: None  # as the recorder did before
    with recorder:
        recorder.finish(run(clip, config, observers=[recorder]))
    result = invoke("replay", path)
    assert result.exit_code == 2, result.output
    (line,) = result.output.splitlines()
    assert "no lossless estimates" in line


# ---------------------------------------------------------------------------------------------
# Every kind of recording: a multi-view clip (jcmm-clip/2), a HumanEva-I trial read in place

VIEWS = ("C1", "C2", "C3")


@pytest.fixture(scope="module")
def rendered_views(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rendered_views")
    write_clip(out, frames=FRAMES, seed=0, motion="frontal", views=len(VIEWS))
    return out


@pytest.fixture
def multi(rendered_views, tmp_path) -> Path:
    """A private copy of the 3-view clip: ``tmp_path/clip.json`` and ``clip_C1.avi`` ..."""
    for path in rendered_views.iterdir():
        shutil.copyfile(path, tmp_path / path.name)
    return tmp_path / "clip.json"


def record_views(sidecar: Path, *extra: str, name: str = "views.rrd") -> Path:
    target = sidecar.parent / name
    result = invoke(sidecar, "-n", N, "--seed", SEED, "--no-video", "-o", target, *extra)
    assert result.exit_code == 0, result.output
    return target


def test_a_multi_view_recording_replays_identical(multi):
    path = record_views(multi)
    clip = open_recording(path).clip
    assert clip["schema"] == "jcmm-clip/2"
    assert clip["view_names"] == list(VIEWS)
    assert clip["view_videos"] == [f"clip_{v}.avi" for v in VIEWS]
    assert clip["view_video_paths"] == [str(multi.parent / f"clip_{v}.avi") for v in VIEWS]
    assert "views_chosen" not in clip and clip["keep_first_frames"] is False
    result = invoke("replay", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]
    # The clip given as its sidecar, and the files moved beside the recording.
    assert invoke("replay", path, multi).stdout.splitlines() == ["identical"]
    moved = multi.parent / "attached"
    moved.mkdir()
    for name in ("clip.json", *(f"clip_{v}.avi" for v in VIEWS), path.name):
        shutil.move(multi.parent / name, moved / name)
    result = invoke("replay", moved / path.name)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]


def test_a_recording_of_some_views_replays_them_in_that_order(multi, monkeypatch):
    path = record_views(multi, "--views", "C3,C1")
    clip = open_recording(path).clip
    assert clip["views_chosen"] == ["C3", "C1"] and clip["view_names"] == ["C3", "C1"]
    assert clip["video"] == "clip_C3.avi"
    from jcmm_viz.cli import options

    loaded = []
    original = options.load_clip_or_fail

    def spy(*args, **kwargs):
        loaded.append(original(*args, **kwargs))
        return loaded[-1]

    monkeypatch.setattr(options, "load_clip_or_fail", spy)
    result = invoke("replay", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]
    assert [view.name for view in loaded[0].views] == ["C3", "C1"]


def test_a_changed_view_is_refused_naming_its_video(multi, tmp_path):
    path = record_views(multi)
    other = tmp_path / "other"
    write_clip(other, frames=FRAMES, seed=1, motion="frontal", views=len(VIEWS))
    shutil.copyfile(other / "clip_C2.avi", multi.parent / "clip_C2.avi")
    result = invoke("replay", path)
    assert result.exit_code == 2, result.output
    (line,) = result.output.splitlines()
    assert f"view C2's video {multi.parent / 'clip_C2.avi'}" in line
    assert "C1" not in line and "C3" not in line and "refusing to replay" in line


def test_a_changed_background_file_is_refused_naming_it(multi):
    import cv2

    from jcmm_viz.clip import file_sha256

    data = json.loads(multi.read_text())
    data["views"][1]["background"] = "bg_C2.png"
    multi.write_text(json.dumps(data))
    width, height = data["views"][1]["camera"]["image_size"]
    background = multi.parent / "bg_C2.png"
    cv2.imwrite(str(background), np.full((height, width, 3), 30, np.uint8))
    assert load_clip(multi).sha256()["backgrounds"] == {"C2": file_sha256(background)}
    path = record_views(multi)
    views = open_recording(path).views
    assert [v.background_sha256 for v in views] == ["", file_sha256(background), ""]
    assert invoke("replay", path).stdout.splitlines() == ["identical"]
    cv2.imwrite(str(background), np.full((height, width, 3), 31, np.uint8))
    result = invoke("replay", path)
    assert result.exit_code == 2, result.output
    (line,) = result.output.splitlines()
    assert f"view C2's background {background}" in line and "refusing to replay" in line
    assert "video" not in line


def test_a_recording_without_backgrounds_digests_every_view_as_none(multi):
    recorded = open_recording(record_views(multi))
    assert recorded.clip["view_background_sha256"] == ["", "", ""]
    assert [v.background_sha256 for v in recorded.views] == ["", "", ""]


def test_inspect_lists_the_views_and_how_to_render_them_again(multi):
    path = record_views(multi)
    digests = load_clip(multi).sha256()
    info = json.loads(invoke("inspect", path, "--json").output)
    assert [(v["name"], v["video"], v["sha256"]) for v in info["views"]] == [
        (v, f"clip_{v}.avi", digests["views"][v]) for v in VIEWS
    ]
    expected = (
        f"jcmm-viz synth OUT_DIR --frames {FRAMES} --seed 0 --noise 2 --motion frontal "
        f"--views {len(VIEWS)} --name clip"
    )
    assert info["regenerate"] == expected
    out = invoke("inspect", path).output
    assert f"regenerate: {expected}" in out
    for v in VIEWS:
        assert f"clip_{v}.avi" in out and digests["views"][v] in out
    assert "views    3, in this order:" in out


def test_a_one_view_recording_stores_its_view(bundle, recorded):
    clip = open_recording(recorded).clip
    assert clip["schema"] == "jcmm-clip/1" and clip["view_names"] == ["camera"]
    assert clip["view_sha256"] == [load_clip(bundle).sha256()["video"]]


def test_a_humaneva_trial_recorded_in_place_replays_identical(tree, tmp_path):
    trial = tree.copy(tmp_path)
    mapping = tmp_path / "map.json"
    mapping.write_text(
        json.dumps({"right_shoulder": "RCLO", "right_elbow": ["RHUO"], "right_wrist": "RRAO"})
    )
    out = tmp_path / "trial.rrd"
    result = invoke(
        trial.video(), "-n", N, "--seed", SEED, "--no-video", "-o", out, "--frames", "0:4",
        "--views", "C2,C3", "--keep-first-frames", "--joint-map", mapping,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    clip = open_recording(out).clip
    assert clip["schema"] == "humaneva-i" and clip["sidecar"] == "Gestures_1.c3d"
    assert clip["view_names"] == ["C2", "C3"] and clip["keep_first_frames"] is True
    assert clip["joint_map"] == str(mapping)
    result = invoke("replay", out)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]
    # The tree moved elsewhere: CLIP is any of its videos (the trial's .c3d is found in it).
    moved = tmp_path / "moved"
    shutil.move(trial.root, moved)
    video = moved / "S2" / "Image_Data" / "Gestures_1_(C1).avi"
    result = invoke("replay", out, video)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]
    # A changed joint mapping is refused, naming it.
    mapping.write_text(mapping.read_text() + "\n")
    result = invoke("replay", out, video)
    assert result.exit_code == 2, result.output
    assert f"joint mapping (--joint-map) {mapping}" in result.output


def test_a_trial_with_its_camera_given_replays_identical(tree, tmp_path):
    trial = tree.copy(tmp_path)
    cal = tmp_path / "C1.cal"
    shutil.copyfile(trial.subject / "Calibration_Data" / "C1.cal", cal)
    out = tmp_path / "trial.rrd"
    result = invoke(
        trial.video(), "-n", N, "--seed", SEED, "--no-video", "-o", out, "--frames", "0:3",
        "--camera", cal,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert open_recording(out).clip["camera_cal"] == str(cal)
    assert "--camera" in invoke("inspect", out).output
    result = invoke("replay", out)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]


# ---------------------------------------------------------------------------------------------
# A recording made before a knob existed

#: The knobs added since recordings first stored their configuration, and what the tracker
#: did before each (checked by hand: recordings made at 8bb09b3 and b92b871 replay identical).
ADDED_SINCE = {
    "track_moving_root": False,
    "root_motion": "auto",
    "moving_root_sigma": 400.0,
    "root_max_step": 0.0,
    "moving_root_max_step": 0.0,
    "moving_root_max_speed": 0.0,
    "root_context": 0.0,
    "multi_view_arm_height": 10.0,  # arm_height's
    "max_image_side": 0,
    "foreground": False,
    "foreground_threshold": 25.0,
    "background_frames": 25,
    "background_share": 0.75,
    "edge_weight": 0.0,
    "edge_threshold": 60.0,
    "multi_view_row_step": 1,
    "row_step": 1,
    "multi_view_trim": 0,
    "multi_view_lookahead": 0.0,  # child_lookahead's
    "root_flow": False,
    "root_flow_sigma": 64.0,
    "root_flow_radius": 150.0,
    "root_follow_flow": False,
    "moving_root_follow_flow": False,
    "root_flow_moving_px": 0.0,
}


def _stored_before_the_knobs(config) -> dict:
    return {k: v for k, v in config.as_dict().items() if k not in ADDED_SINCE}


def test_a_configuration_stored_before_a_knob_existed_gets_what_ran_then():
    from jcmm_viz.cli.replay import config_from_recording, knobs_added_since

    stored = _stored_before_the_knobs(preset("robust", arm_height=14.0, child_lookahead=0.5))
    assert knobs_added_since(stored) == {
        **ADDED_SINCE,
        "multi_view_arm_height": 14.0,
        "multi_view_lookahead": 0.5,
    }
    config = config_from_recording(stored)
    assert config.multi_view_arm_height == 14.0 and config.multi_view_lookahead == 0.5
    assert config.max_image_side == 0 and config.multi_view_row_step == 1
    assert not config.track_moving_root and not config.foreground
    assert knobs_added_since(preset("robust").as_dict()) == {}


def test_a_configuration_missing_a_knob_that_always_existed_is_refused():
    from jcmm_viz.cli.replay import CannotRead, config_from_recording

    stored = preset("robust").as_dict()
    del stored["sigma"], stored["multi_view_arm_height"], stored["arm_height"]
    with pytest.raises(CannotRead, match=r"no value for: sigma, arm_height, multi_view_arm"):
        config_from_recording(stored)


def test_a_recording_made_before_the_knobs_replays_with_a_note(bundle, monkeypatch):
    from jcmm_viz.config import TrackerConfig

    plain = TrackerConfig.as_dict

    def as_stored_then(config):
        return {k: v for k, v in plain(config).items() if k not in ADDED_SINCE}

    monkeypatch.setattr(TrackerConfig, "as_dict", as_stored_then)
    # run as it ran before the knobs: on this one view only the row step differs from then
    path = record(bundle, "--row-step", "1")
    monkeypatch.undo()
    assert "max_image_side" not in open_recording(path).runs[0].tracker
    result = invoke("replay", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == ["identical"]
    (note,) = [line for line in result.stderr.splitlines() if line.startswith("note:")]
    assert "recorded before 25 knob(s) existed" in note and "max_image_side=0" in note
