"""The clip bundle reader: loading, frame access, and one-line errors for every bad input."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jcmm_viz.camera import Camera
from jcmm_viz.clip import (
    SCHEMA,
    Clip,
    Sidecar,
    _count_frames,
    bound_frame_range,
    load_clip,
    parse_frame_range,
    parse_sidecar,
    split_frame_range,
)
from jcmm_viz.errors import ClipError
from jcmm_viz.skeleton import Skeleton

# ---------------------------------------------------------------------------------------------
# Valid clips


def test_valid_clip_loads(make_clip):
    def partial(data):
        data["ground_truth"][2][1] = None  # one joint missing
        data["ground_truth"][3] = None  # a whole frame unknown
        del data["ground_truth"][4:]  # shorter than the video

    files = make_clip(frames=5, mutate=partial)
    clip = load_clip(files.video)

    assert isinstance(clip, Clip)
    assert clip.sidecar_path == files.sidecar
    assert clip.video_path == files.video
    assert clip.fps == 25.0
    assert clip.frame_count == 5
    np.testing.assert_allclose(clip.camera.K, files.camera.K)
    np.testing.assert_allclose(clip.camera.R, files.camera.R)
    np.testing.assert_allclose(clip.camera.t, files.camera.t)
    np.testing.assert_array_equal(clip.camera.dist, np.zeros(5))
    assert clip.camera.image_size == (64, 48)
    assert clip.skeleton.joints == ("right_shoulder", "right_elbow", "right_wrist")
    assert clip.skeleton.parents == (-1, 0, 1)

    gt = clip.ground_truth
    assert gt.shape == (4, 3, 3) and gt.dtype == np.float64
    assert not gt.flags.writeable
    np.testing.assert_array_equal(gt[0], files.data["ground_truth"][0])
    assert np.isnan(gt[2, 1]).all() and np.isfinite(gt[2, [0, 2]]).all()
    assert np.isnan(gt[3]).all()

    at2 = clip.ground_truth_at(2)
    assert at2.shape == (3, 3) and np.isnan(at2[1]).all()
    at2[0] = 0.0  # a copy
    assert gt[2, 0, 0] != 0.0
    assert clip.ground_truth_at(3) is None  # null entry
    assert clip.ground_truth_at(4) is None  # beyond the ground truth
    assert clip.ground_truth_at(99) is None
    assert clip.ground_truth_at(np.int64(0)) is not None
    with pytest.raises(ValueError):
        clip.ground_truth_at(-1)


def test_frames_decode_and_seek(make_clip):
    clip = load_clip(make_clip(frames=5).video)
    frames = list(clip.frames())
    assert [i for i, _ in frames] == [0, 1, 2, 3, 4]
    for _, image in frames:
        assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    # The arm line (red) is drawn: the frames are not blank.
    assert frames[0][1][..., 2].max() > 200

    tail = list(clip.frames(2, 4))
    assert [i for i, _ in tail] == [2, 3]
    np.testing.assert_array_equal(tail[0][1], frames[2][1])
    assert list(clip.frames(5)) == []
    assert [i for i, _ in clip.frames(3)] == [3, 4]
    for start, stop in ((0, 6), (-1, 2), (3, 2)):
        with pytest.raises(ValueError):
            clip.frames(start, stop)


def test_sidecar_given_as_video_or_alone(make_clip, tmp_path):
    files = make_clip()
    assert load_clip(files.sidecar).video_path == files.video
    assert load_clip(None, files.sidecar).video_path == files.video
    assert load_clip(str(files.video), str(files.sidecar)).frame_count == 5

    # No "video" key: the one same-stem video beside the sidecar.
    del files.data["video"]
    files.write_sidecar()
    assert load_clip(None, files.sidecar).video_path == files.video

    # "video" is relative to the sidecar's folder; an explicit video wins over the key.
    sub = tmp_path / "meta"
    sub.mkdir()
    other = sub / "labels.json"
    other.write_text(json.dumps({**files.data, "video": "../clip.avi"}))
    assert load_clip(None, other).video_path.resolve() == files.video.resolve()
    assert load_clip(files.video, other).video_path == files.video

    with pytest.raises(ValueError):
        load_clip(None)


def test_two_arm_tree_loads(make_clip):
    # Listed out of top-down order on purpose: the reader must not assume a chain.
    joints = ["left_wrist", "shoulder_centre", "right_elbow", "left_elbow", "right_wrist"]
    parents = ["left_elbow", None, "shoulder_centre", "shoulder_centre", "right_elbow"]
    positions = [
        [-300.0, -200.0, 900.0],
        [0.0, 0.0, 1400.0],
        [260.0, 0.0, 1100.0],
        [-260.0, 0.0, 1100.0],
        [300.0, -200.0, 900.0],
    ]
    files = make_clip(frames=3, joints=joints, parents=parents, positions=positions)
    clip = load_clip(files.video)
    skeleton = clip.skeleton
    assert skeleton.joints == tuple(joints)
    assert skeleton.roots == (1,)
    assert skeleton.parents == (3, -1, 1, 1, 2)
    assert set(skeleton.children(1)) == {2, 3}
    assert clip.ground_truth.shape == (3, 5, 3)


def test_optional_and_unknown_keys(make_clip):
    def edit(data):
        del data["camera"]["dist"]
        data["comment"] = "unknown keys are ignored"
        data["camera"]["serial"] = 1234

    assert np.all(load_clip(make_clip(mutate=edit).video).camera.dist == 0)

    files = make_clip(mutate=lambda d: d["camera"].update(dist=[0.1, -0.02, 0.001, 0.002]))
    np.testing.assert_allclose(load_clip(files.video).camera.dist, [0.1, -0.02, 0.001, 0.002, 0])


def test_rounded_rotation_is_snapped(make_clip):
    files = make_clip(mutate=lambda d: d["camera"].update(R=np.round(d["camera"]["R"], 5).tolist()))
    R = load_clip(files.video).camera.R
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R, files.camera.R, atol=1e-5)


def test_parse_sidecar_is_pure(make_clip):
    files = make_clip()
    parsed = parse_sidecar(files.data, Path("somewhere/clip.json"))
    assert isinstance(parsed, Sidecar)
    assert parsed.video == "clip.avi" and parsed.units == "mm"
    assert parsed.ground_truth.shape == (5, 3, 3)
    with pytest.raises(ClipError, match=r"^somewhere/clip\.json: schema"):
        parse_sidecar({**files.data, "schema": "x"}, Path("somewhere/clip.json"))


def test_sha256_matches_hashlib(make_clip):
    files = make_clip()
    digests = load_clip(files.video).sha256()
    assert digests == {
        "video": hashlib.sha256(files.video.read_bytes()).hexdigest(),
        "sidecar": hashlib.sha256(files.sidecar.read_bytes()).hexdigest(),
    }


# ---------------------------------------------------------------------------------------------
# Frame counting


class _PropertyLies:
    """A real capture whose CAP_PROP_FRAME_COUNT reads as ``value``."""

    def __init__(self, path: Path, value: float) -> None:
        self.cap = cv2.VideoCapture(str(path))
        self.value = value

    def get(self, prop):
        return self.value if prop == cv2.CAP_PROP_FRAME_COUNT else self.cap.get(prop)

    def __getattr__(self, name):
        return getattr(self.cap, name)


@pytest.mark.parametrize("reported", [5, 0, -1, 3, 9, math.nan, 1])
def test_frame_count_is_reliable(make_clip, reported):
    files = make_clip(frames=5)
    cap = _PropertyLies(files.video, reported)
    cap.read()  # load_clip has read frame 0 when it counts
    assert _count_frames(cap, files.video) == 5
    cap.release()


def test_single_frame_video(make_clip):
    assert load_clip(make_clip(frames=1).video).frame_count == 1


def _corrupt_frame(video: Path, index: int) -> None:
    data = bytearray(video.read_bytes())
    starts = [i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xD8]
    data[starts[index] : starts[index] + 200] = bytes(200)
    video.write_bytes(bytes(data))


def test_damaged_video_is_refused(make_clip):
    files = make_clip(frames=5)
    _corrupt_frame(files.video, 2)
    with pytest.raises(ClipError) as info:
        load_clip(files.video)
    _assert_one_line(info.value, files.video, "frame 2 cannot be decoded but later frames can")


def test_undecodable_frame_midway(make_clip):
    files = make_clip(frames=5)
    clip = load_clip(files.video)
    _corrupt_frame(files.video, 2)  # damaged after loading
    frames = clip.frames()
    assert next(frames)[0] == 0 and next(frames)[0] == 1
    with pytest.raises(ClipError) as info:
        next(frames)
    _assert_one_line(info.value, files.video, "frame 2 cannot be decoded")
    with pytest.raises(ClipError, match="frame 2 cannot be read"):
        list(clip.frames(3))


def test_frames_past_the_end_of_the_video(make_clip):
    clip = dataclasses.replace(load_clip(make_clip(frames=3).video), frame_count=5)
    with pytest.raises(ClipError) as info:
        list(clip.frames())
    _assert_one_line(info.value, clip.video_path, "frame 3 cannot be decoded")


def _read_ahead_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "jcmm-viz-read-ahead"]


@pytest.mark.parametrize("depth", [1, 3, 10])
def test_read_ahead_yields_the_same_frames(make_clip, depth):
    clip = load_clip(make_clip(frames=6).video)
    inline = list(clip.frames(1, 6))
    ahead = list(clip.frames(1, 6, read_ahead=depth))
    assert [i for i, _ in ahead] == [1, 2, 3, 4, 5]
    for (_, want), (_, got) in zip(inline, ahead, strict=True):
        np.testing.assert_array_equal(got, want)
    # Every frame is its own array: a queued frame is not overwritten by the next decode.
    images = [image for _, image in ahead]
    assert not any(np.shares_memory(a, b) for i, a in enumerate(images) for b in images[i + 1 :])
    assert not _read_ahead_threads()
    assert list(clip.frames(2, 2, read_ahead=2)) == []
    with pytest.raises(ValueError, match="read_ahead must be >= 0"):
        clip.frames(read_ahead=-1)


def test_read_ahead_raises_the_error_at_the_frame_that_failed(make_clip):
    files = make_clip(frames=5)
    clip = load_clip(files.video)
    _corrupt_frame(files.video, 2)
    frames = clip.frames(read_ahead=4)
    assert [next(frames)[0], next(frames)[0]] == [0, 1]
    with pytest.raises(ClipError) as info:
        next(frames)
    _assert_one_line(info.value, files.video, "frame 2 cannot be decoded")
    assert not _read_ahead_threads()


def test_read_ahead_stops_when_the_caller_stops(make_clip):
    clip = load_clip(make_clip(frames=8).video)
    frames = clip.frames(read_ahead=1)
    assert next(frames)[0] == 0
    assert len(_read_ahead_threads()) == 1
    frames.close()  # the producer may be blocked on the full queue: it must still finish
    assert not _read_ahead_threads()


def test_read_ahead_left_open_at_exit_does_not_abort(make_clip, fresh_python):
    # A decoding thread still running when the interpreter finalises used to abort it
    # ("FATAL: exception not rethrown", exit status 134).
    files = make_clip(frames=30)
    script = (
        "from jcmm_viz.clip import load_clip\n"
        f"frames = load_clip({str(files.video)!r}).frames(read_ahead=4)\n"
        "assert next(frames)[0] == 0\n"
    )
    for _ in range(3):
        done = fresh_python(script)
        assert done.returncode == 0, done.stderr
        assert "FATAL" not in done.stderr


def test_frame_size_checked_on_every_frame(make_clip):
    clip = load_clip(make_clip().video)
    other = dataclasses.replace(clip, camera=dataclasses.replace(clip.camera, image_size=(80, 48)))
    with pytest.raises(ClipError) as info:
        list(other.frames(1))
    _assert_one_line(info.value, clip.video_path, "frame 1 is 64x48 pixels")


# ---------------------------------------------------------------------------------------------
# Errors: one line, naming the file and what is wrong


def _assert_one_line(error: ClipError, path: Path, phrase: str) -> None:
    text = str(error)
    assert "\n" not in text and "\r" not in text
    assert text.startswith(f"{path}: "), text
    assert path.name in text
    assert phrase in text, text
    assert error.path == str(path)


def _set(*location, value):
    """A mutation setting data[location...] = value."""

    def mutate(data):
        target = data
        for key in location[:-1]:
            target = target[key]
        target[location[-1]] = value

    return mutate


def _delete(*location):
    def mutate(data):
        target = data
        for key in location[:-1]:
            target = target[key]
        del target[location[-1]]

    return mutate


def _rename(old, new):
    def mutate(data):
        data[new] = data.pop(old)

    return mutate


def _gt0(joint, value):
    return _set("ground_truth", 0, joint, value=value)


ROT_X_180 = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]

SIDECAR_CASES = [
    # top level and schema
    ("missing-schema", _delete("schema"), "missing key 'schema'"),
    ("bad-schema", _set("schema", value="jcmm-clip/9"), 'schema is "jcmm-clip/9"'),
    ("schema-number", _set("schema", value=1), f"understands only '{SCHEMA}'"),
    ("typo-key", _rename("ground_truth", "ground_truh"), "found 'ground_truh': a typo?"),
    ("units-m", _set("units", value="m"), 'only "mm" is supported'),
    ("units-null", _set("units", value=None), "units is null"),
    # fps
    ("fps-zero", _set("fps", value=0), "fps must be > 0"),
    ("fps-negative", _set("fps", value=-25), "fps must be > 0"),
    ("fps-string", _set("fps", value="25"), 'fps must be a number, got the string "25"'),
    ("fps-bool", _set("fps", value=True), "fps must be a number, got true"),
    ("fps-nan", _set("fps", value=math.nan), "fps is NaN"),
    # camera
    ("camera-list", _set("camera", value=[1, 2]), "camera must be an object"),
    ("camera-no-K", _delete("camera", "K"), "camera has no key 'K'"),
    ("camera-no-t", _delete("camera", "t"), "camera has no key 't'"),
    (
        "K-shape",
        _set("camera", "K", value=[[60, 0, 31.5], [0, 60, 23.5]]),
        "camera.K must be a 3x3 array of numbers, got shape (2, 3)",
    ),
    ("K-ragged", _set("camera", "K", value=[[60, 0, 31.5], [0, 60], [0, 0, 1]]), "ragged"),
    ("K-scalar", _set("camera", "K", value=60), "camera.K must be a 3x3 array"),
    ("K-string", _set("camera", "K", 0, 1, value="0"), "camera.K[0][1] must be a number"),
    ("K-nan", _set("camera", "K", 0, 0, value=math.nan), "camera.K[0][0] is NaN"),
    ("K-fx", _set("camera", "K", 0, 0, value=-60), "camera.K[0][0] (fx"),
    ("K-lower", _set("camera", "K", 1, 0, value=0.5), "camera.K[1][0] must be 0"),
    ("K-22", _set("camera", "K", 2, 2, value=2), "camera.K[2][2] must be 1"),
    (
        "R-scaled",
        _set("camera", "R", value=[[2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]]),
        "camera.R is not a rotation matrix",
    ),
    ("R-reflection", _set("camera", "R", value=np.diag([1.0, 1, -1]).tolist()), "det(R)"),
    ("R-shape", _set("camera", "R", value=[1, 0, 0]), "camera.R must be a 3x3"),
    ("R-inf", _set("camera", "R", 1, 1, value=math.inf), "camera.R[1][1] is Infinity"),
    ("t-shape", _set("camera", "t", value=[0, 0]), "camera.t must be an array of 3 numbers"),
    ("t-nan", _set("camera", "t", 2, value=math.nan), "camera.t[2] is NaN"),
    ("dist-3", _set("camera", "dist", value=[0, 0, 0]), "camera.dist must be an array of 5"),
    ("dist-8", _set("camera", "dist", value=[0] * 8), "not supported"),
    ("dist-nan", _set("camera", "dist", 0, value=math.nan), "camera.dist[0] is NaN"),
    ("size-1", _set("camera", "image_size", value=[64]), "camera.image_size must be [width"),
    ("size-float", _set("camera", "image_size", value=[64.5, 48]), "two positive integers"),
    ("size-zero", _set("camera", "image_size", value=[0, 48]), "two positive integers"),
    ("size-string", _set("camera", "image_size", value="64x48"), "camera.image_size must be"),
    # joints and parents
    ("joints-empty", _set("joints", value=[]), "joints is empty"),
    ("joints-object", _set("joints", value={"a": 1}), "joints must be a non-empty array"),
    ("joint-number", _set("joints", 1, value=7), "joints[1] must be a non-empty string"),
    ("joint-blank", _set("joints", 2, value=""), "joints[2] must be a non-empty string"),
    (
        "joint-repeat",
        _set("joints", 2, value="right_shoulder"),
        "joints[2] 'right_shoulder' repeats joints[0]",
    ),
    ("parents-short", _set("parents", value=[None, "right_shoulder"]), "parents has 2 entries"),
    ("parents-string", _set("parents", value="right_shoulder"), "parents must be an array"),
    (
        "parent-unknown",
        _set("parents", 2, value="right_elbw"),
        "parents[2] (right_wrist) names unknown parent 'right_elbw', not one of joints "
        "(did you mean 'right_elbow'?)",
    ),
    ("parent-number", _set("parents", 1, value=0), "parents[1] (right_elbow) must be a joint name"),
    ("parent-self", _set("parents", 1, value="right_elbow"), "is its own parent"),
    (
        "parents-cycle",
        _set("parents", value=[None, "right_wrist", "right_elbow"]),
        "cycle: right_elbow -> right_wrist -> right_elbow",
    ),
    (
        "parents-no-root",
        _set("parents", value=["right_wrist", "right_shoulder", "right_elbow"]),
        "no root",
    ),
    # ground truth
    ("gt-object", _set("ground_truth", value={}), "ground_truth must be an array"),
    ("gt-empty", _set("ground_truth", value=[]), "ground_truth is empty"),
    ("gt0-null", _set("ground_truth", 0, value=None), "ground_truth[0] is null, but frame 0"),
    (
        "gt0-joint-null",
        _gt0(2, None),
        "ground_truth[0][2] (right_wrist) is null, but frame 0 must be complete",
    ),
    (
        "gt0-nan",
        _set("ground_truth", 0, 1, 0, value=math.nan),
        "ground_truth[0][1][0] (right_elbow) is NaN",
    ),
    ("gt-later-nan", _set("ground_truth", 3, 1, 2, value=math.nan), "ground_truth[3][1][2]"),
    ("gt-later-inf", _set("ground_truth", 4, 0, 0, value=-math.inf), "is -Infinity"),
    (
        "gt-entry-length",
        _set("ground_truth", 3, value=[[0, 0, 0], [1, 1, 1]]),
        "ground_truth[3] must be an array of 3 joint positions",
    ),
    ("gt-entry-number", _set("ground_truth", 3, value=5), "ground_truth[3] must be an array"),
    (
        "gt-point-shape",
        _set("ground_truth", 2, 1, value=[1, 2]),
        "ground_truth[2][1] (right_elbow) must be [x, y, z]",
    ),
    ("gt-point-string", _set("ground_truth", 2, 1, 0, value="1"), "ground_truth[2][1][0]"),
    (
        "gt0-behind",
        _gt0(2, [300.0, -3000.0, 900.0]),
        "ground_truth[0][2] (right_wrist) is behind the camera",
    ),
    ("gt0-too-close", _gt0(1, [0.0, -2499.5, 1200.0]), "(right_elbow) is too close to the camera"),
    (
        "bone-degenerate",
        _gt0(2, [260.0, 0.0, 1100.0]),
        "ground_truth[0]: bone right_elbow -> right_wrist is 0 mm long",
    ),
    ("bone-short", _gt0(1, [200.0, 0.5, 1400.0]), "bone right_shoulder -> right_elbow is 0.5 mm"),
    ("video-key-number", _set("video", value=5), "video must be a file name"),
]


@pytest.mark.parametrize(
    ("mutate", "phrase"),
    [case[1:] for case in SIDECAR_CASES],
    ids=[case[0] for case in SIDECAR_CASES],
)
def test_malformed_sidecar(make_clip, mutate, phrase):
    files = make_clip(mutate=mutate)
    with pytest.raises(ClipError) as info:
        load_clip(files.video)
    _assert_one_line(info.value, files.sidecar, phrase)


def _raw_sidecar(text: str | bytes):
    def setup(files) -> Path:
        if isinstance(text, bytes):
            files.sidecar.write_bytes(text)
        else:
            files.sidecar.write_text(text)
        return files.sidecar

    return setup


def _delete_file(which: str):
    def setup(files) -> Path:
        path = getattr(files, which)
        path.unlink()
        return path

    return setup


def _junk_video(files) -> Path:
    files.video.write_bytes(b"this is not a video\n" * 50)
    return files.video


def _empty_video(files) -> Path:
    cv2.VideoWriter(str(files.video), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 48)).release()
    return files.video


def _long_ground_truth(files) -> Path:
    files.data["ground_truth"] += files.data["ground_truth"][:2]
    files.write_sidecar()
    return files.sidecar


def _missing_keyed_video(files) -> Path:
    files.data["video"] = "elsewhere.avi"
    files.write_sidecar()
    return files.sidecar.parent / "elsewhere.avi"


def _huge_number(files) -> Path:
    # 1e999 is valid JSON but overflows to inf.
    files.data["camera"]["t"][2] = "HUGE"
    files.sidecar.write_text(json.dumps(files.data).replace('"HUGE"', "1e999"))
    return files.sidecar


FILE_CASES = [
    # (id, setup returning the file the error must name, phrase, load by the sidecar alone)
    ("sidecar-missing", _delete_file("sidecar"), "sidecar not found", False),
    ("explicit-sidecar-missing", _delete_file("sidecar"), "sidecar not found", True),
    ("video-missing", _delete_file("video"), "video not found", False),
    ("keyed-video-missing", _missing_keyed_video, "video not found", True),
    ("video-junk", _junk_video, "cannot open as a video", False),
    ("video-no-frames", _empty_video, "no frames", False),
    ("gt-longer-than-video", _long_ground_truth, "ground_truth has 7 frames but the video", False),
    (
        "bad-json",
        _raw_sidecar('{"schema": "jcmm-clip/1",\n  "fps": 25,,\n}'),
        "not valid JSON: Expecting property name enclosed in double quotes at line 2, column 13",
        False,
    ),
    ("empty-json", _raw_sidecar(""), "sidecar is empty", False),
    ("not-utf8", _raw_sidecar(b'{"schema": "\xff"}'), "not UTF-8", False),
    ("top-level-array", _raw_sidecar("[1, 2, 3]"), "the top level must be a JSON object", False),
    ("duplicate-key", _raw_sidecar('{"fps": 25, "fps": 30}'), "duplicate key 'fps'", False),
    ("huge-number", _huge_number, "camera.t[2] is Infinity", False),
]


@pytest.mark.parametrize(
    ("setup", "phrase", "by_sidecar"),
    [case[1:] for case in FILE_CASES],
    ids=[case[0] for case in FILE_CASES],
)
def test_malformed_files(make_clip, setup, phrase, by_sidecar):
    files = make_clip()
    path = setup(files)
    with pytest.raises(ClipError) as info:
        if by_sidecar:
            load_clip(None, files.sidecar)
        else:
            load_clip(files.video)
    _assert_one_line(info.value, path, phrase)


def test_frame_size_mismatch(make_clip):
    files = make_clip(video_size=(32, 24))
    with pytest.raises(ClipError) as info:
        load_clip(files.video)
    _assert_one_line(
        info.value,
        files.video,
        "frame 0 is 32x24 pixels, but camera.image_size in clip.json is [64, 48]",
    )


def test_no_video_beside_keyless_sidecar(make_clip):
    files = make_clip(mutate=_delete("video"))
    files.video.rename(files.video.with_name("other.avi"))
    with pytest.raises(ClipError) as info:
        load_clip(None, files.sidecar)
    _assert_one_line(info.value, files.sidecar, 'no "video" key')

    files.video.with_name("other.avi").rename(files.video)
    files.video.with_suffix(".mp4").write_bytes(b"")
    with pytest.raises(ClipError) as info:
        load_clip(files.sidecar)
    _assert_one_line(info.value, files.sidecar, "several videos beside the sidecar")


def test_json_given_twice(make_clip):
    files = make_clip()
    with pytest.raises(ClipError) as info:
        load_clip(files.sidecar, files.sidecar)
    _assert_one_line(info.value, files.sidecar, "expected a video, got a .json file")


# ---------------------------------------------------------------------------------------------
# Frame ranges


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("0:10", (0, 10)),
        ("2:5", (2, 5)),
        ("3:", (3, 10)),
        (":4", (0, 4)),
        (":", (0, 10)),
        (" 1 : 9 ", (1, 9)),
        ("9:10", (9, 10)),
    ],
)
def test_parse_frame_range(text, expected):
    assert parse_frame_range(text, 10) == expected


@pytest.mark.parametrize(
    ("text", "phrase"),
    [
        ("5:5", "is empty"),
        ("6:2", "is empty"),
        ("10:", "starts at frame 10, but the video has 10 frames"),
        ("0:11", "stops at 11"),
        ("-1:", "negative"),
        (":-2", "negative"),
        ("5", "must look like A:B"),
        ("", "must look like A:B"),
        ("a:b", "must look like A:B"),
        ("1:2:3", "must look like A:B"),
        ("1.5:3", "must look like A:B"),
    ],
)
def test_parse_frame_range_refuses(text, phrase):
    with pytest.raises(ValueError, match="frame range") as info:
        parse_frame_range(text, 10)
    assert phrase in str(info.value)


def test_split_then_bound_frame_range():
    # Before the video is known the open end stays open; the bounds then close it.
    assert split_frame_range("3:") == (3, None)
    assert split_frame_range(":") == (0, None)
    assert bound_frame_range(3, None, 10) == (3, 10)
    assert bound_frame_range(0, 10, 10) == (0, 10)
    with pytest.raises(ValueError, match="'3:12' stops at 12, but the video has 10 frames"):
        bound_frame_range(3, 12, 10)
    with pytest.raises(ValueError, match="'10:' starts at frame 10"):
        bound_frame_range(10, None, 10)
    with pytest.raises(ValueError, match="is empty"):
        split_frame_range("4:4")


def test_parse_frame_range_no_frames():
    with pytest.raises(ValueError, match="no frames"):
        parse_frame_range(":", 0)


@given(st.integers(1, 10_000).flatmap(lambda n: st.tuples(st.just(n), st.integers(0, n - 1))))
def test_parse_frame_range_roundtrip(args):
    n, a = args
    assert parse_frame_range(f"{a}:", n) == (a, n)
    assert parse_frame_range(f"{a}:{n}", n) == (a, n)
    assert parse_frame_range(f":{a + 1}", n) == (0, a + 1)


def test_camera_and_skeleton_rules_are_the_classes_own(make_clip):
    """The reader reports the classes' own ValueError, prefixed with the JSON location."""
    files = make_clip(mutate=_set("camera", "K", 1, 0, value=0.5))
    cam = files.data["camera"]
    with pytest.raises(ValueError) as direct:
        Camera.from_calibration(cam["K"], cam["R"], cam["t"], cam["image_size"], cam["dist"])
    with pytest.raises(ClipError) as info:
        load_clip(files.video)
    assert info.value.reason == f"camera.{direct.value}"

    files = make_clip(mutate=_set("parents", 1, value="right_elbow"))
    with pytest.raises(ValueError) as direct:
        Skeleton.from_names(files.data["joints"], files.data["parents"])
    with pytest.raises(ClipError) as info:
        load_clip(files.video)
    assert info.value.reason == str(direct.value)
