"""A corpus of hostile inputs: every one gives one clear line and the right exit status.

Each case builds its input in a fresh folder (a tiny clip from ``make_clip``: 5 frames of
64x48, 3 joints), runs the command, and checks: the exit status (1 bad data, 2 bad usage,
jcmm_viz/cli/exits.py), exactly one ``Error:`` line naming the file and what is wrong, no
traceback, and nothing written into the folder. docs/reliability.md lists them all.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner

from jcmm_viz.cli.main import cli

ROOT = Path(__file__).resolve().parents[1]

BAD_DATA, USAGE = 1, 2


# --------------------------------------------------------------------------------------------
# Building the inputs


def _sidecar(edit: Callable[[dict], None]):
    """A case whose sidecar dict is edited by ``edit`` (``track clip.avi``)."""

    def setup(clip, tmp: Path) -> list[str]:
        edit(clip.data)
        clip.write_sidecar()
        return ["track", str(clip.video)]

    return setup


def _raw(text: str | bytes):
    """A case whose sidecar file holds exactly ``text``."""

    def setup(clip, tmp: Path) -> list[str]:
        data = text if isinstance(text, bytes) else text.encode()
        clip.sidecar.write_bytes(data)
        return ["track", str(clip.video)]

    return setup


def _text_edit(old: str, new: str):
    """A case whose sidecar text has ``old`` replaced by ``new`` (numbers JSON cannot dump)."""

    def setup(clip, tmp: Path) -> list[str]:
        text = json.dumps(clip.data)
        assert old in text
        clip.sidecar.write_text(text.replace(old, new, 1))
        return ["track", str(clip.video)]

    return setup


def _args(*args: str, command: str = "track"):
    """A case with options after ``COMMAND clip.avi``; ``{tmp}`` in them is the folder."""

    def setup(clip, tmp: Path) -> list[str]:
        return [command, str(clip.video), *(a.format(tmp=tmp) for a in args)]

    return setup


def _set(path: str, value):
    """An edit setting ``data[a][b]...`` (``path`` like ``camera.K.0.0``) to ``value``."""
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]

    def edit(data: dict) -> None:
        target = data
        for key in keys[:-1]:
            target = target[key]
        target[keys[-1]] = value

    return edit


def _behind(frame: int):
    def edit(data: dict) -> None:
        data["ground_truth"][frame][2] = [0.0, -5000.0, 1200.0]  # behind the camera (y -2500)

    return edit


def _cycle(data: dict) -> None:
    data["parents"] = [None, "right_wrist", "right_elbow"]


def _zero_bone(data: dict) -> None:
    data["ground_truth"][0][2] = list(data["ground_truth"][0][1])


def _short_gt(frames: int):
    def edit(data: dict) -> None:
        data["ground_truth"] = data["ground_truth"][:frames]

    return edit


def _no_gt_start(clip, tmp: Path) -> list[str]:
    _short_gt(2)(clip.data)
    clip.write_sidecar()
    return ["record", str(clip.video), "--frames", "3:5"]


def _long_gt(data: dict) -> None:
    data["ground_truth"] = data["ground_truth"] + data["ground_truth"][:3]


def _video(content: bytes | None):
    """A case whose video is replaced by ``content`` (None: removed)."""

    def setup(clip, tmp: Path) -> list[str]:
        if content is None:
            clip.video.unlink()
        else:
            clip.video.write_bytes(content)
        return ["track", str(clip.video)]

    return setup


def _truncated_video(clip, tmp: Path) -> list[str]:
    clip.video.write_bytes(clip.video.read_bytes()[:300])
    return ["track", str(clip.video)]


def _small_video(clip, tmp: Path) -> list[str]:
    from tests.conftest import write_video

    write_video(clip.video, 5, (32, 24))
    return ["track", str(clip.video)]


def _no_video_no_sidecar(clip, tmp: Path) -> list[str]:
    return ["track", str(tmp / "samp.avi")]


def _sidecar_names_missing_video(clip, tmp: Path) -> list[str]:
    clip.data["video"] = "elsewhere.avi"
    clip.write_sidecar()
    return ["track", str(clip.sidecar)]


def _sidecar_is_folder(clip, tmp: Path) -> list[str]:
    clip.sidecar.unlink()
    clip.sidecar.mkdir()
    return ["track", str(clip.video)]


def _sidecar_option_folder(clip, tmp: Path) -> list[str]:
    (tmp / "folder").mkdir()
    return ["track", str(clip.video), "--sidecar", str(tmp / "folder")]


def _video_is_folder(clip, tmp: Path) -> list[str]:
    (tmp / "v.avi").mkdir()
    return ["track", str(tmp / "v.avi"), "--sidecar", str(clip.sidecar)]


def _loop(command: str, option: str):
    def setup(clip, tmp: Path) -> list[str]:
        os.symlink("loop.rrd", tmp / "loop.rrd")
        return [command, str(clip.video), option, str(tmp / "loop.rrd")]

    return setup


def _under_file(command: str, option: str):
    def setup(clip, tmp: Path) -> list[str]:
        (tmp / "file.txt").write_text("x")
        return [command, str(clip.video), option, str(tmp / "file.txt" / "out.rrd")]

    return setup


def _to_folder(command: str, option: str):
    def setup(clip, tmp: Path) -> list[str]:
        (tmp / "runs").mkdir()
        return [command, str(clip.video), option, str(tmp / "runs")]

    return setup


def _read_only(command: str, option: str, name: str = "kept.rrd"):
    def setup(clip, tmp: Path) -> list[str]:
        (tmp / name).write_bytes(b"a recording someone keeps")
        (tmp / name).chmod(0o444)
        return [command, str(clip.video), option, str(tmp / name)]

    return setup


def _synth_over_read_only(clip, tmp: Path) -> list[str]:
    (tmp / "s").mkdir()
    (tmp / "s" / "clip.json").write_text("{}")
    (tmp / "s" / "clip.json").chmod(0o444)
    return ["synth", str(tmp / "s"), "--frames", "3"]


def _read_only_folder_with_clip(clip, tmp: Path) -> list[str]:
    """The clip in a folder kept read-only (``chmod a-w``, a data folder): ``jcmm-viz CLIP``
    would write ``CLIP.rrd`` beside it."""
    data = _read_only_folder(tmp, "data", clip.video, clip.sidecar)
    return ["record", str(data / clip.video.name)]


def _into_read_only_folder(*args: str):
    def setup(clip, tmp: Path) -> list[str]:
        _read_only_folder(tmp, "ro")
        return [a.format(tmp=tmp, video=clip.video) for a in args]

    return setup


def _read_only_folder(tmp: Path, name: str, *files: Path) -> Path:
    folder = tmp / name
    folder.mkdir()
    for file in files:
        (folder / file.name).write_bytes(file.read_bytes())
    folder.chmod(0o555)
    return folder


def _views_of_one_video(clip, tmp: Path) -> list[str]:
    """A two-view sidecar whose second view reads the first one's video (a copied entry)."""
    view = {"video": clip.video.name, "camera": clip.data["camera"]}
    data = {
        "schema": "jcmm-clip/2",
        "fps": 25.0,
        "units": "mm",
        "views": [{"name": "A", **view}, {"name": "B", **view}],
        "joints": clip.data["joints"],
        "parents": clip.data["parents"],
        "ground_truth": clip.data["ground_truth"],
    }
    (tmp / "two.json").write_text(json.dumps(data))
    return ["track", str(tmp / "two.json")]


def _synth(*args: str):
    def setup(clip, tmp: Path) -> list[str]:
        return ["synth", *(a.format(tmp=tmp) for a in args)]

    return setup


def _synth_into_file(clip, tmp: Path) -> list[str]:
    (tmp / "file.txt").write_text("x")
    return ["synth", str(tmp / "file.txt"), "--frames", "3"]


def _synth_under_file(clip, tmp: Path) -> list[str]:
    (tmp / "file.txt").write_text("x")
    return ["synth", str(tmp / "file.txt" / "out"), "--frames", "3"]


DIGITS_5000 = "9" * 5000
DIGITS_400 = "9" * 400

#: (id, setup, exit status, words the error line must contain). ``setup(clip, tmp)`` edits
#: the clip in ``tmp`` and returns the command's arguments.
CASES = [
    # -- sidecars: wrong types --------------------------------------------------------------
    ("top-level-array", _raw("[1, 2, 3]"), BAD_DATA, ["clip.json", "top level"]),
    ("schema-number", _sidecar(_set("schema", 1)), BAD_DATA, ["clip.json", "schema"]),
    ("schema-unknown", _sidecar(_set("schema", "jcmm-clip/9")), BAD_DATA, ["schema"]),
    ("missing-key", _sidecar(lambda d: d.pop("ground_truth")), BAD_DATA, ["ground_truth"]),
    ("fps-string", _sidecar(_set("fps", "25")), BAD_DATA, ["fps must be a number"]),
    ("fps-bool", _sidecar(_set("fps", True)), BAD_DATA, ["fps must be a number"]),
    ("fps-zero", _sidecar(_set("fps", 0)), BAD_DATA, ["fps must be > 0"]),
    ("fps-negative", _sidecar(_set("fps", -25)), BAD_DATA, ["fps must be > 0"]),
    ("fps-1e308", _sidecar(_set("fps", 1e308)), BAD_DATA, ["fps must be at most"]),
    ("fps-1e-9", _sidecar(_set("fps", 1e-9)), BAD_DATA, ["fps must be at least 0.001"]),
    ("units-m", _sidecar(_set("units", "m")), BAD_DATA, ["units", "mm"]),
    ("video-number", _sidecar(_set("video", 3)), BAD_DATA, ["video must be a file name"]),
    ("camera-string", _sidecar(_set("camera", "cam")), BAD_DATA, ["camera must be"]),
    ("K-2x3", _sidecar(_set("camera.K", [[1, 0, 0], [0, 1, 0]])), BAD_DATA, ["camera.K"]),
    ("K-string", _sidecar(_set("camera.K.0.0", "60")), BAD_DATA, ["camera.K[0][0]"]),
    ("K-focal-1e-9", _sidecar(_set("camera.K.0.0", 1e-9)), BAD_DATA, ["K[0][0]", "at least"]),
    ("K-focal-negative", _sidecar(_set("camera.K.1.1", -60)), BAD_DATA, ["K[1][1]", "> 0"]),
    ("K-skew-row", _sidecar(_set("camera.K.1.0", 0.5)), BAD_DATA, ["K[1][0] must be 0"]),
    ("R-not-rotation", _sidecar(_set("camera.R.0.0", 3.0)), BAD_DATA, ["not a rotation"]),
    ("t-ragged", _sidecar(_set("camera.t", [1, [2], 3])), BAD_DATA, ["camera.t"]),
    ("dist-3", _sidecar(_set("camera.dist", [0, 0, 0])), BAD_DATA, ["camera.dist"]),
    ("image-size-neg", _sidecar(_set("camera.image_size", [-64, 48])), BAD_DATA, ["image_size"]),
    ("image-size-frac", _sidecar(_set("camera.image_size", [64.5, 48])), BAD_DATA, ["image_size"]),
    ("joints-object", _sidecar(_set("joints", {"a": 1})), BAD_DATA, ["joints must be"]),
    ("joints-empty-name", _sidecar(_set("joints.1", "")), BAD_DATA, ["joints[1]"]),
    ("joints-slash", _sidecar(_set("joints.2", "right/wrist")), BAD_DATA, ["'right/wrist'", "/"]),
    ("joints-space", _sidecar(_set("joints.2", "right_wrist ")), BAD_DATA, ["white space"]),
    ("joints-repeat", _sidecar(_set("joints.2", "right_shoulder")), BAD_DATA, ["repeats"]),
    ("parents-unknown", _sidecar(_set("parents.2", "right_elbw")), BAD_DATA, ["right_elbw"]),
    ("parents-cycle", _sidecar(_cycle), BAD_DATA, ["cycle"]),
    ("parents-no-root", _sidecar(_set("parents.0", "right_wrist")), BAD_DATA, ["no root"]),
    ("parents-short", _sidecar(_set("parents", [None])), BAD_DATA, ["parents has 1"]),
    ("gt-not-array", _sidecar(_set("ground_truth", 5)), BAD_DATA, ["ground_truth must be"]),
    ("gt-empty", _sidecar(_set("ground_truth", [])), BAD_DATA, ["ground_truth is empty"]),
    ("gt0-null", _sidecar(_set("ground_truth.0", None)), BAD_DATA, ["ground_truth[0]"]),
    ("gt0-joint-null", _sidecar(_set("ground_truth.0.1", None)), BAD_DATA, ["ground_truth[0][1]"]),
    ("gt-point-2d", _sidecar(_set("ground_truth.2.1", [1, 2])), BAD_DATA, ["ground_truth[2][1]"]),
    ("gt-string", _sidecar(_set("ground_truth.1.0.2", "x")), BAD_DATA, ["ground_truth[1][0][2]"]),
    ("gt-behind-frame0", _sidecar(_behind(0)), BAD_DATA, ["ground_truth[0][2]", "behind"]),
    ("gt-behind-frame3", _sidecar(_behind(3)), BAD_DATA, ["ground_truth[3][2]", "behind"]),
    ("gt-bone-0mm", _sidecar(_zero_bone), BAD_DATA, ["bone", "0 mm"]),
    ("gt-longer-than-video", _sidecar(_long_gt), BAD_DATA, ["ground_truth has 8 frames"]),
    # -- sidecars: numbers JSON should not carry --------------------------------------------
    ("fps-NaN", _text_edit('"fps": 25.0', '"fps": NaN'), BAD_DATA, ["fps is NaN"]),
    ("fps-Infinity", _text_edit('"fps": 25.0', '"fps": Infinity'), BAD_DATA, ["fps is Infinity"]),
    ("fps-1e999", _text_edit('"fps": 25.0', '"fps": 1e999'), BAD_DATA, ["fps is Infinity"]),
    ("t-NaN", _text_edit('"t": [', '"t": [NaN, '), BAD_DATA, ["camera.t"]),
    ("gt-minus-Infinity", _text_edit("[[[", "[[[-Infinity, "), BAD_DATA, ["ground_truth[0]"]),
    (
        "fps-5000-digits",
        _text_edit('"fps": 25.0', f'"fps": {DIGITS_5000}'),
        BAD_DATA,
        ["clip.json", "5000 digits"],
    ),  # fmt: skip
    ("gt-5000-digits", _text_edit("[[[", f"[[[{DIGITS_5000}, "), BAD_DATA, ["5000 digits"]),
    (
        "fps-400-digits",
        _text_edit('"fps": 25.0', f'"fps": {DIGITS_400}'),
        BAD_DATA,
        ["fps is too large a number"],
    ),  # fmt: skip
    # -- sidecars: broken files ---------------------------------------------------------------
    (
        "duplicate-key",
        _text_edit('"fps": 25.0', '"fps": 25.0, "fps": 30'),
        BAD_DATA,
        ["duplicate key 'fps'"],
    ),  # fmt: skip
    ("not-utf8", _raw(b'{"schema": "jcmm-clip/1", "units": "\xff\xfe"}'), BAD_DATA, ["not UTF-8"]),
    ("truncated-json", _raw('{"schema": "jcmm-clip/1", "fps": 2'), BAD_DATA, ["not valid JSON"]),
    ("empty-sidecar", _raw(""), BAD_DATA, ["sidecar is empty"]),
    ("whitespace-sidecar", _raw("\n \n"), BAD_DATA, ["sidecar is empty"]),
    ("nested-too-deep", _raw("[" * 100000 + "]" * 100000), BAD_DATA, ["clip.json"]),
    ("sidecar-is-folder", _sidecar_is_folder, BAD_DATA, ["clip.json", "not a file"]),
    ("sidecar-option-folder", _sidecar_option_folder, USAGE, ["folder", "directory"]),
    ("sidecar-option-missing", _args("--sidecar", "{tmp}/nope.json"), BAD_DATA, ["nope.json"]),
    # -- videos -------------------------------------------------------------------------------
    ("video-missing", _video(None), BAD_DATA, ["clip.avi", "video not found"]),
    ("video-and-sidecar-missing", _no_video_no_sidecar, BAD_DATA, ["samp.avi", "video not found"]),
    ("video-named-missing", _sidecar_names_missing_video, BAD_DATA, ["elsewhere.avi", "not found"]),
    ("video-empty", _video(b""), BAD_DATA, ["clip.avi"]),
    ("video-not-a-video", _video(b"hello, I am text\n" * 50), BAD_DATA, ["clip.avi"]),
    ("video-truncated", _truncated_video, BAD_DATA, ["clip.avi"]),
    ("video-wrong-size", _small_video, BAD_DATA, ["clip.avi", "32x24", "image_size"]),
    ("video-is-folder", _video_is_folder, USAGE, ["v.avi", "directory"]),
    # -- options ------------------------------------------------------------------------------
    ("seed-negative", _args("--seed", "-1"), USAGE, ["--seed"]),
    ("seed-2^64", _args("--seed", str(2**64)), USAGE, ["--seed"]),
    ("seed-text", _args("--seed", "abc"), USAGE, ["--seed", "abc"]),
    ("seed-5000-digits", _args("--seed", DIGITS_5000), USAGE, ["--seed", "5000 digits"]),
    ("particles-5000-digits", _args("-n", DIGITS_5000), USAGE, ["--particles", "5000 digits"]),
    ("particles-zero", _args("-n", "0"), USAGE, ["--particles"]),
    ("particles-negative", _args("-n", "-5"), USAGE, ["--particles"]),
    ("particles-text", _args("-n", "many"), USAGE, ["--particles", "many"]),
    (
        "frame-memory-negative",
        _args("--frame-memory", "-1"),
        USAGE,
        ["--frame-memory", "0 or more"],
    ),
    (
        "frame-memory-negative-record",
        _args("--frame-memory", "-5", command="record"),
        USAGE,
        ["--frame-memory"],
    ),
    ("particles-1e9", _args("-n", "1000000000"), USAGE, ["needs about", "GiB", "the machine has"]),
    ("particles-1e9-record", _args("-n", "1000000000", command="record"), USAGE, ["needs about"]),
    ("spf-combinations", _args("-n", "100000", "--algorithm", "spf"), USAGE, ["combinations"]),
    ("frames-reversed", _args("--frames", "3:2"), USAGE, ["--frames", "empty"]),
    ("frames-text", _args("--frames", "x"), USAGE, ["--frames", "A:B"]),
    ("frames-negative", _args("--frames", "-1:3"), USAGE, ["negative"]),
    ("seed-underscore", _args("--seed", "1_000"), USAGE, ["--seed", "no underscores"]),
    ("sigma-underscore", _args("--sigma", "1_600"), USAGE, ["--sigma", "no underscores"]),
    ("frames-past-end", _args("--frames", "0:99"), USAGE, ["clip.avi", "5 frames"]),
    ("frames-start-past-end", _args("--frames", "7:"), USAGE, ["clip.avi", "starts at frame 7"]),
    ("frames-5000-digits", _args("--frames", DIGITS_5000 + ":"), USAGE, ["5000 digits"]),
    ("frames-no-gt-start", _no_gt_start, USAGE, ["clip.avi", "frame 3", "ground truth"]),
    ("views-unknown", _args("--views", "C9"), BAD_DATA, ["C9"]),
    ("views-empty", _args("--views", ","), USAGE, ["--views"]),
    ("views-twice", _args("--views", "C1,C1"), USAGE, ["twice"]),
    ("camera-not-cal", _args("--camera", "{tmp}/clip.json"), USAGE, [".cal"]),
    (
        "compare-and-algorithm",
        _args("--compare", "--algorithm", "spf", command="record"),
        USAGE,
        ["--compare"],
    ),  # fmt: skip
    ("synth-frames-1e9", _synth("{tmp}/s", "--frames", "1000000000"), USAGE, ["at most 100000"]),
    (
        "synth-frames-5000-digits",
        _synth("{tmp}/s", "--frames", DIGITS_5000),
        USAGE,
        ["--frames", "5000 digits"],
    ),  # fmt: skip
    ("synth-frames-2", _synth("{tmp}/s", "--frames", "2"), USAGE, ["at least 3"]),
    ("synth-seed-negative", _synth("{tmp}/s", "--seed", "-1"), USAGE, ["--seed"]),
    ("synth-noise-nan", _synth("{tmp}/s", "--noise", "nan"), USAGE, ["--noise"]),
    ("synth-views-0", _synth("{tmp}/s", "--views", "0"), USAGE, ["--views"]),
    ("synth-views-99", _synth("{tmp}/s", "--views", "99"), USAGE, ["--views"]),
    ("synth-name-slash", _synth("{tmp}/s", "--name", "a/b"), USAGE, ["--name"]),
    ("synth-mocap-without-bvh", _synth("{tmp}/s", "--body", "mocap"), USAGE, ["needs --bvh"]),
    ("views-share-a-video", _views_of_one_video, BAD_DATA, ["two.json", "views[1].video"]),
    # -- outputs ------------------------------------------------------------------------------
    (
        "output-is-sidecar",
        _args("-o", "{tmp}/clip.json", command="record"),
        USAGE,
        ["clip.json", "input"],
    ),  # fmt: skip
    ("output-is-video", _args("-o", "{tmp}/clip.avi", command="record"), USAGE, ["input"]),
    ("output-folder", _to_folder("record", "-o"), USAGE, ["runs", "folder"]),
    (
        "output-missing-folder",
        _args("-o", "{tmp}/no/such/out.rrd", command="record"),
        USAGE,
        ["does not exist"],
    ),  # fmt: skip
    ("output-symlink-loop", _loop("record", "-o"), USAGE, ["loop.rrd", "symbolic links"]),
    ("output-under-file", _under_file("record", "-o"), USAGE, ["file.txt"]),
    ("metrics-is-sidecar", _args("--metrics", "{tmp}/clip.json"), USAGE, ["input"]),
    ("metrics-folder", _to_folder("track", "--metrics"), USAGE, ["folder"]),
    ("metrics-symlink-loop", _loop("track", "--metrics"), USAGE, ["loop.rrd"]),
    ("metrics-under-file", _under_file("track", "--metrics"), USAGE, ["file.txt"]),
    ("trajectory-is-video", _args("--trajectory", "{tmp}/clip.avi"), USAGE, ["input"]),
    (
        "trajectory-is-output",
        _args("-o", "{tmp}/x.csv", "--trajectory", "{tmp}/x.csv", command="record"),
        USAGE,
        ["x.csv"],
    ),  # fmt: skip
    ("output-read-only", _read_only("record", "-o"), USAGE, ["kept.rrd", "read-only"]),
    ("metrics-read-only", _read_only("track", "--metrics", "m.json"), USAGE, ["read-only"]),
    (
        "trajectory-read-only",
        _read_only("track", "--trajectory", "t.csv"),
        USAGE,
        ["t.csv", "read-only"],
    ),  # fmt: skip
    ("synth-over-read-only", _synth_over_read_only, USAGE, ["clip.json", "read-only"]),
    (
        "output-beside-clip-in-read-only-folder",
        _read_only_folder_with_clip,
        USAGE,
        ["clip.rrd", "read-only by its mode", "--output PATH"],
    ),  # fmt: skip
    (
        "metrics-in-read-only-folder",
        _into_read_only_folder("track", "{video}", "--metrics", "{tmp}/ro/m.json"),
        USAGE,
        ["--metrics", "m.json", "read-only by its mode"],
    ),  # fmt: skip
    (
        "synth-into-read-only-folder",
        _into_read_only_folder("synth", "{tmp}/ro", "--frames", "3"),
        USAGE,
        ["OUT_DIR", "is read-only by its mode"],
    ),  # fmt: skip
    (
        "synth-under-read-only-folder",
        _into_read_only_folder("synth", "{tmp}/ro/new", "--frames", "3"),
        USAGE,
        ["cannot create it in", "read-only by its mode"],
    ),  # fmt: skip
    ("output-dash", _args("-o", "-", command="record"), USAGE, ["file called '-'", "/dev/stdout"]),
    ("metrics-dash", _args("--metrics", "-"), USAGE, ["--metrics -", "/dev/stdout"]),
    ("synth-dash", _synth("-", "--frames", "3"), USAGE, ["folder called '-'"]),
    ("synth-into-file", _synth_into_file, USAGE, ["file.txt"]),
    ("synth-under-file", _synth_under_file, USAGE, ["file.txt"]),
]


def _tree(folder: Path) -> dict[str, tuple]:
    """Every entry under ``folder`` (not following links): its kind, size and mtime."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in dirnames + filenames:
            path = Path(dirpath) / name
            info = path.lstat()
            out[str(path.relative_to(folder))] = (info.st_mode, info.st_size, info.st_mtime_ns)
    return out


def _error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("Error:")]


@pytest.mark.parametrize("setup, status, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_hostile_input(make_clip, tmp_path: Path, setup, status: int, words: list[str]) -> None:
    clip = make_clip(5)
    args = setup(clip, tmp_path)
    before = _tree(tmp_path)
    result = CliRunner().invoke(cli, args)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exc_info
    text = result.output
    assert "Traceback" not in text
    assert result.exit_code == status, text
    errors = _error_lines(text)
    assert len(errors) == 1, text
    for word in words:
        assert word in errors[0], errors[0]
    assert len(errors[0]) < 600, errors[0]  # one readable line, not a 5000-digit echo
    assert _tree(tmp_path) == before, "something was written"


def test_a_clip_in_a_read_only_folder_is_tracked_with_its_output_elsewhere(make_clip, tmp_path):
    # The folder's mode protects the data, not the clip from being read: only writing is refused.
    clip = make_clip(5)
    data = _read_only_folder(tmp_path, "data", clip.video, clip.sidecar)
    result = CliRunner().invoke(
        cli, ["record", str(data / "clip.avi"), "-o", str(tmp_path / "r.rrd")]
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "r.rrd").stat().st_size > 0
    assert sorted(p.name for p in data.iterdir()) == ["clip.avi", "clip.json"]


def test_the_corpus_is_large() -> None:
    assert len(CASES) >= 60
    assert len({c[0] for c in CASES}) == len(CASES)


def test_docs_reliability_lists_every_case() -> None:
    doc = (ROOT / "docs" / "reliability.md").read_text(encoding="utf-8")
    rows = set(re.findall(r"^\| (\S+) \|", doc, re.M)) - {"case"}
    ids = {c[0] for c in CASES}
    assert ids - rows == set(), "cases docs/reliability.md does not list"
    assert rows - ids == set(), "rows of docs/reliability.md no case runs"


# --------------------------------------------------------------------------------------------
# A few in a real process: what a user sees on the terminal, stderr alone


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "jcmm_viz.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )


@pytest.mark.parametrize(
    "case",
    ["fps-5000-digits", "video-and-sidecar-missing", "particles-1e9", "output-symlink-loop"],
)
def test_hostile_input_in_a_process(make_clip, tmp_path: Path, case: str) -> None:
    _, setup, status, words = next(c for c in CASES if c[0] == case)
    clip = make_clip(5)
    args = setup(clip, tmp_path)
    before = _tree(tmp_path)
    done = _run(args, tmp_path)
    assert "Traceback" not in done.stderr + done.stdout
    assert done.returncode == status, done.stderr
    errors = _error_lines(done.stderr)
    assert len(errors) == 1 and not _error_lines(done.stdout), done.stderr
    for word in words:
        assert word in errors[0]
    assert _tree(tmp_path) == before


def test_a_line_break_in_a_file_name_stays_on_the_one_line(make_clip, tmp_path):
    """A sidecar's video name may hold a line break: the error shows it as \\n."""
    import json

    from click.testing import CliRunner

    from jcmm_viz.cli.main import cli

    files = make_clip()
    data = json.loads(files.sidecar.read_text())
    data["video"] = "clip.avi\n"
    files.sidecar.write_text(json.dumps(data))
    result = CliRunner().invoke(cli, ["track", str(files.sidecar)])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert result.output.strip().splitlines() == [
        f"Error: {tmp_path / 'clip.avi'}\\n: video not found"
    ]


def test_a_file_name_that_is_not_utf8_is_one_line_not_a_crash(make_clip, tmp_path):
    """OpenCV's VideoCapture segfaults on a name Python holds with surrogates (bytes that
    are not UTF-8): refused before OpenCV sees it, the bytes shown as \\xff, in a real
    process (a crash would be exit 139)."""
    import os
    import subprocess
    import sys

    files = make_clip()
    folder = os.fsencode(tmp_path)
    video = os.fsdecode(folder + b"/\xff\xfe.avi")
    os.rename(files.video, video)
    os.rename(files.sidecar, os.fsdecode(folder + b"/\xff\xfe.json"))
    proc = subprocess.run(
        [sys.executable, "-m", "jcmm_viz", "track", video, "-n", "4"],
        capture_output=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 1, proc
    assert proc.stderr.decode().strip().splitlines() == [
        f"Error: {tmp_path}/\\xff\\xfe.avi: the file name is not valid UTF-8, which OpenCV "
        "cannot open; rename the file"
    ]


def test_control_characters_in_an_output_path_stay_on_the_one_line(make_clip, tmp_path):
    from click.testing import CliRunner

    from jcmm_viz.cli.main import cli

    files = make_clip()
    target = tmp_path / "no\nsuch" / "x\x1b[2J.rrd"
    result = CliRunner().invoke(cli, [str(files.video), "-o", str(target)])
    assert result.exit_code == 2
    assert result.output.strip().splitlines()[-1] == (
        f"Error: --output {tmp_path}/no\\nsuch/x\\x1b[2J.rrd: the folder {tmp_path}/no\\nsuch "
        "does not exist"
    )


def test_every_command_error_is_put_on_one_line() -> None:
    """The commands' errors are one class (CommandError, and OutputError and CannotRead
    beneath it, exit 1 / 2 / 2), which escapes a message's control characters and undecodable
    bytes itself, so no raise site can forget to."""
    from jcmm_viz.cli.inspect import CannotRead
    from jcmm_viz.cli.outputs import CommandError, OutputError

    message = "out\ndir/x\x1b.rrd \udcff: cannot write"
    for error, status in ((CommandError, 1), (OutputError, 2), (CannotRead, 2)):
        raised = error(message)
        assert isinstance(raised, CommandError) and raised.exit_code == status
        assert raised.format_message() == "out\\ndir/x\\x1b.rrd \\xff: cannot write"
