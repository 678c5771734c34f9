"""`main.py --headless`: screenshots and videos of motion files, and its error messages."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bench.scenes import OFFSETS, walk
from dno.motion import skeleton as sk
from render import HeadlessUnavailable, Palette, create_headless_context

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module", autouse=True)
def needs_egl():
    try:
        create_headless_context().release()
    except HeadlessUnavailable as exc:
        pytest.skip(f"headless OpenGL (EGL) is not available on this machine: {exc}")


def run_main(*args: str) -> int:
    """main.py's main() in this process (imports are paid once); SystemExit messages re-raised as such."""
    import main

    return main.main(["--headless", *args])


def check_character_in_view(path: Path, size: tuple[int, int]) -> None:
    """The screenshot at `path` is `size` (W, H) and shows the character: the body's colour on at least 1 % of
    it (2.9 % for a pose at 160x120), centred across, and the top corners far from it (the sky)."""
    rgb = np.asarray(Image.open(path).convert("RGB")).astype(int)
    assert rgb.shape == (size[1], size[0], 3)
    body_colour = np.array(Palette().body[:3]) * 255
    body = np.abs(rgb - body_colour).max(axis=-1) <= 40
    assert body.mean() > 0.01, body.mean()
    assert abs(np.argwhere(body)[:, 1].mean() - size[0] / 2) < size[0] / 6
    for corner in (rgb[:4, :4], rgb[:4, -4:]):
        assert np.abs(corner.reshape(-1, 3).mean(axis=0) - body_colour).max() > 60


def test_the_command_line_entry_point(walk_npy, tmp_path):
    out = tmp_path / "cli.png"
    result = subprocess.run([sys.executable, "main.py", "--headless", "--open", str(walk_npy), "--size", "160x90",
                             "--screenshot", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "wrote" in result.stdout and Image.open(out).size == (160, 90)


@pytest.fixture(scope="module")
def walk_npy(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("motion") / "walk.npy"
    np.save(path, walk(24).astype(np.float32))
    return path


def test_screenshot_of_a_joints_npy(walk_npy, tmp_path):
    out = tmp_path / "shot.png"
    assert run_main("--open", str(walk_npy), "--frame", "10", "--size", "320x180", "--onion", "1",
                    "--screenshot", str(out)) == 0
    check_character_in_view(out, (320, 180))


def test_screenshot_of_a_single_pose_and_negative_frame(tmp_path):
    pose = tmp_path / "pose.npy"
    np.save(pose, walk(2)[0])
    out = tmp_path / "pose.png"
    assert run_main("--open", str(pose), "--frame", "-1", "--size", "160x120", "--screenshot", str(out)) == 0
    check_character_in_view(out, (160, 120))


def test_video_of_a_frame_range(walk_npy, tmp_path):
    import imageio.v2 as imageio

    out = tmp_path / "walk.mp4"
    assert run_main("--open", str(walk_npy), "--frames", "4:12", "--size", "256x144", "--video", str(out)) == 0
    with imageio.get_reader(out) as reader:
        frames = [f for f in reader]
    assert len(frames) == 8 and frames[0].shape == (144, 256, 3)


def test_screenshot_of_a_bvh(tmp_path):
    from dno.motion.bvh import write_bvh

    motion = walk(12)
    rotations = sk.ik(motion, OFFSETS)
    path = tmp_path / "walk.bvh"
    write_bvh(path, sk.JOINT_NAMES, sk.PARENTS, OFFSETS, motion[:, 0], rotations, frame_time=1.0 / sk.FPS)
    out = tmp_path / "bvh.png"
    assert run_main("--open", str(path), "--frame", "5", "--size", "200x120", "--screenshot", str(out)) == 0
    check_character_in_view(out, (200, 120))


def test_screenshot_of_a_features_npy(tmp_path):
    from dno.motion.representation import joints_to_features

    features = joints_to_features(walk(16), OFFSETS)
    path = tmp_path / "features.npy"
    np.save(path, features.astype(np.float32))
    out = tmp_path / "features.png"
    assert run_main("--open", str(path), "--size", "200x120", "--screenshot", str(out)) == 0
    check_character_in_view(out, (200, 120))


@pytest.mark.parametrize("args, message", [
    (["--open", "nowhere.npy", "--screenshot", "x.png"], "does not exist"),
    (["--screenshot", "x.png"], "needs --open"),
    (["--open", "main.py", "--screenshot", "x.png"], "neither .bvh"),
    (["--open", "{walk}"], "needs --screenshot"),
    (["--open", "{walk}", "--frame", "99", "--screenshot", "x.png"], "outside"),
    (["--open", "{walk}", "--size", "big", "--screenshot", "x.png"], "size must look like"),
    (["--open", "{walk}", "--frames", "30:40", "--video", "x.mp4"], "select nothing"),
])
def test_clear_errors(walk_npy, tmp_path, capsys, args, message):
    args = [a.replace("{walk}", str(walk_npy)).replace("x.", str(tmp_path / "x.")) for a in args]
    with pytest.raises(SystemExit) as exc:
        run_main(*args)
    assert exc.value.code != 0
    assert message in str(exc.value.code) + capsys.readouterr().err


def test_a_wrongly_shaped_array_is_refused(tmp_path):
    path = tmp_path / "bad.npy"
    np.save(path, np.zeros((5, 21, 3)))
    with pytest.raises(SystemExit, match=r"expected joints \(F, 22, 3\)"):
        run_main("--open", str(path), "--screenshot", str(tmp_path / "x.png"))
