"""The multi-view clip ``jcmm-clip/2`` and HumanEva-I ``.cal`` cameras: loading, frame
alignment, the refusals (one line naming the file), and the CLI's ``--views`` and ``--camera``.

The clips are rendered here: tiny MJPG videos whose frames are painted with their own frame
number (a flat grey level), so that which file frame a view delivered can be read back.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import ARM_JOINTS, ARM_PARENTS, ARM_POSITIONS, CLIP_SIZE, two_view_sidecar

from jcmm_viz import synth
from jcmm_viz.camera import Camera
from jcmm_viz.cli.main import cli
from jcmm_viz.clip import (
    CAL_NUMBERS,
    LARGE_FRAME_PIXELS,
    Clip,
    View,
    _open_video,
    load_clip,
    parse_sidecar,
    read_cal,
)
from jcmm_viz.errors import ClipError
from jcmm_viz.readahead import THREAD_NAME

# ---------------------------------------------------------------------------------------------
# Rendering multi-view clips

#: Where each test view's camera stands (all look at the arm, about 2.5 m away).
EYES = {
    "C1": [0.0, -2500.0, 1200.0],
    "C2": [2500.0, 0.0, 1200.0],
    "C3": [-2500.0, 0.0, 1200.0],
    "C4": [0.0, 2500.0, 1200.0],
}


def view_camera(name: str, size: tuple[int, int] = CLIP_SIZE) -> Camera:
    width, height = size
    K = np.array([[60.0, 0.0, (width - 1) / 2], [0.0, 60.0, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return Camera.look_at(
        eye=EYES[name], target=[0.0, 0.0, 1200.0], up=[0.0, 0.0, 1.0], K=K, image_size=size
    )


def cal_text(camera: Camera) -> str:
    """``camera`` as a HumanEva-I .cal file (``repr`` keeps every float exact)."""
    K = camera.K
    numbers = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1] / K[0, 0], *camera.dist]
    numbers += [*camera.R.ravel(), *camera.t]
    return "\n".join(repr(float(v)) for v in numbers) + "\n"


def painted(index: int, size: tuple[int, int]) -> np.ndarray:
    """Frame ``index`` of a test video: one flat grey level that survives MJPG."""
    return np.full((size[1], size[0], 3), 20 + 12 * index, np.uint8)


def painted_index(image: np.ndarray) -> int:
    return int(round((float(image.mean()) - 20) / 12))


def write_avi(path: Path, frames: int, size: tuple[int, int], fps: float = 25.0) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert writer.isOpened()
    try:
        for i in range(frames):
            writer.write(painted(i, size))
    finally:
        writer.release()


@dataclass
class V:
    """One view to render: its name, video length, offset, size, frame rate, camera form."""

    name: str
    frames: int = 6
    offset: int | None = None
    size: tuple[int, int] = CLIP_SIZE
    fps: float = 25.0
    cal: bool = False


@dataclass
class MultiClip:
    sidecar: Path
    data: dict[str, Any]
    videos: dict[str, Path] = field(default_factory=dict)
    cameras: dict[str, Camera] = field(default_factory=dict)

    def write(self) -> None:
        self.sidecar.write_text(json.dumps(self.data, indent=1))


@pytest.fixture
def make_views(tmp_path: Path):
    """``make_views(V("C1"), V("C2", offset=2), gt_frames=1, mutate=fn)``: a jcmm-clip/2
    bundle ``trial.json`` with ``trial_<name>.avi`` per view (camera ``C<n>.cal`` for
    ``cal=True``)."""

    def make(*views: V, gt_frames: int = 1, mutate=None) -> MultiClip:
        views = views or (V("C1"), V("C2"), V("C3"))
        clip = MultiClip(tmp_path / "trial.json", {})
        entries = []
        for view in views:
            video = tmp_path / f"trial_{view.name}.avi"
            write_avi(video, view.frames, view.size, view.fps)
            camera = view_camera(view.name, view.size)
            clip.videos[view.name], clip.cameras[view.name] = video, camera
            entry: dict[str, Any] = {"name": view.name, "video": video.name}
            if view.cal:
                (tmp_path / f"{view.name}.cal").write_text(cal_text(camera))
                entry["camera"] = f"{view.name}.cal"
            else:
                entry["camera"] = camera.as_json()
            if view.offset is not None:
                entry["frame_offset"] = view.offset
            entries.append(entry)
        base = np.array(ARM_POSITIONS)
        clip.data = {
            "schema": "jcmm-clip/2",
            "fps": 25.0,
            "units": "mm",
            "views": entries,
            "joints": list(ARM_JOINTS),
            "parents": list(ARM_PARENTS),
            "ground_truth": [(base + [10.0 * f, 0, 0]).tolist() for f in range(gt_frames)],
        }
        if mutate is not None:
            mutate(clip.data)
        clip.write()
        return clip

    return make


def refused(clip: MultiClip | Path, **kwargs) -> ClipError:
    path = clip.sidecar if isinstance(clip, MultiClip) else clip
    with pytest.raises(ClipError) as info:
        load_clip(path, **kwargs)
    text = str(info.value)
    assert "\n" not in text and "\r" not in text
    return info.value


def _same_camera(a: Camera, b: Camera) -> None:
    for name in ("K", "R", "t", "dist"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.image_size == b.image_size


# ---------------------------------------------------------------------------------------------
# Loading


def test_multi_view_clip_loads(make_views):
    files = make_views(V("C1"), V("C2", size=(80, 60)), V("C3", cal=True))
    clip = load_clip(files.sidecar)

    assert [v.name for v in clip.views] == ["C1", "C2", "C3"]
    assert all(isinstance(v, View) for v in clip.views)
    assert [v.video_path for v in clip.views] == [files.videos[n] for n in ("C1", "C2", "C3")]
    assert [(v.frame_offset, v.frame_count) for v in clip.views] == [(0, 6)] * 3
    for view in clip.views:
        _same_camera(view.camera, files.cameras[view.name])
    assert clip.views[1].camera.image_size == (80, 60)
    assert clip.views[2].camera.image_size == CLIP_SIZE  # a .cal camera: the video's size
    assert clip.camera is clip.views[0].camera
    assert clip.video_path == clip.views[0].video_path
    assert clip.frame_count == 6 and clip.notes == () and clip.fps == 25.0
    assert clip.sha256() == {
        "video": hashlib.sha256(files.videos["C1"].read_bytes()).hexdigest(),
        "sidecar": hashlib.sha256(files.sidecar.read_bytes()).hexdigest(),
        "views": {
            n: hashlib.sha256(files.videos[n].read_bytes()).hexdigest() for n in ("C1", "C2", "C3")
        },
    }
    # The path may be given as the sidecar, or as None plus the sidecar.
    assert [v.name for v in load_clip(None, files.sidecar).views] == ["C1", "C2", "C3"]


def test_one_view_clip_is_a_clip_with_one_view(make_clip):
    files = make_clip(frames=5)
    clip = load_clip(files.video)
    assert clip.views == (View("camera", files.video, clip.camera, 0, 5),)
    assert clip.notes == ()
    assert set(clip.sha256()) == {"video", "sidecar"}
    together = list(clip.view_frames())
    alone = list(clip.frames())
    assert [i for i, _ in together] == [i for i, _ in alone] == [0, 1, 2, 3, 4]
    for (_, images), (_, image) in zip(together, alone, strict=True):
        assert len(images) == 1
        np.testing.assert_array_equal(images[0], image)
    again = load_clip(files.video, views=["camera"]).views
    assert [(v.name, v.video_path, v.frame_count) for v in again] == [("camera", files.video, 5)]
    assert clip.with_views(["camera"]).frame_count == 5


def test_a_clip_built_by_hand_has_one_view(make_clip):
    """Clip(...) without views, and dataclasses.replace of camera/video_path, keep view 0
    what camera and video_path say."""
    import dataclasses

    clip = load_clip(make_clip().video)
    bare = Clip(
        clip.sidecar_path,
        clip.video_path,
        clip.fps,
        clip.camera,
        clip.skeleton,
        clip.ground_truth,
        clip.frame_count,
    )
    assert bare.views == clip.views
    other = dataclasses.replace(clip.camera, image_size=(80, 48))
    moved = dataclasses.replace(clip, camera=other)
    assert moved.views[0].camera is other and moved.camera is other


def test_frame_offset_aligns_the_views(make_views):
    """View frame = clip frame + frame_offset: the painted numbers say which file frame."""
    offsets = {"C1": 0, "C2": 2, "C3": 1}
    files = make_views(V("C1", 8), V("C2", 10, offset=2), V("C3", 9, offset=1))
    clip = load_clip(files.sidecar)
    assert clip.frame_count == 8 and clip.notes == ()  # 8 clip frames in every view

    seen = list(clip.view_frames())
    assert [i for i, _ in seen] == list(range(8))
    for i, images in seen:
        assert [painted_index(im) for im in images] == [i + offsets[n] for n in ("C1", "C2", "C3")]
    # From the middle: the views seek to their own frames.
    middle = list(clip.view_frames(3, 6))
    assert [(i, [painted_index(im) for im in ims]) for i, ims in middle] == [
        (i, [i, i + 2, i + 1]) for i in (3, 4, 5)
    ]
    # frames() is the first view's, offset included.
    c2 = clip.with_views(["C2", "C1"])
    assert [(i, painted_index(im)) for i, im in c2.frames(1, 4)] == [(1, 3), (2, 4), (3, 5)]
    assert [painted_index(im) for _, im in clip.frames()] == list(range(8))


@pytest.mark.parametrize("depth", [1, 2])
def test_view_frames_read_ahead_gives_the_same_images(make_views, depth):
    files = make_views(V("C1", 7), V("C2", 8, offset=1), V("C3", 7, size=(80, 60)))
    clip = load_clip(files.sidecar)
    inline = list(clip.view_frames(0, None, read_ahead=0))
    before = {t for t in threading.enumerate() if t.name == THREAD_NAME}
    stream = clip.view_frames(read_ahead=depth)
    ahead = [next(stream)]
    running = {t for t in threading.enumerate() if t.name == THREAD_NAME} - before
    assert len(running) == 3  # one decoding thread per view
    ahead += list(stream)
    assert [i for i, _ in ahead] == [i for i, _ in inline] == list(range(7))
    for (_, a), (_, b) in zip(ahead, inline, strict=True):
        assert len(a) == len(b) == 3
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    assert not any(t.is_alive() for t in running)

    # Closing part-way stops every view's thread.
    stream = clip.view_frames(read_ahead=depth)
    next(stream)
    running = {t for t in threading.enumerate() if t.name == THREAD_NAME} - before
    stream.close()
    assert running and not any(t.is_alive() for t in running)

    for start, stop in ((0, 8), (-1, 2), (3, 2)):
        with pytest.raises(ValueError):
            clip.view_frames(start, stop)


def test_view_frames_error_names_the_view_that_failed(make_views):
    files = make_views(V("C1"), V("C2"))
    clip = load_clip(files.sidecar)
    write_avi(files.videos["C2"], 6, (32, 24))  # the file changes under the loaded clip
    for depth in (0, 2):
        stream = clip.view_frames(read_ahead=depth)
        with pytest.raises(ClipError) as info:
            list(stream)
        assert str(info.value) == (
            f"{files.videos['C2']}: frame 0 is 32x24 pixels, but the image_size of view C2's "
            f"camera (trial.json) is [64, 48] (width, height)"
        )


def test_the_shortest_view_sets_the_length_with_one_note(make_views):
    files = make_views(V("C1", 6), V("C2", 4), V("C3", 7, offset=2), gt_frames=4)
    clip = load_clip(files.sidecar)
    assert clip.frame_count == 4
    assert clip.notes == (
        f"{files.sidecar}: the views have different lengths (C1: 6, C2: 4, C3: 5 = 7 - "
        f"frame_offset 2 clip frames); the clip is the 4 frames all of them have",
    )
    assert len(list(clip.view_frames())) == 4
    # Without the shortest view the clip is longer, and the note follows the views.
    longer = clip.with_views(["C3", "C1"])
    assert longer.frame_count == 5 and "C3: 5 = 7 - frame_offset 2, C1: 6" in longer.notes[0]
    assert clip.with_views(["C2"]).notes == ()


def test_with_views_picks_and_orders(make_views):
    files = make_views(V("C1"), V("C2"), V("C3"))
    clip = load_clip(files.sidecar)
    picked = clip.with_views(["C3", "C1"])
    assert [v.name for v in picked.views] == ["C3", "C1"]
    assert picked.camera is clip.views[2].camera and picked.video_path == files.videos["C3"]
    assert [v.name for v in clip.views] == ["C1", "C2", "C3"]  # the original is unchanged
    assert set(picked.sha256()["views"]) == {"C3", "C1"}
    assert set(clip.with_views(["C2"]).sha256()) == {"video", "sidecar"}

    for names, message in [
        (["C9"], "no view named 'C9'; the views are C1, C2, C3"),
        (["C1", "X", "Y"], "no views named 'X', 'Y'; the views are C1, C2, C3"),
        ([], "no views chosen; the views are C1, C2, C3"),
        (["C2", "C2"], "view 'C2' is chosen twice"),
    ]:
        with pytest.raises(ClipError) as info:
            clip.with_views(names)
        assert str(info.value) == f"{files.sidecar}: {message}"


def test_load_clip_views_opens_only_those(make_views):
    files = make_views(V("C1"), V("C2", 4), V("C3"))
    files.videos["C1"].unlink()
    clip = load_clip(files.sidecar, views=["C3", "C2"])
    assert [v.name for v in clip.views] == ["C3", "C2"] and clip.frame_count == 4
    assert len(clip.notes) == 1
    error = refused(files, views=["C2", "C5"])
    assert str(error) == f"{files.sidecar}: no view named 'C5'; the views are C1, C2, C3"


# ---------------------------------------------------------------------------------------------
# Refusals: one line, "<file>: <what>"


def test_duplicate_view_names(make_views):
    files = make_views(V("C1"), V("C2"), mutate=lambda d: d["views"][1].update(name="C1"))
    assert str(refused(files)) == (
        f"{files.sidecar}: views[1].name 'C1' is also the name of views[0]; view names must "
        f"be unique"
    )


def test_two_views_of_one_video(make_views):
    # A copied entry: the same images through two calibrations would count twice.
    def same_video(data):
        data["views"][2]["video"] = "./" + data["views"][0]["video"]

    files = make_views(V("C1"), V("C2"), V("C3"), mutate=same_video)
    video = files.videos["C1"].name
    assert str(refused(files)) == (
        f"{files.sidecar}: views[2].video './{video}' is also the video of views[0]; each view "
        f"needs its own camera's video"
    )


def test_missing_view_video(make_views):
    files = make_views(V("C1"), V("C2"))
    files.videos["C2"].unlink()
    error = refused(files)
    assert str(error) == f"{files.videos['C2']}: video not found (view C2 in trial.json)"
    assert error.path == str(files.videos["C2"])


def test_views_at_different_frame_rates(make_views):
    files = make_views(V("C1"), V("C2", fps=30.0), V("C3"))
    assert str(refused(files)) == (
        f"{files.sidecar}: the views' videos have different frame rates: C1 (trial_C1.avi) "
        f"25 fps, C2 (trial_C2.avi) 30 fps, C3 (trial_C3.avi) 25 fps; clip frame i must be the "
        f"same instant in every view, so convert them to one rate (the sidecar's fps is 25)"
    )
    # The sidecar's fps is the clip's, as for jcmm-clip/1: videos agreeing with each other
    # but not with it load (the container's rate is not trusted over the sidecar's).
    files = make_views(V("C1", fps=30.0), V("C2", fps=30.0))
    assert load_clip(files.sidecar).fps == 25.0


def test_one_view_video_rate_is_not_checked_against_the_sidecar(make_clip):
    files = make_clip(fps=30.0)  # the video says 25
    assert load_clip(files.video).fps == 30.0


def test_view_frame_size_differs_from_its_image_size(make_views):
    files = make_views(
        V("C1"), V("C2"), mutate=lambda d: d["views"][1]["camera"].update(image_size=[80, 60])
    )
    error = refused(files)
    assert str(error) == (
        f"{files.videos['C2']}: frame 0 is 64x48 pixels, but views[1].camera.image_size in "
        f"trial.json is [80, 60] (width, height)"
    )


def test_frame_offset_leaving_no_common_frames(make_views):
    files = make_views(V("C1"), V("C2", 5, offset=5))
    assert str(refused(files)) == (
        f"{files.sidecar}: views[1].frame_offset is 5, but view C2's video trial_C2.avi has 5 "
        f"frames (0..4): no clip frame is in every view"
    )


def test_empty_views(make_views):
    files = make_views(V("C1"), mutate=lambda d: d.update(views=[]))
    assert str(refused(files)) == (
        f"{files.sidecar}: views is empty; a jcmm-clip/2 clip needs at least one view"
    )


def test_ground_truth_longer_than_the_common_frames(make_views):
    files = make_views(V("C1", 6), V("C2", 4), gt_frames=5)
    assert str(refused(files)) == (
        f"{files.sidecar}: ground_truth has 5 frames but the clip has 4 (the frames all its "
        f"views have); ground_truth[i] is clip frame i, so it cannot be longer"
    )


def _view(i: int, **changes):
    def mutate(data):
        data["views"][i].update(changes)

    return mutate


def _drop(i: int, key: str):
    def mutate(data):
        del data["views"][i][key]

    return mutate


SIDECAR_CASES = [
    ("views-object", lambda d: d.update(views={"C1": {}}), "views must be an array of views"),
    ("view-list", lambda d: d["views"].__setitem__(1, []), "views[1] must be an object"),
    ("no-name", _drop(1, "name"), "views[1] has no key 'name'"),
    ("no-video", _drop(0, "video"), "views[0] has no key 'video'"),
    ("no-camera", _drop(1, "camera"), "views[1] has no key 'camera'"),
    ("name-empty", _view(1, name=" "), "views[1].name must be a non-empty string, got the string"),
    ("name-number", _view(1, name=2), "views[1].name must be a non-empty string, got the number 2"),
    ("name-comma", _view(0, name="C1,C2"), "views[0].name 'C1,C2' contains a comma"),
    ("video-null", _view(1, video=None), "views[1].video must be a file name, got null"),
    ("video-number", _view(1, video=3), "views[1].video must be a file name"),
    ("offset-negative", _view(1, frame_offset=-1), "views[1].frame_offset must be >= 0"),
    ("offset-fraction", _view(1, frame_offset=1.5), "views[1].frame_offset must be a whole"),
    ("offset-string", _view(1, frame_offset="2"), "views[1].frame_offset must be a number"),
    ("camera-number", _view(1, camera=3), "views[1].camera must be an object (or the path"),
    ("camera-json", _view(1, camera="C2.json"), "views[1].camera must be an object or the path"),
    ("top-camera", lambda d: d.update(camera={}), "camera is a jcmm-clip/1 key; in jcmm-clip/2"),
    ("top-video", lambda d: d.update(video="a.avi"), "video is a jcmm-clip/1 key"),
    ("no-views", lambda d: d.pop("views"), "missing key 'views'"),
    (
        "view-K",
        lambda d: d["views"][1]["camera"]["K"][1].__setitem__(0, 0.5),
        "views[1].camera.K[1][0] must be 0",
    ),
    (
        "view-size",
        lambda d: d["views"][1]["camera"].update(image_size=[64]),
        "views[1].camera.image_size must be [width, height]",
    ),
    (
        "view-dist",
        lambda d: d["views"][0]["camera"].update(dist=[0, 0]),
        "views[0].camera.dist must be an array of 5 numbers",
    ),
    (
        "behind-a-view",
        lambda d: d["views"][1]["camera"].update(t=[0.0, 0.0, -1e5]),
        "ground_truth[0][0] (right_shoulder) is behind the camera of view C2 (views[1].camera):",
    ),
]


@pytest.mark.parametrize(
    ("mutate", "phrase"), [c[1:] for c in SIDECAR_CASES], ids=[c[0] for c in SIDECAR_CASES]
)
def test_malformed_multi_view_sidecar(make_views, mutate, phrase):
    files = make_views(V("C1"), V("C2"), mutate=mutate)
    error = refused(files)
    assert str(error).startswith(f"{files.sidecar}: {phrase}"), str(error)


def test_view_camera_rules_are_the_cameras_own(make_views):
    reflection = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]
    files = make_views(
        V("C1"), V("C2"), mutate=lambda d: d["views"][1]["camera"].update(R=reflection)
    )
    cam = files.data["views"][1]["camera"]
    with pytest.raises(ValueError) as direct:
        Camera.from_calibration(cam["K"], cam["R"], cam["t"], cam["image_size"], cam["dist"])
    assert refused(files).reason == f"views[1].camera.{direct.value}"
    assert parse_sidecar(make_views(V("C1"), V("C2")).data, "x.json").views[1].location == (
        "views[1]"
    )


def test_video_given_with_a_multi_view_sidecar(make_views):
    files = make_views(V("C1"), V("C2"))
    with pytest.raises(ClipError) as info:
        load_clip(files.videos["C1"], files.sidecar)
    assert str(info.value) == (
        f"{files.sidecar}: a jcmm-clip/2 sidecar names the video of every view; give the "
        f"sidecar alone, without trial_C1.avi"
    )


# ---------------------------------------------------------------------------------------------
# .cal cameras

#: A hand-written HumanEva-I .cal: fc, cc, alpha_c, kc, Rc_ext (row-major), Tc_ext.
CAL = """\
500.5 502.25
319.5 239.5
0.001
-0.2 0.05 0.001 -0.002 0.01
1 0 0
0 0 -1
0 1 0
10 1200 2500
"""


def test_read_cal_exact_values(tmp_path):
    path = tmp_path / "C1.cal"
    path.write_text(CAL)
    cam = read_cal(path, (640, 480))
    np.testing.assert_array_equal(
        cam.K, [[500.5, 0.001 * 500.5, 319.5], [0.0, 502.25, 239.5], [0.0, 0.0, 1.0]]
    )
    np.testing.assert_array_equal(cam.R, [[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    np.testing.assert_array_equal(cam.t, [10.0, 1200.0, 2500.0])
    np.testing.assert_array_equal(cam.dist, [-0.2, 0.05, 0.001, -0.002, 0.01])
    assert cam.image_size == (640, 480)
    assert CAL_NUMBERS == 22

    # The same camera built from K, R, t and dist projects to the same pixels.
    K = [[500.5, 0.001 * 500.5, 319.5], [0, 502.25, 239.5], [0, 0, 1]]
    direct = Camera(
        K=K,
        R=[[1, 0, 0], [0, 0, -1], [0, 1, 0]],
        t=[10, 1200, 2500],
        image_size=(640, 480),
        dist=[-0.2, 0.05, 0.001, -0.002, 0.01],
    )
    points = np.array([[0.0, 0.0, 1200.0], [300.0, -200.0, 900.0], [-150.0, 400.0, 1500.0]])
    np.testing.assert_array_equal(cam.project(points)[0], direct.project(points)[0])
    # By hand for the first point: x_cam = R p + t = (10, 0, 2500), x' = 0.004, y' = 0;
    # r2 = 1.6e-5, radial = 1 - 0.2 r2 + 0.05 r2^2 + 0.01 r2^3; x'' = x' radial + p2 (3 x'^2);
    # y'' = p1 x'^2 (r2 + 2 y'^2 = x'^2); u = fx x'' + cx, v = fy y'' + cy.
    x, r2 = 0.004, 0.004**2
    radial = 1 - 0.2 * r2 + 0.05 * r2**2 + 0.01 * r2**3
    xd, yd = x * radial + -0.002 * (r2 + 2 * x * x), 0.001 * r2
    expected = [500.5 * xd + 0.001 * 500.5 * yd + 319.5, 502.25 * yd + 239.5]
    np.testing.assert_allclose(cam.project(points[0])[0], expected, rtol=0, atol=1e-9)


def test_cal_round_trip_of_a_camera(tmp_path):
    camera = Camera.look_at(
        eye=[400.0, -3000.0, 1500.0],
        target=[0.0, 0.0, 1000.0],
        up=[0.0, 0.0, 1.0],
        K=[[800.0, 2.0, 330.0], [0.0, 790.0, 250.0], [0.0, 0.0, 1.0]],
        image_size=(640, 480),
        dist=[-0.1, 0.02, 0.0005, -0.0003, 0.001],
    )
    path = tmp_path / "cam.cal"
    path.write_text(cal_text(camera))
    back = read_cal(path, (640, 480))
    points = np.random.default_rng(0).uniform([-500, -500, 500], [500, 500, 1800], (50, 3))
    np.testing.assert_allclose(back.project(points)[0], camera.project(points)[0], atol=1e-9)
    np.testing.assert_allclose(back.K, camera.K, rtol=1e-15)
    np.testing.assert_array_equal(back.R, camera.R)


@pytest.mark.parametrize("count", [0, 1, 21, 23, 44])
def test_cal_with_another_count_is_refused(tmp_path, count):
    path = tmp_path / "C1.cal"
    numbers = CAL.split()
    path.write_text(" ".join((numbers * 2)[:count]))
    with pytest.raises(ClipError) as info:
        read_cal(path, (640, 480))
    assert str(info.value) == (
        f"{path}: a .cal camera has 22 numbers (fc 2, cc 2, alpha_c 1, kc 5, Rc_ext 9, "
        f"Tc_ext 3), but this file has {count}"
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (CAL.replace("0.001\n", "abc\n"), "number 5 (alpha_c) is 'abc', not a number"),
        (CAL.replace("2500", "nan"), "number 22 (Tc_ext[2]) is 'nan', not a number"),
        (CAL.replace("2500", "1e999"), "number 22 (Tc_ext[2]) is too large: 1e999"),
        (CAL.replace("500.5", "-500.5"), "K[0][0] (fx, the focal length in pixels) must be > 0"),
        (CAL.replace("0 0 -1", "0 0 1"), "R is not a rotation matrix: det(R) = -1"),
    ],
)
def test_cal_bad_numbers_name_the_file(tmp_path, text, message):
    path = tmp_path / "C1.cal"
    path.write_text(text)
    with pytest.raises(ClipError) as info:
        read_cal(path, (640, 480))
    assert str(info.value).startswith(f"{path}: {message}"), str(info.value)
    assert "\n" not in str(info.value)


def test_cal_rule_is_the_cameras_own_in_cal_terms(tmp_path):
    path = tmp_path / "C1.cal"
    path.write_text(CAL.replace("0 0 -1", "0 0 1"))
    with pytest.raises(ValueError) as direct:
        Camera.from_calibration(np.eye(3), np.diag([1.0, 1.0, -1.0]), np.zeros(3), (640, 480))
    with pytest.raises(ClipError) as info:
        read_cal(path, (640, 480))
    assert info.value.reason == f"{direct.value} (R is Rc_ext)"


def test_cal_missing_or_not_text(tmp_path):
    with pytest.raises(ClipError) as info:
        read_cal(tmp_path / "none.cal", (64, 48))
    assert str(info.value) == f"{tmp_path / 'none.cal'}: camera file not found"
    path = tmp_path / "bin.cal"
    path.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ClipError, match=r"bin\.cal: not a \.cal text file"):
        read_cal(path, (64, 48))


def test_cal_camera_in_a_one_view_sidecar(make_clip, make_views, tmp_path):
    files = make_clip()
    (tmp_path / "C1.cal").write_text(cal_text(files.camera))
    files.data["camera"] = "C1.cal"
    files.write_sidecar()
    clip = load_clip(files.video)
    _same_camera(clip.camera, files.camera)  # image_size from the video's first frame
    assert [v.name for v in clip.views] == ["camera"]

    (tmp_path / "C1.cal").unlink()
    assert str(refused(files.video)) == (
        f"{tmp_path / 'C1.cal'}: camera file not found (camera in clip.json)"
    )
    multi = make_views(V("C1"), V("C2", cal=True))
    (tmp_path / "C2.cal").unlink()
    assert str(refused(multi)) == (
        f"{tmp_path / 'C2.cal'}: camera file not found (views[1].camera in trial.json)"
    )


def test_cal_camera_seeing_nothing_at_frame_zero(make_views, tmp_path):
    files = make_views(V("C1"), V("C2", cal=True))
    away = Camera.look_at(
        eye=[2500.0, 0.0, 1200.0],
        target=[5000.0, 0.0, 1200.0],
        up=[0, 0, 1],
        K=view_camera("C2").K,
        image_size=CLIP_SIZE,
    )
    (tmp_path / "C2.cal").write_text(cal_text(away))
    assert str(refused(files)).startswith(
        f"{files.sidecar}: ground_truth[0][0] (right_shoulder) is behind the camera of view C2 "
        f"(C2.cal): depth "
    )
    assert str(refused(files)).endswith("(check Rc_ext and Tc_ext in C2.cal, world -> camera)")


def test_camera_override(make_clip, make_views, tmp_path):
    files = make_clip()
    other = view_camera("C1")
    cal = tmp_path / "other.cal"
    cal.write_text(cal_text(view_camera("C2")))
    clip = load_clip(files.video, camera=cal)
    _same_camera(clip.camera, view_camera("C2"))
    assert clip.views[0].camera is clip.camera
    # The sidecar's own camera need not see the arm when it is replaced.
    files.data["camera"]["t"] = [0.0, 0.0, -1e5]
    files.write_sidecar()
    assert load_clip(files.video, camera=cal).camera.image_size == CLIP_SIZE
    assert load_clip(files.video, camera=other).camera is other

    with pytest.raises(ClipError, match=r"^x\.json: expected a \.cal camera file$"):
        load_clip(files.video, camera="x.json")

    multi = make_views(V("C1"), V("C2"))
    assert str(refused(multi, camera=cal)) == (
        f"{multi.sidecar}: a camera given for the clip replaces the camera of a one-view clip, "
        f"but this one has 2 views (C1, C2); choose one (--views)"
    )
    picked = load_clip(multi.sidecar, views=["C2"], camera=cal)
    assert [v.name for v in picked.views] == ["C2"]
    _same_camera(picked.camera, view_camera("C2"))


# ---------------------------------------------------------------------------------------------
# The command line


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    """A rendered one-view clip, the same as a jcmm-clip/2 clip of two views (C1 the video,
    C2 a copy), a two-view clip whose second view is 2 frames shorter, and its camera as a
    .cal file."""
    out = tmp_path_factory.mktemp("clip2cli")
    video, sidecar = synth.write_clip(out, frames=12, seed=3, motion="frontal")
    data = json.loads(sidecar.read_text())
    copy = out / "copy.avi"
    shutil.copy(video, copy)
    short = out / "short.avi"
    cap = cv2.VideoCapture(str(video))
    size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    writer = cv2.VideoWriter(str(short), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, size)
    for _ in range(10):
        writer.write(cap.read()[1])
    writer.release()
    cap.release()
    camera = data.pop("camera")
    del data["video"]

    def multi(name, second, gt=12):
        doc = {
            **data,
            "schema": "jcmm-clip/2",
            "views": [
                {"name": "C1", "video": video.name, "camera": camera},
                {"name": "C2", "video": second.name, "camera": camera},
            ],
            "ground_truth": data["ground_truth"][:gt],
        }
        path = out / name
        path.write_text(json.dumps(doc))
        return path

    cal = out / "cam.cal"
    cal.write_text(cal_text(load_clip(video).camera))
    return dict(
        video=video,
        multi=multi("multi.json", copy),
        short=multi("short.json", short, gt=10),
        cal=cal,
        out=out,
    )


def _invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def test_track_a_multi_view_clip_with_all_or_some_views(tracked, tmp_path):
    def per_joint(clip, *more):
        out = tmp_path / "m.json"
        result = _invoke("track", clip, *more, "-n", "20", "--seed", "3", "--metrics", out)
        assert result.exit_code == 0, result.output
        return json.loads(out.read_text())["per_joint"]

    one = per_joint(tracked["video"])
    # One view picked out of the multi-view clip is the one-view clip, bit for bit.
    assert per_joint(tracked["multi"], "--views", "C1") == one
    assert per_joint(tracked["multi"], "--views", "C2") == one  # C2: a copy of C1's video
    assert per_joint(tracked["video"], "--camera", tracked["cal"]) == one  # the same camera
    # Both views: each scores, so the run differs from one view's (C2 doubles the evidence).
    both = per_joint(tracked["multi"])
    assert both != one
    assert per_joint(tracked["multi"], "--views", "C2,C1") == both


def test_track_prints_the_shortest_view_note_once(tracked):
    result = _invoke("track", tracked["short"], "-n", "10", "--seed", "1")
    assert result.exit_code == 0, result.output
    note = (
        f"note: {tracked['short']}: the views have different lengths (C1: 12, C2: 10 clip "
        f"frames); the clip is the 10 frames all of them have"
    )
    assert result.stderr.splitlines().count(note) == 1, result.stderr
    assert "frames=10" in result.stdout


def test_record_a_multi_view_clip(tracked, tmp_path):
    out = tmp_path / "run.rrd"
    result = _invoke(tracked["multi"], "-o", out, "--no-video", "-n", "10", "--views", "C1")
    assert result.exit_code == 0, result.output
    assert out.is_file() and f"wrote {out}" in result.output
    # Writing over any view's video is refused.
    result = _invoke(tracked["multi"], "-o", tracked["out"] / "copy.avi", "-n", "10")
    assert result.exit_code == 2 and "is an input of this run" in result.output


@pytest.mark.parametrize(
    ("args", "phrase"),
    [
        (["--views", "C1,,C2"], "'C1,,C2' has an empty view name"),
        (["--views", ","], "',' names no view"),
        (["--views", "C1, C1"], "'C1, C1' names view 'C1' twice"),
        (["--camera", "cam.json"], "cam.json: expected a .cal camera file"),
        (["--camera", "missing.cal"], "missing.cal: camera file not found"),
    ],
)
def test_views_and_camera_options_are_checked(tracked, args, phrase):
    for command in (["track"], []):
        result = CliRunner().invoke(cli, [*command, str(tracked["multi"]), *args])
        assert result.exit_code == 2, result.output
        option = args[0]
        assert f"Invalid value for '{option}'" in result.output and phrase in result.output


def test_unknown_view_and_camera_on_several_views(tracked):
    result = CliRunner().invoke(cli, ["track", str(tracked["multi"]), "--views", "C2,C9"])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"Error: {tracked['multi']}: no view named 'C9'; the views are C1, C2"
    )
    cal = ["--camera", str(tracked["cal"])]
    result = CliRunner().invoke(cli, ["track", str(tracked["multi"]), *cal])
    assert result.exit_code == 1 and "replaces the camera of a one-view clip" in result.output
    result = CliRunner().invoke(
        cli, ["track", str(tracked["multi"]), "--views", "C2", *cal, "-n", "5"]
    )
    assert result.exit_code == 0, result.output


def test_parse_sidecar_keeps_the_cal_path_as_written(make_views):
    files = make_views(V("C1", cal=True), V("C2"))
    parsed = parse_sidecar(files.data, files.sidecar)
    assert parsed.schema == "jcmm-clip/2" and parsed.camera is None
    assert parsed.views[0].camera == "C1.cal" and isinstance(parsed.views[1].camera, Camera)
    assert parsed.video == "trial_C1.avi"


def test_views_decode_with_their_share_of_the_cores_and_the_same_frames(
    make_clip, tmp_path: Path, monkeypatch
) -> None:
    """The views of a multi-view clip with large frames ask FFmpeg for cores / views
    decoding threads each (at least one); a one-view clip, or small frames, leave it
    FFmpeg's choice; the frames are the same either way."""
    files = make_clip(frames=6)
    one = load_clip(files.sidecar)
    two = load_clip(two_view_sidecar(files, tmp_path))
    (small,) = {view.camera.image_size for view in two.views}
    assert small[0] * small[1] < LARGE_FRAME_PIXELS
    large = dataclasses.replace(
        two.views[0], camera=dataclasses.replace(two.views[0].camera, image_size=(1080, 1920))
    )
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)  # the machine's, not this process's
    assert one._decoder_threads(one.views[0]) == 0 and two._decoder_threads(two.views[0]) == 0
    assert two._decoder_threads(large) == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)))
    assert two._decoder_threads(large) == 4
    monkeypatch.delattr(os, "sched_getaffinity")  # macOS, Windows: the machine's count
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    assert two._decoder_threads(large) == 4
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert two._decoder_threads(large) == 1
    alone = [image for _, image in one.frames()]
    both = [images for _, images in two.view_frames(read_ahead=2)]
    assert len(alone) == len(both) == 6
    for image, (a, b) in zip(alone, both, strict=True):
        np.testing.assert_array_equal(a, image)
        np.testing.assert_array_equal(b, image)
    # An MPEG-4 video (FFmpeg decodes it with threads): one thread gives the same frames.
    mp4 = tmp_path / "threads.mp4"
    writer = cv2.VideoWriter(str(mp4), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, CLIP_SIZE)
    if not writer.isOpened():
        pytest.skip("this OpenCV cannot write MPEG-4")
    rng = np.random.default_rng(3)
    for _ in range(8):
        writer.write(rng.integers(0, 256, (CLIP_SIZE[1], CLIP_SIZE[0], 3), dtype=np.uint8))
    writer.release()

    def decoded(threads: int) -> list[np.ndarray]:
        cap = _open_video(mp4, threads)
        try:
            frames = []
            while True:
                ok, frame = cap.read()
                if not ok:
                    return frames
                frames.append(frame)
        finally:
            cap.release()

    default, single = decoded(0), decoded(1)
    assert len(default) == len(single) == 8
    for a, b in zip(default, single, strict=True):
        np.testing.assert_array_equal(a, b)
    # An OpenCV without the thread property opens the video as it always did.
    monkeypatch.delattr(cv2, "CAP_PROP_N_THREADS")
    for a, b in zip(default, decoded(1), strict=True):
        np.testing.assert_array_equal(a, b)
