"""``jcmm-viz synth OUT_DIR``: render a synthetic clip bundle with full ground truth."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import click

from jcmm_viz.cli.options import FLOAT, INTEGER, DeferredStop, exit_code_of
from jcmm_viz.cli.outputs import CommandError, Output, check_outputs, output_folder
from jcmm_viz.errors import JcmmError

MOTION_CHOICES = ("mixed", "frontal", "depth", "across", "fast")
#: jcmm_viz.synth.BODY_MOTIONS (not imported, as MOTION_CHOICES is not, to keep --help light).
BODY_CHOICES = ("still", "lunge", "mocap")
#: The most views --views takes (jcmm_viz.scene.MAX_VIEWS; not imported, to keep --help light).
MAX_VIEWS = 8


#: The most frames synth renders: 100 000 frames are 67 minutes at 25 fps and about 3 GB of
#: video per view; the motion is computed whole before rendering (several arrays of
#: frames x 4 float64), so a billion would need tens of GiB before the first frame.
MAX_FRAMES = 100_000


def _frames(ctx: click.Context, param: click.Parameter, value: int) -> int:
    if value < 3:
        raise click.BadParameter(f"must be at least 3, got {value}")
    if value > MAX_FRAMES:
        raise click.BadParameter(
            f"must be at most {MAX_FRAMES} ({MAX_FRAMES / 25 / 60:.0f} minutes at 25 fps, about "
            f"3 GB of video per view), got {value}"
        )
    return value


def _seed(ctx: click.Context, param: click.Parameter, value: int) -> int:
    if value < 0:
        raise click.BadParameter(f"must be a non-negative integer, got {value}")
    return value


def _noise(ctx: click.Context, param: click.Parameter, value: float) -> float:
    if not math.isfinite(value) or value < 0:
        raise click.BadParameter(f"must be a finite number >= 0, got {value}")
    return value


def _start(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
    if value is not None and (not math.isfinite(value) or value < 0):
        raise click.BadParameter(f"must be a finite number of seconds >= 0, got {value}")
    if value is not None and ctx.params.get("bvh") is None:
        raise click.BadParameter("needs --bvh PATH")
    return value


def _bvh(ctx: click.Context, param: click.Parameter, value: Path | None):
    """Parse the file now, so a malformed BVH is reported as a bad --bvh value."""
    if value is None:
        return None
    from jcmm_viz.bvh import read_bvh

    try:
        return read_bvh(value)
    except JcmmError as exc:
        raise click.BadParameter(str(exc)) from None


def _body(ctx: click.Context, param: click.Parameter, value: str) -> str:
    if value == "mocap" and ctx.params.get("bvh") is None:
        raise click.BadParameter(
            "'mocap' is the motion capture's own body motion: needs --bvh PATH"
        )
    return value


def _views(ctx: click.Context, param: click.Parameter, value: int) -> int:
    if not 1 <= value <= MAX_VIEWS:
        raise click.BadParameter(f"must be from 1 to {MAX_VIEWS} views, got {value}")
    return value


def _name(ctx: click.Context, param: click.Parameter, value: str) -> str:
    if not value or value.startswith(".") or any(sep in value for sep in ("/", "\\")):
        raise click.BadParameter(
            f"must be a plain file stem (no '/', not starting with '.'), got {value!r}"
        )
    return value


@click.command(
    "synth",
    epilog="""Examples:

\b
  jcmm-viz synth out/
  jcmm-viz synth out/ --frames 100 --seed 3 --motion depth
  jcmm-viz synth out/ --frames 100 --seed 0 --motion mixed --name sample
  jcmm-viz synth out/ --bvh ../shared/data/mocap/cmu_02_05_punch_strike.bvh --frames 60
  jcmm-viz synth out/ --views 3 --motion frontal   # out/clip_C1.avi .. clip_C3.avi, clip.json
  jcmm-viz synth out/ --body lunge --views 3       # the body lunges: the shoulder moves
  jcmm-viz synth out/ --bvh ../shared/data/mocap/cmu_02_05_punch_strike.bvh --body mocap
""",
)
@click.argument("out_dir", type=click.Path(path_type=Path), callback=output_folder)
@click.option(
    "--frames",
    type=INTEGER,
    default=150,
    show_default=True,
    callback=_frames,
    help=f"Number of frames (3 to {MAX_FRAMES}) at 25 fps.",
)
@click.option(
    "--seed",
    type=INTEGER,
    default=0,
    show_default=True,
    callback=_seed,
    help="Seed of the motion, camera jitter, bone lengths, background and noise.",
)
@click.option(
    "--noise",
    type=FLOAT,
    default=2.0,
    show_default=True,
    callback=_noise,
    help="Gaussian pixel noise sigma in grey levels (>= 0).",
)
@click.option(
    "--motion",
    type=click.Choice(MOTION_CHOICES),
    default="mixed",
    show_default=True,
    help="mixed: all components; frontal: the paper's setting, no self-occlusion; "
    "depth: mostly toward/away from the camera; "
    "across: mostly in the image plane; fast: quicker components, 1.5 m/s peak.",
)
@click.option(
    "--name",
    default="clip",
    show_default=True,
    callback=_name,
    help="File stem: writes NAME.avi and NAME.json (with --views N > 1: NAME_C1.avi .. "
    "NAME_CN.avi and NAME.json).",
)
@click.option(
    "--views",
    type=INTEGER,
    default=1,
    show_default=True,
    callback=_views,
    metavar="N",
    help=f"Film the same motion with N calibrated cameras (1-{MAX_VIEWS}) and write a "
    "jcmm-clip/2 multi-view sidecar. C1 is the one-view clip's camera (its video is the same); "
    "C2 stands at the subject's right, C3 behind on the right, C4 in front on the right, "
    "then C5 front-left, C6 behind, C7 left and C8 behind-left, all about 3.5 m from the arm. "
    "A motion that leaves a view is an error.",
)
@click.option(
    "--bvh",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    is_eager=True,
    callback=_bvh,
    help="Render this motion-capture file's right arm (CC_Base rig, e.g. the CMU fixtures) "
    "instead of a synthetic motion: resampled to 25 fps, the shoulder pinned (unless --body "
    "mocap), the subject turned to face the camera; --motion is ignored.",
)
@click.option(
    "--bvh-start",
    type=FLOAT,
    default=None,
    callback=_start,
    metavar="SECONDS",
    help="With --bvh: start this many seconds into the motion.  [default: 0]",
)
@click.option(
    "--body",
    type=click.Choice(BODY_CHOICES),
    default="still",
    show_default=True,
    callback=_body,
    help="still: the subject stands, the shoulder fixed (the paper's clips); lunge: the whole "
    "body steps up to 500 mm sideways and 200 mm towards or away from C1 and dips, at up to "
    "about 0.7 m/s, the arm moving on it (the chain's root moves, as a real subject's does); "
    "mocap: with --bvh, the motion capture's own shoulder motion, the body following it.",
)
def synth(
    out_dir: Path,
    frames: int,
    seed: int,
    noise: float,
    motion: str,
    name: str,
    views: int,
    bvh,
    bvh_start: float | None,
    body: str,
) -> None:
    """Render a synthetic right-arm clip bundle into OUT_DIR (created if missing).

    Writes OUT_DIR/NAME.avi (MJPG, 640x480, 25 fps) and OUT_DIR/NAME.json (the jcmm-clip/1
    sidecar: camera calibration and per-frame 3D ground truth of shoulder, elbow and wrist
    in mm), then prints the two paths. The same options give the same files.

    With --views N > 1: OUT_DIR/NAME_C1.avi .. NAME_CN.avi, one per camera, and the
    jcmm-clip/2 sidecar OUT_DIR/NAME.json with every camera; prints the N + 1 paths.

    With --bvh the arm follows real motion capture (jcmm_viz.bvh: the CMU files credit
    mocap.cs.cmu.edu, NSF EIA-0196217); a motion that leaves the camera's view is an error.
    """
    from jcmm_viz.synth import view_video_name

    files = [f"{name}.json"] + (
        [f"{name}.avi"] if views == 1 else [view_video_name(name, k) for k in range(views)]
    )
    check_outputs(
        inputs=[getattr(bvh, "path", None)],
        extra=[Output(out_dir / file, "OUT_DIR", through=False, parents=True) for file in files],
    )
    try:
        with DeferredStop(at_once=True):  # write_clip removes its temporary files on the way out
            _write(out_dir, frames, seed, noise, motion, name, views, bvh, bvh_start, body)
    except KeyboardInterrupt as exc:
        click.echo("interrupted: nothing written", err=True)
        sys.exit(exit_code_of(exc))


def _write(out_dir, frames, seed, noise, motion, name, views, bvh, bvh_start, body) -> None:
    from jcmm_viz.synth import view_video_name, write_clip

    try:
        if bvh is None:
            video, sidecar = write_clip(
                out_dir,
                frames=frames,
                seed=seed,
                noise=noise,
                motion=motion,
                name=name,
                views=views,
                body=body,
            )
        else:
            from jcmm_viz.bvh import camera_arm
            from jcmm_viz.clip import file_sha256

            trajectory = camera_arm(
                bvh, seed=seed, start_s=bvh_start or 0.0, frames=frames,
                pin_shoulder=body != "mocap",
            )  # fmt: skip
            source = {
                "file": Path(bvh.path).name,
                "sha256": file_sha256(Path(bvh.path)),
                "start_s": float(bvh_start or 0.0),
                "frames": frames,
            }
            video, sidecar = write_clip(
                out_dir, trajectory=trajectory, seed=seed, noise=noise, name=name, views=views,
                source=source, body=body,
            )  # fmt: skip
    except OSError as exc:
        reason = exc.strerror or str(exc)
        where = exc.filename or out_dir
        raise CommandError(f"cannot write the clip to {where}: {reason}") from None
    except (JcmmError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    if views == 1:
        click.echo(str(video))
    else:
        for k in range(views):
            click.echo(str(video.with_name(view_video_name(name, k))))
    click.echo(str(sidecar))


if __name__ == "__main__":  # python -m jcmm_viz.cli.synth OUT_DIR ...
    synth()
