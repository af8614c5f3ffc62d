"""A background given with the clip (the sidecar's ``background``: an image, or a video whose
frames' median it is), used by the foreground cue instead of one learnt from the clip; and
every way a background file is refused, one line naming it."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import CLIP_SIZE, two_view_sidecar, write_video

from jcmm_viz.clip import load_clip, parse_sidecar, read_background
from jcmm_viz.config import preset
from jcmm_viz.cues import learn_background, median_frame, sample_indices
from jcmm_viz.errors import ClipError
from jcmm_viz.pipeline import learn_backgrounds, run

WIDTH, HEIGHT = CLIP_SIZE


def scene(seed: int = 0, size: tuple[int, int] = CLIP_SIZE) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)


def write_png(path: Path, image: np.ndarray) -> None:
    assert cv2.imwrite(str(path), image)


def refused(path: Path) -> str:
    with pytest.raises(ClipError) as info:
        load_clip(path)
    text = str(info.value)
    assert "\n" not in text
    return text


# ---------------------------------------------------------------------------------------------
# A background given


def test_an_image_given_is_the_views_background(make_clip, tmp_path: Path) -> None:
    given = scene(1)
    write_png(tmp_path / "bg.png", given)
    files = make_clip(5, background="bg.png")
    clip = load_clip(files.video)
    assert clip.views[0].background_path == tmp_path / "bg.png"
    (background,) = learn_backgrounds(clip, preset("robust"))
    np.testing.assert_array_equal(background.image, given)  # PNG: lossless
    assert background.known.all()
    # At a pyramid level: averaged down as a frame is.
    (half,) = learn_backgrounds(clip, preset("robust", max_image_side=WIDTH // 2))
    np.testing.assert_array_equal(
        half.image, cv2.resize(given, (WIDTH // 2, HEIGHT // 2), interpolation=cv2.INTER_AREA)
    )
    assert half.known.all()
    # Without the key the background is learnt from a clip whose root moves (60+ mm here)...
    files = make_clip(8, name="plain")
    plain = load_clip(files.video)
    assert plain.views[0].background_path is None
    (learnt,) = learn_backgrounds(plain, preset("robust"))
    frames = [image for _, image in plain.frames()]
    robust = preset("robust")
    expected = learn_background(frames, robust.foreground_threshold, robust.background_share)
    np.testing.assert_array_equal(learnt.image, expected.image)
    np.testing.assert_array_equal(learnt.known, expected.known)
    # ...and not at all from one whose body stays put (it would be in the median).
    assert learn_backgrounds(load_clip(make_clip(5, name="still").video), preset("robust")) == (
        None,
    )


def test_a_video_given_is_the_median_of_its_frames(make_clip, tmp_path: Path) -> None:
    def draw(i: int) -> np.ndarray:
        image = scene(2)
        image[10:20, 5 * i : 5 * i + 8] = 255  # someone walking through
        return image

    write_video(tmp_path / "empty.avi", 7, CLIP_SIZE, draw)
    files = make_clip(5, background="empty.avi")
    clip = load_clip(files.video)
    decoded = []
    cap = cv2.VideoCapture(str(tmp_path / "empty.avi"))
    while (item := cap.read())[0]:
        decoded.append(item[1])
    cap.release()
    assert len(decoded) == 7
    for count in (3, 25):
        config = preset("robust", background_frames=count)
        (background,) = learn_backgrounds(clip, config)
        wanted = [decoded[i] for i in sample_indices(7, count)]
        np.testing.assert_array_equal(background.image, median_frame(wanted))
        assert background.known.all()
        np.testing.assert_array_equal(
            read_background(tmp_path / "empty.avi", CLIP_SIZE, count), median_frame(wanted)
        )
    assert sample_indices(7, 3) == (0, 3, 6)


def test_each_view_its_own_background_or_none(make_clip, tmp_path: Path) -> None:
    given = scene(3)
    write_png(tmp_path / "a.png", given)
    files = make_clip(5)
    clip = load_clip(two_view_sidecar(files, tmp_path, first={"background": "a.png"}))
    assert [v.background_path for v in clip.views] == [tmp_path / "a.png", None]
    a, b = learn_backgrounds(clip, preset("robust"))
    np.testing.assert_array_equal(a.image, given)
    assert b is None  # the root stays put (50 mm): nothing to learn for the other view
    # Choosing views keeps each view's own.
    assert clip.with_views(["B", "A"]).views[1].background_path == tmp_path / "a.png"
    assert [v.background_path for v in load_clip(clip.sidecar_path, views=["B"]).views] == [None]


def test_tracking_with_a_background_given(make_clip, tmp_path: Path) -> None:
    files = make_clip(6, name="first")
    first = next(load_clip(files.video).frames(0, 1))[1]
    write_png(tmp_path / "bg.png", np.full_like(first, 90))  # the clip's flat backdrop
    files = make_clip(6, background="bg.png")
    result = run(load_clip(files.video), preset("robust", particles=30, seed=1))
    assert result.frames == 6
    summary = result.metrics.summary()
    assert all(np.isfinite(summary[j].mean_3d) for j in summary)


def test_the_key_is_parsed_without_touching_any_file(make_clip) -> None:
    files = make_clip(2, background="nowhere.png")
    parsed = parse_sidecar(files.data, "clip.json")
    assert parsed.views[0].background == "nowhere.png"
    assert parsed.views[0].background_location == "background"
    del files.data["background"]
    assert parse_sidecar(files.data, "clip.json").views[0].background is None


# ---------------------------------------------------------------------------------------------
# Refusals


def test_a_missing_background_is_named(make_clip, tmp_path: Path) -> None:
    files = make_clip(2, background="nowhere.png")
    assert refused(files.video) == (
        f"{tmp_path / 'nowhere.png'}: background not found (background in clip.json)"
    )
    sidecar = two_view_sidecar(files, tmp_path, second={"background": "gone.avi"})
    assert refused(sidecar) == (
        f"{tmp_path / 'gone.avi'}: background not found (views[1].background in two.json)"
    )
    (tmp_path / "folder.png").mkdir()
    files = make_clip(2, background="folder.png")
    assert refused(files.video) == (
        f"{tmp_path / 'folder.png'}: background is not a file (background in clip.json)"
    )


@pytest.mark.skipif(
    hasattr(os, "geteuid") and os.geteuid() == 0, reason="root reads any file"
)  # fmt: skip
def test_an_unreadable_background_is_named(make_clip, tmp_path: Path) -> None:
    write_png(tmp_path / "bg.png", scene())
    (tmp_path / "bg.png").chmod(0)
    files = make_clip(2, background="bg.png")
    assert refused(files.video) == (
        f"{tmp_path / 'bg.png'}: cannot read the background: permission denied "
        f"(background in clip.json)"
    )


def test_a_background_of_another_size_is_named(make_clip, tmp_path: Path) -> None:
    write_png(tmp_path / "small.png", scene(size=(32, 24)))
    files = make_clip(2, background="small.png")
    assert refused(files.video) == (
        f"{tmp_path / 'small.png'}: the background is 32x24 pixels, not the camera's "
        f"image_size [{WIDTH}, {HEIGHT}] (width, height) (background in clip.json)"
    )
    write_video(tmp_path / "big.avi", 3, (80, 48))
    sidecar = two_view_sidecar(
        make_clip(2, name="other"), tmp_path, first={"background": "big.avi"}
    )
    assert refused(sidecar) == (
        f"{tmp_path / 'big.avi'}: the background video's frame 0 is 80x48 pixels, not the "
        f"camera's image_size [{WIDTH}, {HEIGHT}] (width, height) "
        f"(views[0].background in two.json)"
    )


@pytest.mark.parametrize("name, content", [("bg.png", b"not a png" * 20), ("bg.jpg", b"")])
def test_an_undecodable_image_is_named(make_clip, tmp_path: Path, name, content) -> None:
    (tmp_path / name).write_bytes(content)
    files = make_clip(2, background=name)
    assert refused(files.video) == (
        f"{tmp_path / name}: cannot decode the background as an image (not an image file, "
        f"damaged, or a format OpenCV cannot read) (background in clip.json)"
    )


def test_an_undecodable_video_is_named(make_clip, tmp_path: Path) -> None:
    (tmp_path / "bg.avi").write_bytes(b"RIFF junk that is no video" * 10)
    files = make_clip(2, background="bg.avi")
    message = refused(files.video)
    assert message.startswith(
        f"{tmp_path / 'bg.avi'}: cannot open the background as an image or a video"
    )
    assert message.endswith("(background in clip.json)")
    assert ".png" in message  # says which suffixes are read as images


@pytest.mark.parametrize("value, got", [(3, "the number 3"), ("", 'the string ""')])
def test_a_background_that_is_not_a_file_name_is_refused(make_clip, value, got) -> None:
    files = make_clip(2, background=value)
    assert refused(files.video) == (
        f"{files.sidecar}: background must be the file name of an image or a video "
        f"(relative to the sidecar's folder), got {got}"
    )


def test_a_top_level_background_in_jcmm_clip_2_is_refused(make_clip, tmp_path: Path) -> None:
    sidecar = two_view_sidecar(make_clip(2), tmp_path)
    data = json.loads(sidecar.read_text())
    data["background"] = "bg.png"
    sidecar.write_text(json.dumps(data))
    assert refused(sidecar) == (
        f"{sidecar}: background is a jcmm-clip/1 key; in jcmm-clip/2 each view has its own "
        f"(views[i].background)"
    )
    data["views"][1]["background"] = ["bg.png"]
    del data["background"]
    sidecar.write_text(json.dumps(data))
    assert refused(sidecar).startswith(
        f"{sidecar}: views[1].background must be the file name of an image or a video"
    )


def test_a_background_changed_after_loading_is_named_when_read(make_clip, tmp_path) -> None:
    write_png(tmp_path / "bg.png", scene())
    clip = load_clip(make_clip(2, background="bg.png").video)
    write_png(tmp_path / "bg.png", scene(size=(32, 24)))
    with pytest.raises(ClipError, match="the background is 32x24 pixels"):
        learn_backgrounds(clip, preset("robust"))
