"""Camera, picking, ray-plane and instance maths of render/ (no GL needed): exact values."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.scenes import front_camera, t_pose, walk
from dno.motion import skeleton as sk
from render import Camera, HandleState, Obstacle, Ray, Scene, mannequin, pick_joint, ray_camera_plane, ray_ground
from render import instances as inst
from render.playback import facing_yaw, motion_scene, portrait_camera
from render.scene import Palette, motion_path, onion_skins, root_trajectory, target_path

SIZE = (640, 480)
ROOT = Path(__file__).resolve().parent.parent


# ---- camera -----------------------------------------------------------------------------------

def test_eye_position_from_yaw_and_pitch():
    cam = Camera(target=(1.0, 2.0, 3.0), yaw=0.0, pitch=0.0, distance=5.0)
    np.testing.assert_allclose(cam.eye, [1.0, 2.0, 8.0], atol=1e-12)
    cam = replace(cam, yaw=math.pi / 2)
    np.testing.assert_allclose(cam.eye, [6.0, 2.0, 3.0], atol=1e-12)
    cam = replace(cam, yaw=0.0, pitch=math.pi / 6)
    np.testing.assert_allclose(cam.eye, [1.0, 2.0 + 2.5, 3.0 + 5.0 * math.cos(math.pi / 6)], atol=1e-12)


def test_view_matrix_is_rigid_and_maps_eye_to_origin():
    cam = Camera(target=(0.3, 0.9, -1.0), yaw=0.7, pitch=0.4, distance=3.0)
    v = cam.view_matrix()
    np.testing.assert_allclose(v[:3, :3] @ v[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(v @ np.append(cam.eye, 1.0), [0, 0, 0, 1], atol=1e-12)
    target_view = v @ np.append(cam.target, 1.0)
    np.testing.assert_allclose(target_view[:3], [0, 0, -3.0], atol=1e-12)


def test_target_projects_to_image_centre_at_its_distance():
    cam = Camera(target=(0.2, 1.1, 0.4), yaw=-0.6, pitch=0.3, distance=2.5)
    np.testing.assert_allclose(cam.project(np.array(cam.target), SIZE), [320.0, 240.0, 2.5], atol=1e-9)


def test_project_known_point_front_camera():
    # Eye at (0, 1, 4) looking at -Z; a point 1 m right and 0.5 m up at the target's depth.
    cam = Camera(target=(0.0, 1.0, 0.0), yaw=0.0, pitch=0.0, distance=4.0, fov_y=math.radians(90))
    uvw = cam.project(np.array([1.0, 1.5, 0.0]), SIZE)
    focal = 240.0 / math.tan(math.radians(45))  # pixels per unit of x / depth
    np.testing.assert_allclose(uvw, [320.0 + focal * 1.0 / 4.0, 240.0 - focal * 0.5 / 4.0, 4.0], atol=1e-9)


def test_pixel_ray_round_trips_through_project():
    cam = Camera(target=(0.5, 0.8, 1.0), yaw=1.1, pitch=0.35, distance=3.3)
    for u, v in [(0.0, 0.0), (639.5, 10.25), (320.0, 240.0), (100.0, 470.0)]:
        ray = cam.pixel_ray(u, v, SIZE)
        assert abs(np.linalg.norm(ray.direction) - 1.0) < 1e-12
        np.testing.assert_allclose(cam.project(ray.at(2.7), SIZE)[:2], [u, v], atol=1e-8)


def test_centre_ray_is_the_view_direction():
    cam = Camera(target=(0.0, 0.0, 0.0), yaw=0.4, pitch=0.5, distance=2.0)
    ray = cam.pixel_ray(320.0, 240.0, SIZE)
    np.testing.assert_allclose(ray.direction, -cam.eye / np.linalg.norm(cam.eye), atol=1e-12)


def test_orbit_clamps_pitch_and_zoom_clamps_distance():
    cam = Camera(pitch=0.0, distance=4.0)
    assert cam.orbit(0.0, 10.0).pitch == pytest.approx(math.radians(89.0))
    assert cam.orbit(0.0, -10.0).pitch == pytest.approx(-math.radians(89.0))
    assert cam.orbit_pixels(100.0, 0.0).yaw == pytest.approx(cam.yaw - 0.8)
    assert cam.zoom(0.5).distance == pytest.approx(2.0)
    assert cam.zoom(1e-6).distance == pytest.approx(0.3)
    assert cam.zoom(1e6).distance == pytest.approx(80.0)


def test_pan_keeps_the_grabbed_point_under_the_cursor():
    cam = Camera(target=(0.0, 1.0, 0.0), yaw=0.3, pitch=0.2, distance=3.0)
    panned = cam.pan_pixels(40.0, -25.0, SIZE)
    np.testing.assert_allclose(panned.project(np.array(cam.target), SIZE)[:2], [360.0, 215.0], atol=1e-9)
    assert panned.distance == cam.distance and panned.yaw == cam.yaw


def test_follow_moves_the_target_and_keeps_its_height():
    cam = Camera(target=(0.0, 1.0, 0.0))
    assert cam.follow(np.array([2.0, 0.5, -1.0])).target == (2.0, 1.0, -1.0)
    assert cam.follow(np.array([2.0, 0.5, -1.0]), smoothing=0.75).target == (0.5, 1.0, -0.25)
    assert cam.follow(np.array([2.0, 0.5, -1.0]), keep_height=False).target == (2.0, 0.5, -1.0)


def test_framing_fits_every_point_in_view():
    points = walk(40).reshape(-1, 3)
    cam = Camera(yaw=0.8, pitch=0.3).framing(points)
    uvw = cam.project(points, SIZE)
    assert (uvw[:, 2] > 0).all()
    assert (uvw[:, 0] >= 0).all() and (uvw[:, 0] <= SIZE[0]).all()
    assert (uvw[:, 1] >= 0).all() and (uvw[:, 1] <= SIZE[1]).all()


# ---- picking and rays -----------------------------------------------------------------------------

def test_pick_each_joint_at_its_projection():
    cam, pose = front_camera(), t_pose()
    uvw = cam.project(pose, SIZE)
    for j in (15, 16, 17, 18, 19, 20, 21, 4, 5):
        assert pick_joint(cam, SIZE, pose, uvw[j, 0] + 2.0, uvw[j, 1] - 1.0) == j


def test_pick_misses_outside_the_radius():
    cam, pose = front_camera(), t_pose()
    u, v = cam.project(pose[20], SIZE)[:2]
    assert pick_joint(cam, SIZE, pose, u + 30.0, v, radius_px=12.0) is None
    assert pick_joint(cam, SIZE, pose, 5.0, 5.0) is None
    assert pick_joint(cam, SIZE, np.zeros((0, 3)), 320.0, 240.0) is None


def test_pick_prefers_the_nearer_handle_on_a_tie():
    cam = front_camera()
    behind, front = np.array([0.0, 0.9, -0.5]), np.array([0.0, 0.9, 0.5])  # both on the centre ray
    assert pick_joint(cam, SIZE, np.stack([behind, front]), 320.0, 240.0) == 1
    assert pick_joint(cam, SIZE, np.stack([front, behind]), 320.0, 240.0) == 0


def test_pick_ignores_points_behind_the_eye():
    cam = front_camera(distance=2.0)
    behind_eye = np.array([[0.0, 0.9, 5.0]])  # projects near the centre, but from behind
    assert pick_joint(cam, SIZE, behind_eye, 320.0, 240.0, radius_px=1000.0) is None


def test_ray_ground_exact_values():
    np.testing.assert_allclose(ray_ground(Ray(np.array([0.0, 2.0, 0.0]), np.array([0.0, -1.0, 0.0]))), [0, 0, 0])
    d = np.array([1.0, -1.0, 0.0]) / math.sqrt(2.0)
    np.testing.assert_allclose(ray_ground(Ray(np.array([0.0, 1.0, 0.0]), d)), [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(ray_ground(Ray(np.array([0.0, 1.0, 0.0]), d), height=0.25), [0.75, 0.25, 0.0],
                               atol=1e-15)
    assert ray_ground(Ray(np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))) is None  # parallel
    assert ray_ground(Ray(np.array([0.0, 1.0, 0.0]), np.array([0.0, 1.0, 0.0]))) is None  # pointing away


def test_camera_ray_hits_ground_at_the_target():
    cam = Camera(target=(0.5, 0.0, -0.25), yaw=0.9, pitch=math.radians(30), distance=4.0)
    hit = ray_ground(cam.pixel_ray(320.0, 240.0, SIZE))
    np.testing.assert_allclose(hit, [0.5, 0.0, -0.25], atol=1e-12)


def test_camera_facing_plane_keeps_the_joint_depth():
    cam = front_camera()  # forward is -Z
    joint = np.array([0.5, 1.2, 0.3])
    hit = ray_camera_plane(cam, cam.pixel_ray(100.0, 50.0, SIZE), joint)
    assert hit[2] == pytest.approx(0.3, abs=1e-12)
    np.testing.assert_allclose(cam.project(hit, SIZE)[:2], [100.0, 50.0], atol=1e-9)
    # From the joint's own pixel the drag point is the joint itself.
    u, v = cam.project(joint, SIZE)[:2]
    np.testing.assert_allclose(ray_camera_plane(cam, cam.pixel_ray(u, v, SIZE), joint), joint, atol=1e-12)


def test_camera_facing_plane_from_an_oblique_camera():
    cam = Camera(target=(0.0, 1.0, 0.0), yaw=0.6, pitch=0.4, distance=3.0)
    joint = np.array([0.2, 1.3, -0.1])
    hit = ray_camera_plane(cam, cam.pixel_ray(400.0, 300.0, SIZE), joint)
    _, _, forward = cam.basis()
    assert float((hit - joint) @ forward) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(cam.project(hit, SIZE)[:2], [400.0, 300.0], atol=1e-9)


# ---- scene data and instances ---------------------------------------------------------------------

def test_scene_checks_shapes():
    with pytest.raises(ValueError, match="pose must be"):
        Scene(sk.PARENTS, pose=np.zeros((21, 3)))
    with pytest.raises(ValueError, match="handle_states must be"):
        Scene(sk.PARENTS, pose=np.zeros((22, 3)), handle_states=np.zeros(3))
    with pytest.raises(ValueError, match="needs a pose"):
        Scene(sk.PARENTS, handle_states=np.zeros(22))


def test_bone_instances_follow_the_parents():
    pose = t_pose()
    figure = mannequin(sk.JOINT_NAMES, sk.PARENTS)
    rows = inst.bone_instances(pose, sk.PARENTS, figure, (1.0, 0.0, 0.0, 1.0))
    assert rows.shape == (21, inst.MESH_FLOATS)
    np.testing.assert_allclose(rows[:, 0:3], pose[list(sk.PARENTS[1:])], atol=1e-6)
    np.testing.assert_allclose(rows[:, 3:6], pose[1:], atol=1e-6)


def test_mannequin_nests_every_bone_start_inside_its_parent_end():
    figure = mannequin(sk.JOINT_NAMES, sk.PARENTS)
    for j, p in enumerate(sk.PARENTS):
        if p > 0:
            assert figure.bone_radii[j, 0] <= 0.9 * figure.bone_radii[p, 1] + 1e-12
    assert figure.joint_radii[sk.JOINT_NAMES.index("head")] > 0.08


def test_handle_instances_use_the_state_colours():
    pal = Palette()
    states = np.array([int(s) for s in HandleState] * 5 + [0, 0])
    rows = inst.handle_instances(t_pose(), states, 6.0, pal)
    for row, s in zip(rows, states, strict=True):
        np.testing.assert_allclose(row[4:8], pal.handle(HandleState(s)), atol=1e-6)
    assert rows[1, 3] > rows[0, 3]  # hovered handles are drawn larger


def test_line_instances_segments_dots_and_arc_length():
    line = root_trajectory(walk(10))
    rows = inst.line_instances([line])
    assert len(rows) == 9
    np.testing.assert_allclose(rows[1:, 15], rows[:-1, 16], atol=1e-6)  # arc length runs on
    dots = inst.line_instances([motion_path(walk(30), 20, range(5, 16), 10)])
    assert len(dots) == 10 + 11 and (dots[-11:, 0:3] == dots[-11:, 3:6]).all()
    assert len(inst.line_instances([target_path(np.zeros((1, 2)))])) == 0


def test_screen_rect_covers_projected_points_with_margin():
    cam = front_camera()
    pose = t_pose()
    vp = cam.view_projection(SIZE)
    x, y, w, h = inst.screen_rect(pose, vp, SIZE, margin_m=0.0, margin_px=0.0)
    uv = cam.project(pose, SIZE)
    assert x <= uv[:, 0].min() and x + w >= uv[:, 0].max()
    assert y <= (SIZE[1] - uv[:, 1]).min() and y + h >= (SIZE[1] - uv[:, 1]).max()
    assert inst.screen_rect(np.zeros((0, 3)), vp, SIZE, 0.1) is None
    behind = np.array([[0.0, 0.9, 10.0]])
    assert inst.screen_rect(behind, vp, SIZE, 0.1) == (0, 0, *SIZE)


def test_obstacle_instances_stand_on_the_ground():
    rows = inst.obstacle_instances([Obstacle((1.0, 2.0), 0.3, 1.5)], (1, 0, 0, 1))
    np.testing.assert_allclose(rows[0, :8], [1.0, 0.0, 2.0, 1.0, 1.5, 2.0, 0.3, 0.3])


def test_onion_skins_fade_with_distance_and_skip_missing_frames():
    layers = onion_skins(walk(20), 2, (-6, -2, 2, 6))
    assert len(layers) == 3  # frame -4 does not exist
    alphas = [layer.colour[3] for layer in layers]
    assert alphas[0] == pytest.approx(alphas[1]) and alphas[2] < alphas[1]


def test_playback_scene_and_portrait_camera():
    motion = walk(30)
    yaw = facing_yaw(motion[0], 1, 2)
    assert abs(yaw) < 0.1  # the walk starts facing +Z
    cam = portrait_camera(motion[10], yaw)
    uvw = cam.project(motion[10], SIZE)
    assert (uvw[:, 0] > 0).all() and (uvw[:, 0] < SIZE[0]).all() and (uvw[:, 1] > 0).all()
    scene = motion_scene(motion, 10, sk.PARENTS, None, cam)
    assert scene.polylines and scene.pose.shape == (22, 3)
    with pytest.raises(ValueError, match="outside"):
        motion_scene(motion, 30, sk.PARENTS, None, cam)


# ---- layering --------------------------------------------------------------------------------------

def test_render_imports_neither_torch_nor_dno():
    code = ("import sys, render, render.playback\n"
            "bad = [m for m in sys.modules if m == 'torch' or m.startswith('dno')]\n"
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
    for path in (ROOT / "render").glob("*.py"):
        assert not re.search(r"^\s*(import|from)\s+(torch|dno)\b", path.read_text(), re.MULTILINE), path


def test_a_camera_computes_its_matrices_once_and_hands_them_out_read_only():
    cam = Camera(target=(0.2, 1.0, -0.3), yaw=0.4, pitch=0.2, distance=3.0)
    vp = cam.view_projection((640, 480))
    assert vp is cam.view_projection((640, 480)) and cam.basis()[0] is cam.basis()[0]
    with pytest.raises(ValueError):
        vp[0, 0] = 0.0  # a caller cannot change what the next caller gets
    moved = cam.orbit(0.3, 0.0)  # a new camera: its own matrices
    fresh = moved.projection_matrix(640 / 480) @ moved.view_matrix()
    np.testing.assert_array_equal(moved.view_projection((640, 480)), fresh)
    assert not np.allclose(moved.view_projection((640, 480)), vp)
