"""A multi-view clip's recording: one camera entity per view (``world/cameras/<name>``) with
its pose, pinhole, video and the 2D overlays projected into it; a grid of the views in the
blueprint. Read back with the SDK's own reader."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb
from click.testing import CliRunner
from test_recording import frames_of, load, row, static, verify

from jcmm_viz.cli.main import cli
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.likelihood import rect_corners
from jcmm_viz.pipeline import run
from jcmm_viz.recording import IMAGE_MOTION_COLOUR, Recorder, camera_views
from jcmm_viz.synth import write_clip

FRAMES = 6
N = 10
AT = 4  # the frame the tests look at
NAMES = ["C1", "C2", "C3"]


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    out = tmp_path_factory.mktemp("views")
    _, sidecar = write_clip(out, frames=FRAMES, seed=3, motion="frontal", views=3, name="clip")
    return load_clip(sidecar)


@pytest.fixture(scope="module")
def recorded(clip, tmp_path_factory):
    """The recording, and the events and images the recorder saw (the same run)."""
    config = preset("robust", particles=N, seed=5)
    path = tmp_path_factory.mktemp("rec") / "views.rrd"
    seen = {}
    with Recorder(path, clip, config, command=["jcmm-viz", "clip.json"]) as recorder:
        result = run(
            clip,
            config,
            observers=[recorder, lambda e, images: seen.__setitem__(e.frame, (e, images))],
        )
        recorder.finish(result)
    return path, load(path), seen, config


def test_one_camera_entity_per_view(recorded, clip):
    path, store, seen, _ = recorded
    verify(path)
    assert [v.name for v in clip.views] == NAMES
    paths = store.schema().entity_paths()
    assert not any(p.startswith("/world/camera/") or p == "/world/camera" for p in paths)
    for view in clip.views:
        base = f"/world/cameras/{view.name}"
        cam = static(store, f"{base}/**")
        # the pose: world -> camera as ChildFromParent, R stored column-major
        np.testing.assert_allclose(
            cam[f"{base}:Transform3D:translation"][0], view.camera.t, rtol=1e-6
        )
        np.testing.assert_allclose(
            np.array(cam[f"{base}:Transform3D:mat3x3"][0]).reshape(3, 3).T,
            view.camera.R,
            atol=1e-6,
        )
        assert cam[f"{base}:Transform3D:relation"] == [2]  # ChildFromParent
        np.testing.assert_allclose(
            np.array(cam[f"{base}/image:Pinhole:image_from_camera"][0]).reshape(3, 3).T,
            view.camera.K,
            rtol=1e-6,
        )
        assert cam[f"{base}/image:Pinhole:resolution"][0] == list(view.camera.image_size)
        np.testing.assert_allclose(cam[f"{base}/image:Camera:distortion"], view.camera.dist)
        # the view's video: a JPEG at every clip frame, and it is this view's frame
        assert frames_of(store, f"{base}/image/video") == list(range(FRAMES))
        blob = row(store, f"{base}/image/video", AT)[f"{base}/image/video:EncodedImage:blob"][0]
        decoded = cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR)
        images = seen[AT][1]
        assert isinstance(images, tuple) and len(images) == 3
        errors = [np.abs(decoded.astype(float) - image).mean() for image in images]
        assert int(np.argmin(errors)) == view_index(clip, view.name), errors
        assert min(errors) < 4.0, errors


def view_index(clip, name: str) -> int:
    return [v.name for v in clip.views].index(name)


def test_overlays_are_projected_into_each_view(recorded, clip):
    _, store, seen, config = recorded
    event = seen[AT][0]
    h = config.arm_height_for(len(clip.views))
    tracked = [s for s in event.joints if s.n_particles]
    assert [s.name for s in tracked] == ["right_elbow", "right_wrist"]
    for i, view in enumerate(clip.views):
        image = f"/world/cameras/{view.name}/image"
        camera = view.camera
        est_px = camera.project(event.estimate)[0]
        for step in tracked:
            p2d = f"{image}/particles/{step.name}"
            got = np.array(row(store, p2d, AT)[f"{p2d}:Points2D:positions"], dtype=np.float32)
            expected = camera.project(step.particles)[0]
            assert got.shape == (N, 2)
            if i == 0:
                # the first view's are the event's own pixels (what the tracker scored)
                np.testing.assert_array_equal(got, step.projected.astype(np.float32))
                np.testing.assert_allclose(got, expected, rtol=1e-5)
            else:
                np.testing.assert_array_equal(got, expected.astype(np.float32))
            rects = f"{image}/rects/{step.name}"
            strips = np.array(row(store, rects, AT)[f"{rects}:LineStrips2D:strips"])
            assert strips.shape == (N, 5, 2)  # N closed rectangles per joint per view
            np.testing.assert_array_equal(strips[:, 0], strips[:, 4])
            if i == 0:
                corners = step.rects
            else:
                corners = rect_corners(
                    np.broadcast_to(est_px[step.parent], expected.shape), expected, h
                )
            np.testing.assert_allclose(strips[:, :4], corners, rtol=1e-5)
        est = row(store, f"{image}/estimate", AT)[f"{image}/estimate:Points2D:positions"]
        np.testing.assert_allclose(est, est_px, rtol=1e-5)
        gt = row(store, f"{image}/ground_truth", AT)[f"{image}/ground_truth:Points2D:positions"]
        np.testing.assert_allclose(gt, camera.project(clip.ground_truth_at(AT))[0], rtol=1e-5)
        for entity in ("estimate", "ground_truth", "particles/right_wrist", "rects/right_elbow"):
            assert frames_of(store, f"{image}/{entity}") == list(range(FRAMES))
    # the views really differ: the same particles land elsewhere in C2 than in C1
    p = "particles/right_wrist"
    c1 = row(store, f"/world/cameras/C1/image/{p}", AT)[
        f"/world/cameras/C1/image/{p}:Points2D:positions"
    ]
    c2 = row(store, f"/world/cameras/C2/image/{p}", AT)[
        f"/world/cameras/C2/image/{p}:Points2D:positions"
    ]
    assert np.abs(np.array(c1) - np.array(c2)).max() > 20.0


def test_a_root_is_drawn_as_its_patch_in_every_view(clip):
    """A tracked root's rectangles: the square patch around its pixel, in each view."""
    from jcmm_viz.recording import view_pixels

    config = preset("robust", particles=N, seed=5, track_root=True)
    seen = {}
    run(clip, config, stop=3, observers=[lambda e, images: seen.__setitem__(e.frame, e)])
    event = seen[2]
    root = event.joints[0]
    assert root.parent < 0 and root.n_particles == N
    h = config.arm_height_for(len(clip.views))
    for view in camera_views(clip)[1:]:
        px = view_pixels(event, view, h)
        uv = view.camera.project(root.particles)[0]
        np.testing.assert_array_equal(px.particles[0], uv)
        np.testing.assert_array_equal(
            px.rects[0], rect_corners(uv - (h, 0.0), uv + (h, 0.0), 2.0 * h)
        )


def blueprint_views(path) -> tuple[dict, dict]:
    """The recording's blueprint: container id -> (kind, contents), view id -> (class, origin)."""
    reader = rr.chunk.RrdReader(str(path))
    (entry,) = reader.blueprints()
    rows = reader.stream(store=entry).collect().reader(index="blueprint").to_arrow_table()
    merged = {}
    for r in rows.to_pylist():
        merged.update({k: v for k, v in r.items() if v is not None})
    containers, views = {}, {}
    for key, value in merged.items():
        entity, _, component = key.partition(":")
        if component == "ContainerBlueprint:container_kind":
            contents = merged.get(f"{entity}:ContainerBlueprint:contents", [])
            containers[entity.lstrip("/")] = (value[0], contents)
        elif component == "ViewBlueprint:class_identifier":
            views[entity.lstrip("/")] = (
                value[0],
                merged[f"{entity}:ViewBlueprint:space_origin"][0],
            )
    return containers, views


def test_blueprint_has_a_grid_of_the_views_beside_3d(recorded):
    path = recorded[0]
    containers, views = blueprint_views(path)
    grids = [
        c for kind, c in containers.values() if kind == rrb.components.ContainerKind.Grid.value
    ]
    assert len(grids) == 1
    (grid,) = grids
    assert [views[v] for v in grid] == [("2D", f"/world/cameras/{n}/image") for n in NAMES]
    grid_id = next(k for k, (_, c) in containers.items() if c == grid)
    beside = [c for _, c in containers.values() if f"{grid_id}" in c]
    assert len(beside) == 1 and any(views.get(v, ("",))[0] == "3D" for v in beside[0])


def test_a_one_view_clip_keeps_world_camera(clip):
    one = clip.with_views(["C2"])
    assert [v.path for v in camera_views(one)] == ["world/camera"]
    assert [v.path for v in camera_views(clip)] == [f"world/cameras/{n}" for n in NAMES]


def test_cli_records_every_view_and_a_one_view_pick_keeps_world_camera(clip, tmp_path):
    sidecar = clip.sidecar_path
    runner = CliRunner()
    out = tmp_path / "cli.rrd"
    res = runner.invoke(cli, [str(sidecar), "-o", str(out), "-n", "6", "--frames", "0:3"])
    assert res.exit_code == 0, res.output
    store = load(out)
    for name in NAMES:
        assert frames_of(store, f"/world/cameras/{name}/image/video") == [0, 1, 2]
    one = tmp_path / "one.rrd"
    res = runner.invoke(
        cli, [str(sidecar), "-o", str(one), "-n", "6", "--frames", "0:3", "--views", "C3"]
    )
    assert res.exit_code == 0, res.output
    store = load(one)
    paths = store.schema().entity_paths()
    assert not any(p.startswith("/world/cameras") for p in paths)
    assert frames_of(store, "/world/camera/image/video") == [0, 1, 2]
    assert "/world/camera/image/particles/right_wrist" in paths
    cam = static(store, "/world/camera/**")
    c3 = clip.views[2].camera
    np.testing.assert_allclose(cam["/world/camera:Transform3D:translation"][0], c3.t, rtol=1e-6)
    containers, views = blueprint_views(one)
    grid = rrb.components.ContainerKind.Grid.value
    assert not [kind for kind, _ in containers.values() if kind == grid]
    assert [v for v in views.values() if v[0] == "2D"] == [("2D", "/world/camera/image")]


def test_each_views_frames_are_aligned_on_the_clip_frame(clip, tmp_path):
    """A view whose video starts 2 frames earlier (``frame_offset: 2``): its image at clip
    frame f is its video frame f + 2. Each video frame of that view is stamped with a grey
    patch of level 20 * (video frame) to tell them apart."""
    folder = Path(clip.sidecar_path).parent
    data = json.loads(Path(clip.sidecar_path).read_text())
    c2 = data["views"][1]
    source = cv2.VideoCapture(str(folder / c2["video"]))
    frames = [source.read()[1] for _ in range(FRAMES)]
    source.release()
    shifted = [frames[0], frames[0], *frames]  # video frame k = clip frame k - 2
    video = tmp_path / "clip_C2_early.avi"
    size = tuple(clip.views[1].camera.image_size)
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, size)
    for k, frame in enumerate(shifted):
        frame = frame.copy()
        frame[:40, :40] = 20 * k
        writer.write(frame)
    writer.release()
    for view in data["views"]:
        view["video"] = str(folder / view["video"])
    c2.update(video=str(video), frame_offset=2)
    sidecar = tmp_path / "early.json"
    sidecar.write_text(json.dumps(data))
    early = load_clip(sidecar)
    assert [v.frame_offset for v in early.views] == [0, 2, 0]
    config = preset("robust", particles=N, seed=5)
    path = tmp_path / "early.rrd"
    with Recorder(path, early, config) as recorder:
        recorder.finish(run(early, config, stop=4, observers=[recorder]))
    store = load(path)
    image = "/world/cameras/C2/image/video"
    assert frames_of(store, image) == [0, 1, 2, 3]
    for f in range(4):
        blob = row(store, image, f)[f"{image}:EncodedImage:blob"][0]
        decoded = cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR)
        patch = decoded[5:35, 5:35].astype(float).mean()
        assert abs(patch - 20 * (f + 2)) < 6.0, (f, patch)


def test_a_tracked_roots_image_motion_is_drawn_in_each_view(clip, tmp_path):
    """The tracks a root's image-motion step came from (``JointStep.image_motion``) are one
    2-point strip each under the view's image, frame by frame; a frame where a view has none
    holds none; the style is static."""
    config = preset("robust", particles=N, seed=5, track_root=True)
    path = tmp_path / "flow.rrd"
    seen = {}
    with Recorder(path, clip, config) as recorder:
        result = run(
            clip, config, observers=[recorder, lambda e, images: seen.__setitem__(e.frame, e)]
        )
        recorder.finish(result)
    store = load(path)
    drawn = 0
    for view_index, name in enumerate(NAMES):
        entity = f"/world/cameras/{name}/image/image_motion"
        frames = [f for f in range(FRAMES) if view_index in seen[f].joints[0].image_motion]
        if not frames:
            continue
        assert static(store, entity)[f"{entity}:LineStrips2D:colors"] == [
            int.from_bytes(bytes((*IMAGE_MOTION_COLOUR, 255)), "big")
        ]
        for f in range(1, FRAMES):
            strips = row(store, entity, f)[f"{entity}:LineStrips2D:strips"] or []
            tracks = seen[f].joints[0].image_motion.get(view_index)
            if tracks is None:
                assert strips == []
                continue
            drawn += 1
            np.testing.assert_allclose(np.array(strips), tracks, rtol=1e-6)
    assert drawn >= FRAMES - 1  # the rendered body has corners in at least one view a frame
    assert not seen[0].joints[0].image_motion  # nothing to follow at the start frame


def test_a_multi_view_run_is_named_by_its_sidecar_and_views(recorded, clip, tmp_path):
    """The first view's video alone ("clip_C1.avi") would read as a one-view run."""
    title = "clip.json (3 views: C1, C2, C3)"
    assert clip.title == title
    assert clip.with_views(["C2"]).title == "clip_C2.avi"
    path, store, _, _ = recorded
    text = static(store, "/summary")["/summary:TextDocument:text"][0]
    assert text.startswith(f"# {title}: JCMMPF")
    digests = clip.sha256()["views"]
    for view in clip.views:
        assert (
            f"| view {view.name} | `{view.video_path.name}`, SHA-256 `{digests[view.name]}` |"
            in text
        )
    assert "| video |" not in text
    name = store.reader(index=None, contents="/__properties").to_arrow_table()
    assert name.column("property:RecordingInfo:name").to_pylist() == [[title]]
    res = CliRunner().invoke(cli, ["track", str(clip.sidecar_path), "-n", "6", "--frames", "0:3"])
    assert res.exit_code == 0, res.output
    assert res.output.startswith(f"{title}  algorithm=jcmm preset=robust N=6 seed=0 frames=3\n")


def test_several_views_see_the_depth_of_a_tracked_root(clip, capsys):
    from jcmm_viz.cli.options import clip_notes

    clip_notes(preset("robust", track_root=True), clip)
    assert capsys.readouterr().err == ""
    clip_notes(preset("robust", track_root=True), clip.with_views(["C2"]))
    assert capsys.readouterr().err.startswith("note: one view sees no depth")


def test_each_views_image_size_is_recorded_and_shown(recorded, clip):
    from jcmm_viz.cli.inspect import _image_sizes, describe, format_text
    from jcmm_viz.rrd import open_recording

    opened = open_recording(recorded[0])
    sizes = ["x".join(map(str, view.camera.image_size)) for view in clip.views]
    assert [view.image_size for view in opened.views] == sizes
    info = describe(opened)
    text = format_text(info, {})
    for view, size in zip(clip.views, sizes, strict=True):
        assert f"    {view.name}  {view.video_path.name}  {size}\n" in text.replace(
            f"  (path {view.video_path})", ""
        )
    assert f" fps, {sizes[0]}\n" in text  # one size for all: said once
    # Views of two sizes (the real footage's cam03 and cam04 decode at 1088x1920):
    views = [
        {"name": "cam01", "image_size": "1080x1920"},
        {"name": "cam03", "image_size": "1088x1920"},
        {"name": "cam04", "image_size": "1088x1920"},
    ]
    shown = _image_sizes({"image_size": [1080, 1920]}, views)
    assert shown == "1080x1920 (cam01), 1088x1920 (cam03, cam04)"
    # A recording made before the sizes were stored: the clip's one size.
    assert _image_sizes({"image_size": [640, 480]}, [{"name": "camera", "image_size": ""}]) == (
        "640x480"
    )
