"""Each view decoded once: the background pass keeps the scoring-level frames it decoded
(``pipeline.background_pass``), and a run that does not show the video tracks them
(``level_frames``) with the same bits as a run that decodes every frame twice."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from conftest import CLIP_SIZE, two_view_sidecar

from jcmm_viz import pipeline
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.cues import at_level, level_size
from jcmm_viz.pipeline import KeptFrames, background_pass, learn_backgrounds, run, track

WIDTH, HEIGHT = CLIP_SIZE
HALF = (WIDTH // 2, HEIGHT // 2)
#: Scored at half size, so a kept frame differs from a decoded one.
CONFIG = preset("robust", particles=24, seed=3, max_image_side=WIDTH // 2)


def same_events(a, b) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.frame == y.frame
        np.testing.assert_array_equal(x.estimate, y.estimate)
        for p, q in zip(x.joints, y.joints, strict=True):
            for name in ("particles", "log_likelihoods", "weights", "rects"):
                np.testing.assert_array_equal(getattr(p, name), getattr(q, name))
            assert p.log_likelihood_components.keys() == q.log_likelihood_components.keys()
            for cue, part in p.log_likelihood_components.items():
                np.testing.assert_array_equal(part, q.log_likelihood_components[cue])


def collect(clip, **options):
    seen = []
    result = run(clip, CONFIG, observers=[lambda e, image: seen.append((e, image))], **options)
    return result, [e for e, _ in seen], [image for _, image in seen]


# ---------------------------------------------------------------------------------------------
# at_level


def test_at_level_averages_a_full_frame_down_and_keeps_a_level_frame() -> None:
    rng = np.random.default_rng(0)
    full = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    level = at_level(full, CLIP_SIZE, 0.5)
    assert level.shape == (HEIGHT // 2, WIDTH // 2, 3)
    # Each pixel the mean of its 2x2 block (the halves are exact, INTER_AREA rounds)
    blocks = full.reshape(HEIGHT // 2, 2, WIDTH // 2, 2, 3).astype(np.int32).sum(axis=(1, 3))
    np.testing.assert_array_equal(level, (blocks + 2) // 4)
    assert at_level(level, CLIP_SIZE, 0.5) is level
    assert at_level(full, CLIP_SIZE, 1.0) is full
    with pytest.raises(ValueError, match="a 30x20 frame is neither the camera's 64x48 nor"):
        at_level(np.zeros((20, 30, 3), np.uint8), CLIP_SIZE, 0.5)


def test_the_clip_decodes_at_a_level_where_it_decodes(make_clip, tmp_path) -> None:
    files = make_clip(4, name="moving")
    clip = load_clip(files.video)
    full = [image for _, image in clip.frames()]
    for read_ahead in (0, 2):
        halves = [image for _, image in clip.frames(read_ahead=read_ahead, level=0.5)]
        assert [h.shape for h in halves] == [(HEIGHT // 2, WIDTH // 2, 3)] * 4
        for half, image in zip(halves, full, strict=True):
            np.testing.assert_array_equal(half, at_level(image, CLIP_SIZE, 0.5))
    two = load_clip(two_view_sidecar(files, tmp_path))
    for index, images in two.view_frames(1, 3, read_ahead=1, levels=[0.5, 1.0]):
        np.testing.assert_array_equal(images[0], at_level(full[index], CLIP_SIZE, 0.5))
        np.testing.assert_array_equal(images[1], full[index])
    with pytest.raises(ValueError, match="1 levels for 2 views"):
        two.view_frames(levels=[0.5])


# ---------------------------------------------------------------------------------------------
# The background pass


def test_the_pass_keeps_the_range_at_level_and_learns_the_same_backgrounds(make_clip) -> None:
    clip = load_clip(make_clip(8, name="moving").video)  # the root moves 60+ mm
    config = pipeline.clip_config(CONFIG, clip)
    alone = learn_backgrounds(clip, config)
    backgrounds, kept = background_pass(clip, config, keep=(2, 6))
    np.testing.assert_array_equal(backgrounds[0].image, alone[0].image)
    np.testing.assert_array_equal(backgrounds[0].known, alone[0].known)
    assert isinstance(kept, KeptFrames)
    assert (kept.start, kept.stop) == (2, 6)
    decoded = {i: image for i, image in clip.frames()}
    for index, images in kept:
        assert len(images) == 1
        expected = cv2.resize(decoded[index], HALF, interpolation=cv2.INTER_AREA)
        np.testing.assert_array_equal(images[0], expected)
    # Nothing asked for, nothing kept; a range past the clip's end is cut at it.
    assert background_pass(clip, config)[1] is None
    assert background_pass(clip, config, keep=(5, 5))[1] is None
    assert background_pass(clip, config, keep=(6, 8))[1].stop == 8


def test_the_pass_keeps_no_more_than_its_budget(make_clip, monkeypatch) -> None:
    clip = load_clip(make_clip(8, name="moving").video)
    config = pipeline.clip_config(CONFIG, clip)
    frame_bytes = 3 * np.prod(level_size(CLIP_SIZE, 0.5))
    monkeypatch.setattr(pipeline, "KEEP_BYTES", int(3.5 * frame_bytes))
    _, kept = background_pass(clip, config, keep=(0, 8))
    assert (kept.start, kept.stop) == (0, 3)
    monkeypatch.setattr(pipeline, "KEEP_BYTES", int(frame_bytes) - 1)
    assert background_pass(clip, config, keep=(0, 8))[1] is None


def test_the_budget_is_an_argument_too_and_zero_keeps_nothing(make_clip) -> None:
    clip = load_clip(make_clip(8, name="moving").video)
    config = pipeline.clip_config(CONFIG, clip)
    frame_bytes = 3 * int(np.prod(level_size(CLIP_SIZE, 0.5)))
    backgrounds, kept = background_pass(clip, config, keep=(0, 8), keep_bytes=2 * frame_bytes)
    assert (kept.start, kept.stop) == (0, 2)
    none, nothing = background_pass(clip, config, keep=(0, 8), keep_bytes=0)
    assert nothing is None
    np.testing.assert_array_equal(none[0].image, backgrounds[0].image)
    with pytest.raises(ValueError, match="keep_bytes must be >= 0, got -1"):
        background_pass(clip, config, keep=(0, 8), keep_bytes=-1)
    # A run that keeps nothing decodes every frame again: the same bits.
    _, kept_events, _ = collect(clip, level_frames=True)
    result, none_events, _ = collect(clip, level_frames=True, keep_bytes=0)
    same_events(kept_events, none_events)
    assert result.frames == 8


def test_the_default_frame_memory_is_at_most_a_quarter_of_the_machine(monkeypatch) -> None:
    from jcmm_viz.cli import options

    monkeypatch.setattr(options, "machine_memory", lambda: 64 << 30)
    assert options.default_frame_memory() == pipeline.KEEP_BYTES
    monkeypatch.setattr(options, "machine_memory", lambda: 2 << 30)
    assert options.default_frame_memory() == 512 << 20
    monkeypatch.setattr(options, "machine_memory", lambda: None)
    assert options.default_frame_memory() == pipeline.KEEP_BYTES


def test_frame_memory_is_the_budget_on_the_command_line(make_clip, tmp_path) -> None:
    from click.testing import CliRunner

    from jcmm_viz.cli import options
    from jcmm_viz.cli.main import cli

    assert options.DEFAULT_FRAME_MEMORY_MIB << 20 == pipeline.KEEP_BYTES
    files = make_clip(8, name="moving")
    runner = CliRunner()
    args = ["track", str(files.video), "-n", "24", "--seed", "3", "--max-image-side", "32"]
    default, none = (runner.invoke(cli, args + extra) for extra in ([], ["--frame-memory", "0"]))
    assert default.exit_code == 0 and none.exit_code == 0, default.output + none.output
    table = [line for line in default.output.splitlines() if not line.startswith("time per")]
    assert table == [line for line in none.output.splitlines() if not line.startswith("time per")]
    assert "right_wrist" in default.output
    bad = runner.invoke(cli, args + ["--frame-memory", "-1"])
    assert bad.exit_code == 2
    assert "Invalid value for '--frame-memory': must be 0 or more MiB, not -1" in bad.output
    out = tmp_path / "none.rrd"
    recorded = runner.invoke(cli, ["record", *args[1:], "--frame-memory", "0", "-o", str(out)])
    assert recorded.exit_code == 0, recorded.output
    from jcmm_viz.rrd import open_recording

    assert open_recording(out).runs[0].frames == list(range(8))


def test_nothing_is_kept_unless_every_view_is_learnt_from_the_clip(make_clip, tmp_path) -> None:
    files = make_clip(8, name="moving")
    first = next(load_clip(files.video).frames(0, 1))[1]
    assert cv2.imwrite(str(tmp_path / "bg.png"), np.full_like(first, 90))
    given = load_clip(two_view_sidecar(files, tmp_path, first={"background": "bg.png"}))
    config = pipeline.clip_config(CONFIG, given)
    backgrounds, kept = background_pass(given, config, keep=(0, 8))
    assert kept is None and all(b is not None for b in backgrounds)
    still = load_clip(make_clip(6, name="still").video)  # a root that stays put: no pass
    assert background_pass(still, pipeline.clip_config(CONFIG, still), keep=(0, 6)) == (
        (None,),
        None,
    )


# ---------------------------------------------------------------------------------------------
# Tracking the kept frames


@pytest.mark.parametrize("views", [1, 2])
def test_tracking_kept_frames_gives_the_same_bits(make_clip, tmp_path, monkeypatch, views):
    files = make_clip(8, name="moving")
    clip = load_clip(files.video if views == 1 else two_view_sidecar(files, tmp_path))
    full, full_events, full_images = collect(clip)
    level, level_events, level_images = collect(clip, level_frames=True)
    same_events(full_events, level_events)
    assert full.frames == level.frames == 8
    assert full.background_s > 0 and level.background_s > 0
    for big, small in zip(full_images, level_images, strict=True):
        big, small = (x if views > 1 else (x,) for x in (big, small))
        assert [b.shape for b in big] == [(HEIGHT, WIDTH, 3)] * views
        for b, s in zip(big, small, strict=True):
            np.testing.assert_array_equal(s, at_level(b, CLIP_SIZE, 0.5))
    # Fewer kept than tracked: the rest are decoded, at their level too; the same bits.
    frame_bytes = views * 3 * int(np.prod(level_size(CLIP_SIZE, 0.5)))
    monkeypatch.setattr(pipeline, "KEEP_BYTES", 3 * frame_bytes)
    _, some_events, some_images = collect(clip, level_frames=True)
    same_events(full_events, some_events)
    for a, b in zip(level_images, some_images, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_tracking_kept_frames_from_a_later_start(make_clip) -> None:
    clip = load_clip(make_clip(8, name="moving").video)
    decoded = [e for e, _ in track(clip, CONFIG, start=3, stop=7)]
    backgrounds, kept = background_pass(clip, pipeline.clip_config(CONFIG, clip), keep=(3, 7))
    events = [
        e
        for e, _ in track(
            clip, CONFIG, start=3, stop=7, backgrounds=backgrounds, level_frames=True, kept=kept
        )
    ]
    assert [e.frame for e in events] == [3, 4, 5, 6]
    same_events(decoded, events)


def test_kept_frames_are_refused_where_they_do_not_fit(make_clip) -> None:
    clip = load_clip(make_clip(8, name="moving").video)
    _, kept = background_pass(clip, pipeline.clip_config(CONFIG, clip), keep=(0, 4))
    with pytest.raises(ValueError, match="track them with level_frames"):
        next(track(clip, CONFIG, kept=kept))
    with pytest.raises(ValueError, match="frames 0:4 kept, not from 1 within 8"):
        next(track(clip, CONFIG, start=1, level_frames=True, kept=kept))
    with pytest.raises(ValueError, match="frames 0:4 kept, not from 0 within 3"):
        next(track(clip, CONFIG, stop=3, level_frames=True, kept=kept))
    late = dataclasses.replace(kept, start=2)
    with pytest.raises(ValueError, match="frames 2:6 kept"):
        next(track(clip, CONFIG, level_frames=True, kept=late))
