"""The recording's video at the scoring level (``Recorder(video_size="level")``, the record
command's default): each view's frames as the tracker scored them, drawn under the full-size
overlays by a static scale on ``image/video``; at the camera's size with ``"full"``."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from test_recording import frames_of, load, row, static, verify

from jcmm_viz.cli.main import cli
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.cues import at_level
from jcmm_viz.pipeline import run
from jcmm_viz.recording import Recorder
from jcmm_viz.synth import write_clip

FRAMES = 4
VIDEO = "/world/camera/image/video"
BACKGROUND = "/world/camera/image/background"
#: The rendered clips are 640x480: scored at 320x240.
CONFIG = preset("robust", particles=8, seed=2, max_image_side=320)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    video, _ = write_clip(tmp_path_factory.mktemp("clip"), frames=FRAMES, seed=4, name="clip")
    return load_clip(video)


def record(clip, path, video_size: str, level_frames: bool):
    frames = {}
    with Recorder(path, clip, CONFIG, video_size=video_size) as recorder:
        result = run(
            clip,
            CONFIG,
            observers=[recorder, lambda e, image: frames.__setitem__(e.frame, image)],
            level_frames=level_frames,
        )
        recorder.finish(result)
    return load(path), frames


def decoded(store, frame: int) -> np.ndarray:
    blob = row(store, VIDEO, frame)[f"{VIDEO}:EncodedImage:blob"][0]
    return cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR)


def scale_of(store, entity: str):
    values = static(store, entity).get(f"{entity}:Transform3D:scale")
    return None if values is None else list(values[0])


@pytest.mark.parametrize("level_frames", [True, False])
def test_level_video_is_what_was_scored_drawn_at_full_size(clip, tmp_path, level_frames):
    path = tmp_path / "level.rrd"
    store, frames = record(clip, path, "level", level_frames)
    verify(path)
    assert frames_of(store, VIDEO) == list(range(FRAMES))
    assert scale_of(store, VIDEO) == [2.0, 2.0, 1.0]
    full = dict(clip.frames())
    for f in range(FRAMES):
        image = decoded(store, f)
        assert image.shape == (240, 320, 3)
        # the JPEG of the level frame (quality 60): close to it, not to another frame's
        level = at_level(full[f], clip.camera.image_size, 0.5)
        assert np.abs(image.astype(int) - level).mean() < 3.0
        if level_frames:  # the observers were handed that same level frame
            np.testing.assert_array_equal(frames[f], level)
    # the pinhole (and so every overlay) stays at the camera's size
    pinhole = static(store, "/world/camera/image")
    assert list(pinhole["/world/camera/image:Pinhole:resolution"][0]) == [640.0, 480.0]


def test_full_video_is_the_camera_size_with_no_scale(clip, tmp_path):
    path = tmp_path / "full.rrd"
    store, _ = record(clip, path, "full", False)
    assert decoded(store, 2).shape == (480, 640, 3)
    assert scale_of(store, VIDEO) is None
    # the overlays are the same in both: only the video differs
    level, _ = record(clip, tmp_path / "level.rrd", "level", True)
    p2d = "/world/camera/image/particles/right_wrist"
    for store_ in (store, level):
        assert frames_of(store_, p2d) == list(range(FRAMES))
    np.testing.assert_array_equal(
        row(store, p2d, 3)[f"{p2d}:Points2D:positions"],
        row(level, p2d, 3)[f"{p2d}:Points2D:positions"],
    )


def test_an_unknown_video_size_is_refused(clip, tmp_path):
    with pytest.raises(ValueError, match="video_size must be one of"):
        Recorder(tmp_path / "x.rrd", clip, CONFIG, video_size="half")


def test_a_full_size_video_refuses_level_frames(clip, tmp_path):
    path = tmp_path / "mixed.rrd"
    with Recorder(path, clip, CONFIG, video_size="full") as recorder:
        with pytest.raises(ValueError, match="a 320x240 frame of view .* for a full-size video"):
            run(clip, CONFIG, observers=[recorder], level_frames=True)
    verify(path)  # what it had is still a valid recording


def test_the_background_is_logged_at_its_level(make_clip, tmp_path):
    moving = load_clip(make_clip(8, name="moving").video)  # 64x48, its root moves
    config = preset("robust", particles=8, seed=1, max_image_side=32)
    path = tmp_path / "bg.rrd"
    with Recorder(path, moving, config, video_size="level") as recorder:
        recorder.finish(run(moving, config, observers=[recorder], level_frames=True))
    store = load(path)
    blob = static(store, BACKGROUND)[f"{BACKGROUND}:EncodedImage:blob"][0]
    image = cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (24, 32, 3)
    assert scale_of(store, BACKGROUND) == [2.0, 2.0, 1.0]
    assert decoded(store, 5).shape == (24, 32, 3)


def test_the_record_command_chooses_the_video_size(clip, tmp_path):
    quick = ["-n", "6", "--frames", "0:3", "--max-image-side", "320"]
    for size, shape in (("level", (240, 320, 3)), ("full", (480, 640, 3))):
        out = tmp_path / f"{size}.rrd"
        args = [str(clip.video_path), "-o", str(out), *quick]
        if size == "full":
            args += ["--video-size", "full"]
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 0, result.output
        assert decoded(load(out), 1).shape == shape
    result = CliRunner().invoke(cli, [str(clip.video_path), "--video-size", "half", *quick])
    assert result.exit_code == 2
    assert "Invalid value for '--video-size': 'half' is not one of 'level', 'full'." in (
        result.output
    )
