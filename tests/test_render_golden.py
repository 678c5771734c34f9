"""Headless renders of fixed scenes against reference PNGs, pixel probes, GL object lifecycle.

Regenerate the references after an intended change of the picture with
    DNO_UPDATE_GOLDEN=1 .venv/bin/python -m pytest tests/test_render_golden.py
and look at tests/golden/*.png before committing them. On a mismatch the actual image, the
reference and an amplified difference are written to out/test-render/.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bench.scenes import FIGURE, front_camera, full_scene, handles_scene, t_pose, t_pose_scene, walk_scene
from dno.motion import skeleton as sk
from render import (
    Camera,
    HandleState,
    HeadlessRenderer,
    HeadlessUnavailable,
    Obstacle,
    OffscreenTarget,
    Palette,
    Renderer,
    Scene,
    TargetMarker,
    save_png,
)

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = Path(__file__).resolve().parent / "golden"
OUT = ROOT / "out" / "test-render"
UPDATE = os.environ.get("DNO_UPDATE_GOLDEN") == "1"
SIZE = (480, 270)
MEAN_TOLERANCE = 1.0     # mean absolute difference per channel, in 0..255
STRONG = 48              # a pixel differs strongly if any channel is off by more than this
STRONG_SHARE = 0.0005    # at most this share of strongly differing pixels (65 of 480 x 270)
PROBE_TOLERANCE = 6      # per channel, for a handle's centre pixel

SCENES = {
    "t_pose": t_pose_scene,
    "walk_ghost_onion": walk_scene,
    "handles_paths_obstacle": handles_scene,
    "full": full_scene,
}


@pytest.fixture(scope="module")
def hr():
    try:
        renderer = HeadlessRenderer(SIZE)
    except HeadlessUnavailable as exc:
        pytest.skip(f"headless OpenGL (EGL) is not available on this machine: {exc}")
    yield renderer
    renderer.release()


def image_difference(actual: np.ndarray, expected: np.ndarray) -> tuple[float, float]:
    """(mean absolute difference, share of strongly differing pixels) of two (H, W, 3) uint8 images."""
    diff = np.abs(actual.astype(np.int16) - expected.astype(np.int16))
    return float(diff.mean()), float((diff.max(axis=-1) > STRONG).mean())


def golden_mismatch(name: str, actual: np.ndarray, reference: str | None = None) -> str | None:
    """None if `actual` matches tests/golden/<reference or name>.png, else a message (diff images
    are written to out/test-render/). With DNO_UPDATE_GOLDEN=1 the reference is rewritten instead."""
    path = GOLDEN / f"{reference or name}.png"
    if UPDATE and reference is None:
        save_png(path, actual)
        return None
    if not path.exists():
        return f"{path} is missing; run with DNO_UPDATE_GOLDEN=1 to create it"
    expected = np.asarray(Image.open(path).convert("RGB"))
    if expected.shape != actual.shape:
        return f"{name}: size {actual.shape} differs from the reference {expected.shape}"
    mean, share = image_difference(actual, expected)
    if mean <= MEAN_TOLERANCE and share <= STRONG_SHARE:
        return None
    OUT.mkdir(parents=True, exist_ok=True)
    save_png(OUT / f"{name}-actual.png", actual)
    save_png(OUT / f"{name}-expected.png", expected)
    diff = np.abs(actual.astype(np.int16) - expected.astype(np.int16))
    save_png(OUT / f"{name}-diff.png", np.clip(diff * 4, 0, 255).astype(np.uint8))
    return (f"{name}: mean abs difference {mean:.3f} (tolerance {MEAN_TOLERANCE}), strongly differing pixels "
            f"{share:.3%} (tolerance {STRONG_SHARE:.3%}); see {OUT}/{name}-diff.png")


# ---- golden images ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(SCENES))
def test_scene_matches_golden(hr, name):
    message = golden_mismatch(name, hr.render(SCENES[name]()))
    assert message is None, message


def test_a_moved_arm_fails_the_golden(hr):
    scene = t_pose_scene()
    pose = scene.pose.copy()
    pose[[18, 20]] += np.array([0.0, 0.08, 0.0])  # raise the left forearm by 8 cm
    message = golden_mismatch("negative-pose", hr.render(replace(scene, pose=pose)), reference="t_pose")
    assert message is not None and "strongly differing" in message
    assert (OUT / "negative-pose-diff.png").exists()


def test_one_changed_handle_state_fails_the_golden(hr):
    scene = t_pose_scene()
    states = scene.handle_states.copy()
    states[18] = HandleState.SELECTED
    message = golden_mismatch("negative-handle", hr.render(replace(scene, handle_states=states)), reference="t_pose")
    assert message is not None


def test_rendering_is_repeatable(hr):
    scene = full_scene()
    first = hr.render(scene)
    hr.render(t_pose_scene())  # a different camera in between invalidates the cached backdrop
    assert np.array_equal(first, hr.render(scene))


# ---- pixel probes -----------------------------------------------------------------------------------

def _probe_joints(cam: Camera, pose: np.ndarray, size: tuple[int, int], radius_px: float) -> list[int]:
    """Joints whose handle centre no other handle can cover (any nearer handle is far enough away)."""
    uvw = cam.project(pose, size)
    keep = []
    for j in range(len(pose)):
        d = np.hypot(uvw[:, 0] - uvw[j, 0], uvw[:, 1] - uvw[j, 1])
        d[j] = np.inf
        if (d > 1.3 * radius_px + 2.0).all():
            keep.append(j)
    return keep


def test_each_handle_centre_shows_its_state_colour():
    size = (640, 480)
    cam, pose, pal = front_camera(), t_pose(), Palette()
    states = np.array([i % 4 for i in range(sk.NUM_JOINTS)])
    scene = Scene(sk.PARENTS, camera=cam, pose=pose, figure=FIGURE, handle_states=states)
    with HeadlessRenderer(size) as hr_big:
        rgb = hr_big.render(scene)
    probed = _probe_joints(cam, pose, size, 1.3 * scene.handle_px)
    assert len(probed) >= 12, probed
    uvw = cam.project(pose, size)
    for j in probed:
        u, v = uvw[j, :2]
        got = rgb[int(v), int(u)].astype(int)
        want = np.round(np.asarray(pal.handle(HandleState(states[j]))[:3]) * 255).astype(int)
        assert np.abs(got - want).max() <= PROBE_TOLERANCE, (sk.JOINT_NAMES[j], got, want)


def test_a_target_marker_shows_a_ring_and_a_dot(hr):
    cam, pose, pal = front_camera(), t_pose(), Palette()
    target = np.array([0.4, 1.8, 0.0])
    rgb = hr.render(Scene(sk.PARENTS, camera=cam, pose=pose, figure=FIGURE, targets=(TargetMarker(20, target),)))
    u, v = cam.project(target, SIZE)[:2]
    want = np.round(np.asarray(pal.target[:3]) * 255)
    r = 1.4 * Scene(sk.PARENTS).handle_px
    assert np.abs(rgb[int(v), int(u)] - want).max() <= PROBE_TOLERANCE  # the dot
    assert np.abs(rgb[int(v), int(u + 0.8 * r)] - want).max() <= PROBE_TOLERANCE  # the ring
    assert np.abs(rgb[int(v), int(u + 0.42 * r)] - want).max() > 40  # the gap between them


def test_a_hidden_handle_shows_through_faded(hr):
    cam, pose, pal = front_camera(), t_pose(), Palette()
    knee = 5  # right knee, behind a post standing between it and the camera
    post = Obstacle((float(pose[knee, 0]), 1.0), 0.12, 1.2)
    states = np.zeros(sk.NUM_JOINTS, dtype=np.int64)
    states[knee] = HandleState.PINNED
    base = Scene(sk.PARENTS, camera=cam, pose=pose, figure=FIGURE, obstacles=(post,))
    u, v = cam.project(pose[knee], SIZE)[:2]
    behind = hr.render(base)[int(v), int(u)].astype(float)
    shown = hr.render(replace(base, handle_states=states))[int(v), int(u)].astype(float)
    handle = np.asarray(pal.handle_pinned[:3]) * 255
    expected = 0.35 * handle + 0.65 * behind
    assert np.abs(shown - expected).max() <= 8, (shown, expected)


def test_image_rows_run_top_down(hr):
    rgb = hr.render(Scene(sk.PARENTS, camera=Camera(target=(0, 1, 0), pitch=0.0, distance=3.0))).astype(int)
    pal = Palette()
    horizon = np.round(np.asarray(pal.sky_horizon[:3]) * 255)
    assert np.abs(rgb[0].mean(axis=0) - horizon).sum() > np.abs(rgb[SIZE[1] // 2 - 1].mean(axis=0) - horizon).sum()
    assert rgb[0].mean() < rgb[SIZE[1] // 2 - 4].mean()  # the zenith is darker than the horizon


# ---- GL objects -------------------------------------------------------------------------------------

def test_renderer_creates_lazily_and_releases_explicitly(hr):
    with hr.ctx:
        _lazy_and_released(hr.ctx)


def _lazy_and_released(ctx) -> None:
    renderer = Renderer(ctx)
    assert renderer._gl is None
    target = OffscreenTarget(ctx, (160, 90))
    scene = replace(t_pose_scene(), camera=replace(t_pose_scene().camera, yaw=math.radians(40)))
    renderer.render(scene, target.framebuffer)
    first = target.read_rgb()
    assert renderer._gl is not None and first.shape == (90, 160, 3)
    renderer.release()
    assert renderer._gl is None
    renderer.render(scene, target.framebuffer)  # usable again after release
    assert np.array_equal(first, target.read_rgb())
    renderer.release()
    target.release()


def test_one_renderer_serves_framebuffers_of_different_sizes(hr):
    shapes = []
    with hr.ctx:
        renderer = Renderer(hr.ctx)
        for size in [(200, 120), (96, 160)]:
            target = OffscreenTarget(hr.ctx, size)
            renderer.render(full_scene(), target.framebuffer)
            shapes.append(target.read_rgb().shape)
            target.release()
        renderer.release()
    assert shapes == [(120, 200, 3), (160, 96, 3)]
