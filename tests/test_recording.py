"""The Recorder: what a recording holds, read back with the SDK's own reader."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from datafusion import col, lit

from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.metrics import format_joint_table_markdown
from jcmm_viz.pipeline import run
from jcmm_viz.recording import Recorder, Recording, RecordingError
from jcmm_viz.synth import write_clip

FRAMES = 12
N = 16
AT = 7  # the frame the tests look at


def rerun_binary() -> str:
    path = Path(rr.__file__).parent.parent / "rerun_cli" / "rerun"
    return str(path.resolve())


def verify(path: Path) -> None:
    proc = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr


def load(path: Path):
    return rr.chunk.RrdReader(str(path)).store().stream().collect()


def row(store, entity: str, frame: int) -> dict:
    table = (
        store.reader(index="frame", contents=entity)
        .filter(col("frame") == lit(frame))
        .to_arrow_table()
    )
    assert table.num_rows == 1, f"{entity} has {table.num_rows} rows at frame {frame}"
    return table.to_pylist()[0]


def frames_of(store, entity: str) -> list[int]:
    table = store.reader(index="frame", contents=entity).to_arrow_table()
    return sorted(table.column("frame").to_pylist())


def static(store, contents: str) -> dict:
    table = store.reader(index=None, contents=contents).to_arrow_table()
    return table.to_pylist()[0]


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    video, _ = write_clip(tmp_path_factory.mktemp("clip"), frames=FRAMES, seed=3, name="clip")
    return load_clip(video)


@pytest.fixture(scope="module")
def config():
    return preset("robust", particles=N, seed=5)


@pytest.fixture(scope="module")
def events(clip, config):
    """A second run with the same seed (the tracker is deterministic): the events."""
    seen = {}
    run(clip, config, observers=[lambda e, img: seen.__setitem__(e.frame, e)])
    return seen


@pytest.fixture(scope="module")
def recorded(clip, config, tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    rr.set_strict_mode(True)
    with Recorder(path, clip, config, command=["jcmm-viz", "clip.avi", "-n", str(N)]) as recorder:
        result = run(clip, config, observers=[recorder])
        recorder.finish(result)
    assert not any(p.name.endswith(".tmp") for p in path.parent.iterdir())
    return path, load(path), result


def test_file_verifies_and_has_every_frame(recorded):
    path, store, result = recorded
    verify(path)
    assert result.frames == FRAMES
    assert frames_of(store, "/world/particles/right_elbow") == list(range(FRAMES))
    assert frames_of(store, "/world/camera/image/video") == list(range(FRAMES))
    time = store.reader(index="frame", contents="/world/estimate").to_arrow_table().column("time")
    assert time.to_pylist()[AT].total_seconds() == pytest.approx(AT / 25.0)


def test_particles_and_weights_match_the_tracker(recorded, events, clip):
    _, store, _ = recorded
    event = events[AT]
    tracked = [s for s in event.joints if s.n_particles]
    assert [s.name for s in tracked] == ["right_elbow", "right_wrist"]
    for step in tracked:
        entity = f"/world/particles/{step.name}"
        r = row(store, entity, AT)
        positions = np.array(r[f"{entity}:Points3D:positions"])
        weights = np.array(r[f"{entity}:Particle:weight"])
        ll = np.array(r[f"{entity}:Particle:log_likelihood"])
        assert positions.shape == (N, 3)
        assert len(r[f"{entity}:Points3D:colors"]) == N
        assert len(r[f"{entity}:Points3D:radii"]) == N
        assert weights.sum() == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_array_equal(weights, step.weights)
        np.testing.assert_allclose(positions, step.particles, rtol=1e-6)
        np.testing.assert_allclose(ll, step.log_likelihoods, rtol=1e-6)
        assert r[f"{entity}:Particle:visible"] == step.visible.tolist()
        # the 2D overlays: projected particles and ONE entity of N closed rectangles
        p2d = f"/world/camera/image/particles/{step.name}"
        uv = np.array(row(store, p2d, AT)[f"{p2d}:Points2D:positions"], dtype=float)
        np.testing.assert_allclose(uv, step.projected, rtol=1e-5)
        rects = f"/world/camera/image/rects/{step.name}"
        strips = np.array(row(store, rects, AT)[f"{rects}:LineStrips2D:strips"])
        assert strips.shape == (N, 5, 2)
        np.testing.assert_array_equal(strips[:, 0], strips[:, 4])
        np.testing.assert_allclose(strips[:, :4], step.rects, rtol=1e-5)
        sphere = f"/world/constraints/{step.name}"
        s = row(store, sphere, AT)
        np.testing.assert_allclose(
            s[f"{sphere}:Ellipsoids3D:centers"][0], step.sphere_centre, rtol=1e-6
        )
        np.testing.assert_allclose(
            s[f"{sphere}:Ellipsoids3D:half_sizes"][0], [step.sphere_radius] * 3, rtol=1e-6
        )
        ess = row(store, f"/metrics/ess/{step.name}", AT)[
            f"/metrics/ess/{step.name}:Scalars:scalars"
        ]
        assert ess == [pytest.approx(step.ess)]
    # the held root has no particle entity at all
    assert "/world/particles/right_shoulder" not in store.schema().entity_paths()


def test_estimate_ground_truth_errors(recorded, events, clip):
    _, store, _ = recorded
    event = events[AT]
    est = row(store, "/world/estimate", AT)
    np.testing.assert_allclose(est["/world/estimate:Points3D:positions"], event.estimate, rtol=1e-6)
    assert est["/world/estimate:Points3D:keypoint_ids"] == [0, 1, 2]
    gt = row(store, "/world/ground_truth", AT)
    np.testing.assert_allclose(
        gt["/world/ground_truth:Points3D:positions"], clip.ground_truth_at(AT), rtol=1e-6
    )
    gt2 = row(store, "/world/camera/image/ground_truth", AT)
    np.testing.assert_allclose(
        gt2["/world/camera/image/ground_truth:Points2D:positions"], event.ground_truth_px, rtol=1e-5
    )
    err = row(store, "/metrics/error/right_wrist", AT)["/metrics/error/right_wrist:Scalars:scalars"]
    diff = event.estimate[2] - event.ground_truth[2]
    np.testing.assert_allclose(err, [*diff, np.linalg.norm(diff)], rtol=1e-9)
    flags = row(store, "/metrics/flags", AT)["/metrics/flags:Scalars:scalars"]
    assert flags == [float(event.joints[1].resampled), float(event.joints[1].fallback)] + [
        float(event.joints[2].resampled),
        float(event.joints[2].fallback),
    ]


def test_camera_context_properties_blueprint_summary(recorded, clip, config):
    path, store, result = recorded
    cam = static(store, "/world/camera/**")
    np.testing.assert_allclose(
        cam["/world/camera:Transform3D:translation"][0], clip.camera.t, rtol=1e-6
    )
    np.testing.assert_allclose(
        np.array(cam["/world/camera/image:Pinhole:image_from_camera"][0]).reshape(3, 3).T,
        clip.camera.K,
        rtol=1e-6,
    )
    assert cam["/world/camera/image:Pinhole:resolution"][0] == list(clip.camera.image_size)
    world = static(store, "/world")
    assert world["/world:AnnotationContext:context"]
    assert world["/world:ViewCoordinates:xyz"]
    props = static(store, "/__properties/**")
    digests = clip.sha256()
    assert props["property:clip:video_sha256"] == [digests["video"]]
    assert props["property:clip:sidecar_sha256"] == [digests["sidecar"]]
    assert props["property:clip:frame_count"] == [FRAMES]
    assert props["property:clip:video"] == ["clip.avi"]
    assert props["property:software:rerun_sdk"] == [rr.__version__]
    assert props["property:command:command_line"] == [f"jcmm-viz clip.avi -n {N}"]
    for key, value in config.as_dict().items():
        stored = props[f"property:tracker:{key}"]
        assert stored == (value if isinstance(value, list) else [value]), key
    blueprints = rr.chunk.RrdReader(str(path)).blueprints()
    assert [b.application_id for b in blueprints] == ["jcmm_viz"]
    text = static(store, "/summary")["/summary:TextDocument:text"][0]
    assert "| right_wrist |" in text and rr.__version__ in text and digests["video"] in text
    wrist = result.metrics.summary()["right_wrist"]
    assert f"{wrist.mean_3d:.1f}" in text
    assert format_joint_table_markdown(result.metrics.summary()) in text  # the track table's rows


def test_no_video_has_no_image(clip, config, tmp_path):
    path = tmp_path / "nv.rrd"
    with Recorder(path, clip, config, video=False) as recorder:
        recorder.finish(run(clip, config, stop=4, observers=[recorder]))
    store = load(path)
    columns = store.reader(index="frame", contents="/world/camera/**").to_arrow_table().schema.names
    assert not any("EncodedImage" in c for c in columns)
    assert frames_of(store, "/world/particles/right_elbow") == [0, 1, 2, 3]
    assert "/world/camera/image:Pinhole:resolution" in static(store, "/world/camera/**")


def test_error_part_way_keeps_a_valid_file(clip, config, tmp_path):
    """An exception in the middle: the context manager sends what it had and closes."""
    path = tmp_path / "broken.rrd"
    path.write_bytes(b"an older recording")

    def boom(event, image):
        if event.frame == 5:
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        with Recorder(path, clip, config) as recorder:
            assert path.read_bytes() == b"an older recording"  # untouched while recording
            run(clip, config, observers=[recorder, boom])
    verify(path)
    store = load(path)
    assert frames_of(store, "/world/particles/right_wrist") == [0, 1, 2, 3, 4, 5]
    assert "RuntimeError: boom" in static(store, "/summary")["/summary:TextDocument:text"][0]
    assert sorted(os.listdir(tmp_path)) == ["broken.rrd"]


def test_unwritable_output_is_one_clear_error(clip, config, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for target in (tmp_path / "missing" / "x.rrd", blocker / "x.rrd", tmp_path):
        with pytest.raises(RecordingError) as info:
            Recorder(target, clip, config)
        assert str(target) in str(info.value) and "\n" not in str(info.value)
    assert sorted(os.listdir(tmp_path)) == ["a_file"]


def test_two_roots_share_a_recording(clip, config, tmp_path):
    path = tmp_path / "both.rrd"
    with Recording(path) as recording:
        for i, (root, algorithm) in enumerate((("jcmm", "jcmm"), ("spf", "spf"))):
            cfg = config.replace(algorithm=algorithm, particles=6)
            with Recorder(recording, clip, cfg, root=root, shared=i == 0) as recorder:
                recorder.finish(run(clip, cfg, stop=3, observers=[recorder]))
    verify(path)
    store = load(path)
    paths = store.schema().entity_paths()
    for root in ("jcmm", "spf"):
        assert f"/{root}/world/particles/right_wrist" in paths
        assert f"/{root}/world/estimate" in paths
        assert f"/{root}/summary" in paths
        assert f"/world/camera/image/{root}/rects/right_wrist" in paths
        assert f"/{root}/metrics/error/right_wrist" in paths
    assert frames_of(store, "/world/camera/image/video") == [0, 1, 2]  # the video once
    props = static(store, "/__properties/**")
    assert props["property:tracker_jcmm:algorithm"] == ["jcmm"]
    assert props["property:tracker_spf:algorithm"] == ["spf"]


def test_lost_frames_on_the_timeline_and_in_the_summary(dark_clip, tmp_path):
    """The detector's verdicts: a `lost` text log per lost frame with the reasons, a 0/1
    series per tracked joint, the 100 mm threshold beside the error series, the summary."""
    from jcmm_viz.lost import LostDetector, frame_ranges
    from jcmm_viz.metrics import LOST_THRESHOLD_MM

    clip = load_clip(dark_clip)
    config = preset("robust", particles=N, seed=1)
    detector = LostDetector(config)
    path = tmp_path / "dark.rrd"
    with Recorder(path, clip, config, video=False, lost=detector) as recorder:
        result = run(clip, config, observers=[recorder], lost=detector)
        recorder.finish(result)
    verify(path)
    store = load(path)
    lost = detector.lost_frames
    assert set(range(11, 24)) <= set(lost["right_wrist"])
    any_lost = sorted(set(lost["right_elbow"]) | set(lost["right_wrist"]))
    assert frames_of(store, "/lost") == any_lost
    text = row(store, "/lost", 15)["/lost:TextLog:text"][0]
    assert text.startswith("frame 15: lost right_elbow (") and "right_wrist (" in text
    assert "likelihood" in text
    for joint in ("right_elbow", "right_wrist"):
        entity = f"/metrics/lost/{joint}"
        assert frames_of(store, entity) == list(range(24))
        table = store.reader(index="frame", contents=entity).to_arrow_table().to_pylist()
        flagged = [r["frame"] for r in table if r[f"{entity}:Scalars:scalars"] == [1.0]]
        assert flagged == lost[joint]
    assert "/metrics/lost/right_shoulder" not in store.schema().entity_paths()  # held
    threshold = row(store, "/metrics/error/threshold", 7)
    assert threshold["/metrics/error/threshold:Scalars:scalars"] == [LOST_THRESHOLD_MM]
    summary = static(store, "/summary")["/summary:TextDocument:text"][0]
    assert "## Lost frames" in summary
    wrist = detector.summary()["right_wrist"]
    assert (
        f"| right_wrist | {len(wrist.lost_frames)} of 23 | {wrist.first_lost} | "
        f"{frame_ranges(wrist.lost_frames)} |"
    ) in summary
    assert "| right_shoulder | held |" in summary


def test_the_viewer_to_spawn_is_found_beside_this_python(tmp_path, monkeypatch):
    """`venv/bin/jcmm-viz CLIP --spawn` without the venv activated: rerun-sdk's `rerun` is
    in venv/bin but not on PATH, and the SDK's spawn gave up ("Failed to find Rerun Viewer
    executable in PATH")."""
    import shutil

    from jcmm_viz import recording

    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    assert recording.viewer_executable() is None
    viewer = tmp_path / "rerun"
    viewer.write_text("#!/bin/sh\n")
    assert recording.viewer_executable() is None  # not executable
    viewer.chmod(0o755)
    assert recording.viewer_executable() == str(viewer)
    monkeypatch.setattr(shutil, "which", lambda name: "/usr/local/bin/rerun")
    assert recording.viewer_executable() == "/usr/local/bin/rerun"  # PATH first


def test_frames_without_ground_truth_show_none(tmp_path):
    # Rerun shows an entity's latest row: a frame without ground truth must clear it, or the
    # last frame's ground truth is drawn as if it were this one's.
    import json

    video, sidecar = write_clip(tmp_path, frames=8, seed=4, motion="frontal", name="part")
    data = json.loads(sidecar.read_text())
    data["ground_truth"] = data["ground_truth"][:3]  # frames 0-2 only
    sidecar.write_text(json.dumps(data))
    clip = load_clip(video)
    config = preset("robust", particles=N, seed=1)
    path = tmp_path / "part.rrd"
    with Recorder(path, clip, config, command=["jcmm-viz", "part.avi"]) as recorder:
        recorder.finish(run(clip, config, observers=[recorder]))
    store = load(path)
    for entity in ("/world/ground_truth", "/world/camera/image/ground_truth"):
        kind = "Points3D" if entity.startswith("/world/ground") else "Points2D"
        assert frames_of(store, entity) == list(range(8)), entity
        at2 = row(store, entity, 2)[f"{entity}:{kind}:positions"]
        at5 = row(store, entity, 5)[f"{entity}:{kind}:positions"]
        assert len(at2) == 3 and at5 == [], (entity, at5)
    np.testing.assert_allclose(
        row(store, "/world/ground_truth", 2)["/world/ground_truth:Points3D:positions"],
        clip.ground_truth_at(2),
        rtol=1e-6,
    )
