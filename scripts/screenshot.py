"""Render a recording headlessly in the native Rerun viewer and save a PNG.

    python scripts/screenshot.py                          # docs/images/recording.png
    python scripts/screenshot.py run.rrd -o shot.png --frame 40
    python scripts/screenshot.py --compare -o docs/images/compare.png
    python scripts/screenshot.py --views 3 -o docs/images/recording_views.png

Without a recording, a synthetic clip is rendered (``jcmm_viz.synth.write_clip``) and recorded
with ``jcmm-viz CLIP`` into a temporary directory first.

How: the real viewer binary (``rerun_cli/rerun`` inside the installed rerun-sdk, not the
Python wrapper script) is started with ``--headless`` bound to 127.0.0.1 and driven with
``rr.experimental.ViewerClient``: open the file, seek to ``--frame`` paused, save a
screenshot. Rendering needs a Vulkan driver: Mesa's software rasteriser lavapipe
(Debian/Ubuntu package ``mesa-vulkan-drivers``) with ``WGPU_BACKEND=vulkan``. With
``--install`` this script runs ``apt-get install -y mesa-vulkan-drivers`` when the lavapipe
driver is missing (needs root). The viewer is stopped by its PID at the end.
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAVAPIPE = "/usr/share/vulkan/icd.d/lvp_icd*.json"


def viewer_binary() -> str:
    import rerun

    path = Path(rerun.__file__).parent.parent / "rerun_cli" / "rerun"
    if not path.exists():
        raise SystemExit(f"the rerun viewer binary is not at {path}; is rerun-sdk installed?")
    return str(path.resolve())


def ensure_lavapipe(install: bool) -> None:
    if glob.glob(LAVAPIPE):
        return
    if not install:
        raise SystemExit(
            "no lavapipe Vulkan driver (mesa-vulkan-drivers); install it or pass --install"
        )
    if shutil.which("apt-get") is None:
        raise SystemExit("no lavapipe Vulkan driver and no apt-get to install mesa-vulkan-drivers")
    subprocess.run(["apt-get", "install", "-y", "mesa-vulkan-drivers"], check=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_recording(
    out_dir: Path, frames: int, particles: int, compare: bool, views: int = 1
) -> Path:
    from jcmm_viz.synth import write_clip

    video, sidecar = write_clip(out_dir, frames=frames, seed=0, name="clip", views=views)
    rrd = out_dir / "clip.rrd"
    cmd = [
        sys.executable,
        "-m",
        "jcmm_viz.cli.main",
        str(video if views == 1 else sidecar),
        "-o",
        str(rrd),
        "-n",
        str(particles),
    ]
    if compare:
        cmd.append("--compare")
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return rrd


def screenshot(rrd: Path, png: Path, *, frame: int, size: str, settle: float) -> None:
    import rerun as rr

    port = free_port()
    env = dict(os.environ, WGPU_BACKEND="vulkan")
    cmd = [viewer_binary(), "--headless", "--bind", "127.0.0.1", "--port", str(port)]
    cmd += ["--window-size", size, "--hide-welcome-screen"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        client = None
        for _ in range(100):
            if proc.poll() is not None:
                raise SystemExit(f"the viewer exited with status {proc.returncode}")
            try:
                client = rr.experimental.ViewerClient.connect(
                    f"rerun+http://127.0.0.1:{port}/proxy"
                )
                client.get_state()
                break
            except Exception:
                client = None
                time.sleep(0.2)
        if client is None:
            raise SystemExit("the viewer did not answer")
        client.open(str(rrd.resolve()))
        time.sleep(settle)
        client.set_time("frame", sequence=frame, play_state="paused")
        time.sleep(settle)
        png.parent.mkdir(parents=True, exist_ok=True)
        client.save_screenshot(str(png.resolve()))
        for _ in range(50):  # the viewer writes the file asynchronously
            if png.exists() and png.stat().st_size > 0:
                break
            time.sleep(0.1)
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def recompress(png: Path) -> None:
    """Drop the alpha channel and store the PNG at the highest compression (about 40% smaller)."""
    import cv2

    image = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    if image is not None:
        if image.ndim == 3 and image.shape[2] == 4:
            image = image[:, :, :3]
        cv2.imwrite(str(png), image, [cv2.IMWRITE_PNG_COMPRESSION, 9])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "recording", nargs="?", type=Path, help="A .rrd (default: record a synthetic clip)."
    )
    parser.add_argument(
        "-o", "--out", type=Path, default=ROOT / "docs" / "images" / "recording.png"
    )
    parser.add_argument("--frame", type=int, default=60, help="Frame to show (default 60).")
    parser.add_argument("--size", default="1600x1000", help="Window size WxH (default 1600x1000).")
    parser.add_argument(
        "--settle", type=float, default=4.0, help="Seconds to let the viewer load/paint."
    )
    parser.add_argument("--frames", type=int, default=120, help="Frames of the synthetic clip.")
    parser.add_argument("--particles", "-n", type=int, default=100)
    parser.add_argument(
        "--compare", action="store_true", help="Record the synthetic clip with --compare."
    )
    parser.add_argument(
        "--views", type=int, default=1, help="Cameras of the synthetic clip (default 1)."
    )
    parser.add_argument(
        "--install", action="store_true", help="apt-get install mesa-vulkan-drivers if missing."
    )
    args = parser.parse_args(argv)

    ensure_lavapipe(args.install)
    with tempfile.TemporaryDirectory(prefix="jcmm_screenshot_") as tmp:
        rrd = args.recording
        if rrd is None:
            rrd = make_recording(Path(tmp), args.frames, args.particles, args.compare, args.views)
        screenshot(rrd, args.out, frame=args.frame, size=args.size, settle=args.settle)
    if not args.out.exists():
        print(f"no screenshot was written to {args.out}", file=sys.stderr)
        return 1
    recompress(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
