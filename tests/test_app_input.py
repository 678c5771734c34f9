"""The editor's input logic without any window, GL or torch: the viewport controller on hand-made
Pointer frames against a recording stand-in for the session, the console, key mapping, playback."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from imgui_bundle import imgui

from app.console import Console
from app.events import from_glfw_key
from app.host import Host
from app.state import AppState
from app.viewport_controller import Pointer, ViewportController, resample
from dno.motion.skeleton import FPS, JOINT_NAMES, PARENTS
from editing.rig import Rig
from render import Camera, ray_camera_plane

SIZE = (800, 600)


@dataclass
class Recorder:
    """Stands in for editing.Session: records the edit calls the controller makes."""

    calls: list = field(default_factory=list)
    rig: Rig = Rig(tuple(JOINT_NAMES), tuple(PARENTS), FPS, 196, (), ())
    is_take: bool = False  # a clip (a take's task progress counts windows, not seeds)

    def __getattr__(self, name):
        return lambda *a, **k: self.calls.append((name, a, k))


@dataclass
class Snap:
    shown: object
    constraints: tuple = ()
    version: int = 1
    busy: bool = False


@dataclass
class Shown:
    joints: np.ndarray

    @property
    def frames(self) -> int:
        return len(self.joints)


def make_state(frames: int = 30) -> tuple[AppState, Recorder]:
    rng = np.random.default_rng(0)
    joints = np.zeros((frames, 22, 3), np.float32)
    joints[:, :, 1] = np.linspace(0.1, 1.7, 22)
    joints[:, :, 0] = rng.uniform(-0.3, 0.3, 22)
    rec = Recorder()
    host = Host(lambda: rec, default=None, find_recoverable=False)
    host.session = rec
    state = AppState(host, camera=Camera(target=(0.0, 0.9, 0.0), yaw=0.3, pitch=0.2, distance=4.0))
    state.snap = Snap(Shown(joints))
    return state, rec


def at(state: AppState, joint: int) -> tuple[float, float]:
    u, v, _ = state.camera.project(state.pose[joint], SIZE)
    return float(u), float(v)


def frames(points, button: int = 0, **mods):
    """Pointer frames: hover the first point, press, move through the rest, release."""
    pts = [tuple(p) for p in points]
    down = tuple(i == button for i in range(3))
    up = (False, False, False)
    out = [Pointer(*pts[0], SIZE, **mods), Pointer(*pts[0], SIZE, pressed=down, down=down, **mods)]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        out.append(Pointer(*b, SIZE, down=down, du=b[0] - a[0], dv=b[1] - a[1], **mods))
    out.append(Pointer(*pts[-1], SIZE, released=down, down=up, **mods))
    return out


def run(ctrl: ViewportController, state: AppState, pointers) -> None:
    for p in pointers:
        ctrl.update(p, state)


def test_a_joint_drag_streams_targets_on_the_camera_facing_plane():
    state, rec = make_state()
    state.set_frame(7)
    u, v = at(state, 21)
    ctrl = ViewportController()
    run(ctrl, state, frames([(u, v), (u + 10, v - 5), (u + 30, v - 20)]))
    drags = [c for c in rec.calls if c[0] == "drag"]
    assert len(drags) == 2 and state.selected == 21 and ctrl.gesture is None
    joint, frame, to, hold = drags[-1][1]
    assert (joint, frame, hold) == (21, 7, None)
    want = ray_camera_plane(state.camera, state.camera.pixel_ray(u + 30, v - 20, SIZE), state.pose[21])
    assert np.allclose(to, want + (state.pose[21] - ray_camera_plane(
        state.camera, state.camera.pixel_ray(u, v, SIZE), state.pose[21])), atol=1e-9)


def test_a_drag_holds_over_the_range_when_asked():
    state, rec = make_state()
    state.set_frame(10)
    state.range, state.hold_range = (5, 15), True
    u, v = at(state, 20)
    run(ViewportController(), state, frames([(u, v), (u + 20, v)]))
    assert [c for c in rec.calls if c[0] == "drag"][-1][1][3] == (5, 15)
    assert rec.calls[-1][:2] == ("release", (20, 10))  # the mouse-up commits the drag at once


def test_left_drag_on_empty_space_orbits_and_a_click_there_deselects():
    state, rec = make_state()
    state.selected = 3
    yaw = state.camera.yaw
    run(ViewportController(), state, frames([(20, 20), (60, 20)]))
    assert state.camera.yaw != yaw and state.selected == 3 and rec.calls == []
    run(ViewportController(), state, frames([(20, 20), (21, 20)]))
    assert state.selected is None


def test_middle_pans_wheel_zooms_alt_orbits_over_a_handle():
    state, rec = make_state()
    target = state.camera.target
    run(ViewportController(), state, frames([(20, 20), (20, 60)], button=2))
    assert state.camera.target != target
    d = state.camera.distance
    ViewportController().update(Pointer(20, 20, SIZE, wheel=1.0), state)
    assert state.camera.distance == pytest.approx(d * 0.88)
    u, v = at(state, 21)
    yaw = state.camera.yaw
    run(ViewportController(), state, frames([(u, v), (u + 40, v)], alt=True))
    assert state.camera.yaw != yaw and rec.calls == []


def test_the_path_tool_resamples_the_stroke_over_the_edit_frames():
    state, rec = make_state(frames=21)
    state.tool = "path"
    pts = [state.camera.project(np.array([x, 0.0, z]), SIZE)[:2] for x, z in ((0, 0), (0.5, 0.5), (1.0, 1.5))]
    run(ViewportController(), state, frames(pts))
    name, (frame_list, points), _ = rec.calls[-1]
    assert name == "set_root_path" and frame_list == list(range(21)) and len(points) == 21
    assert np.allclose(points[0], (0, 0), atol=1e-6) and np.allclose(points[-1], (1.0, 1.5), atol=1e-6)
    assert state.draft_path is None


def test_the_obstacle_tool_sizes_by_dragging_and_moves_an_existing_one():
    state, rec = make_state()
    state.tool = "obstacle"
    a = state.camera.project(np.array([1.0, 0.0, 0.5]), SIZE)[:2]
    b = state.camera.project(np.array([1.4, 0.0, 0.5]), SIZE)[:2]
    run(ViewportController(), state, frames([a, b]))
    name, (centre, radius), _ = rec.calls[-1]
    assert name == "add_obstacle" and np.allclose(centre, (1.0, 0.5), atol=1e-6) and radius == pytest.approx(0.4)
    assert state.tool == "drag"  # one obstacle per click
    state.tool = "obstacle"

    @dataclass(frozen=True)
    class Obs:
        id: str = "obstacle:1"
        kind: str = "obstacle"

        def get(self, key):
            return {"center": (1.0, 0.5), "radius": 0.4}[key]

    state.snap = Snap(state.snap.shown, constraints=(Obs(),))
    c = state.camera.project(np.array([1.6, 0.0, 0.9]), SIZE)[:2]
    run(ViewportController(), state, frames([a, c]))
    name, (cid, centre), _ = rec.calls[-1]
    assert name == "move_obstacle" and cid == "obstacle:1" and np.allclose(centre, (1.6, 0.9), atol=1e-6)


def test_the_obstacle_tool_orbits_above_the_horizon_and_shift_keeps_it():
    state, rec = make_state()
    state.tool = "obstacle"
    sky = state.camera.project(np.array([0.0, 3.0, -30.0]), SIZE)[:2]  # far behind the character, up in the air
    yaw = state.camera.yaw
    run(ViewportController(), state, frames([sky, (sky[0] + 40, sky[1])]))
    assert state.camera.yaw != yaw and rec.calls == [] and state.tool == "obstacle"
    a = state.camera.project(np.array([1.0, 0.0, 0.5]), SIZE)[:2]
    run(ViewportController(), state, frames([a, a], shift=True))
    assert rec.calls[-1][0] == "add_obstacle" and state.tool == "obstacle"
    run(ViewportController(), state, frames([a, a]))
    assert len(rec.calls) == 2 and state.tool == "drag"


def test_resample_is_even_in_arc_length():
    out = resample(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]]), 5)
    assert np.allclose(out, [[0, 0], [1, 0], [1, 1], [1, 2], [1, 3]])


def test_playback_loops_over_the_range_at_twenty_fps():
    state, _ = make_state(frames=30)
    state.playing, state.range = True, (10, 20)
    state.set_frame(18)
    state.advance(0.25)  # 5 frames: 18 -> 23 wraps to 13
    assert math.isclose(state.playhead, 13.0)
    state.loop = False
    state.set_frame(18)
    state.advance(1.0)
    assert state.frame == 20 and not state.playing


def test_glfw_keys_map_to_imgui_keys():
    assert from_glfw_key(90) == imgui.Key.z and from_glfw_key(32) == imgui.Key.space
    assert from_glfw_key(341) == imgui.Key.left_ctrl and from_glfw_key(49) == imgui.Key._1
    assert from_glfw_key(291) == imgui.Key.f2 and from_glfw_key(9999) is None


def test_the_console_evaluates_executes_continues_blocks_and_recalls():
    c = Console({"s": "session"})
    c.submit("s")
    c.submit("for i in range(2):")
    assert c.prompt == "... "
    c.submit("    print('line', i)")
    c.submit("")
    c.submit("undefined_name")
    assert c.wait_idle()
    texts = [line.text for line in c.lines]
    assert "'session'" in texts and "line 0" in texts and "line 1" in texts
    assert c.lines[-1].kind == "error" and "NameError" in c.lines[-1].text
    assert c.recall(1) == "undefined_name" and c.recall(99) == ""


def test_the_canvas_redraws_only_where_draw_lists_changed():
    from app.canvas import damage, merge

    size = (100, 100)
    a, b = (1, (0, 0, 10, 10)), (2, (50, 50, 20, 20))
    assert damage(None, [a, b], size) == [(0, 0, 100, 100)]  # first frame: everything
    assert damage([a, b], [a, b], size) == []  # nothing changed: nothing drawn
    moved = (3, (60, 60, 20, 20))
    assert damage([a, b], [a, moved], size) == [(50, 50, 30, 30)]  # old and new place of the changed list
    assert damage([a, b], [a], size) == [(0, 0, 100, 100)]  # a window came or went
    big = (4, (0, 0, 90, 90))
    assert damage([a, b], [big, b], size) == [(0, 0, 100, 100)]  # most of the screen: one full redraw
    assert sorted(merge([(0, 0, 5, 5), (4, 4, 5, 5), (20, 20, 1, 1)])) == [(0, 0, 9, 9), (20, 20, 1, 1)]


def test_the_window_opens_at_most_at_ninety_percent_of_the_work_area():
    from app.window import fit_size

    assert fit_size((1600, 900), (0, 0, 1280, 720)) == (1152, 648)
    assert fit_size((1600, 900), (0, 30, 3840, 2130), scale=2.0) == (1600, 900)  # 1728x958 logical px fit
    assert fit_size((1000, 600), (0, 0, 1920, 1080)) == (1000, 600)
    assert fit_size((200, 100), (0, 0, 1920, 1080)) == (640, 400)  # at least MIN_SIZE where the screen has it


def test_prefs_remember_the_window_size_and_the_dialog_folder(tmp_path):
    from app.recent import Prefs

    prefs = Prefs(tmp_path / "cfg" / "editor.json")
    assert prefs.window_size() is None and prefs.folder() == Path.home()
    prefs.set("window", [1200, 700])
    prefs.set("folder", str(tmp_path))
    again = Prefs(tmp_path / "cfg" / "editor.json")
    assert again.window_size() == (1200, 700) and again.folder() == tmp_path
    again.set("window", [5, 5])  # nonsense is ignored
    (tmp_path / "cfg" / "editor.json").write_text("{broken")
    assert Prefs(tmp_path / "cfg" / "editor.json").window_size() is None


def test_task_progress_says_seed_k_of_n_the_step_and_the_time_left(monkeypatch):
    import time
    from types import SimpleNamespace

    from app.panels.optimizer import job_progress

    state, _ = make_state()
    state.snap = SimpleNamespace(busy=True, seed_of=(2, 4), progress=0.5, step=7, objective_cm=1.234, job="refine")
    state._series_started = 100.0
    monkeypatch.setattr(time, "perf_counter", lambda: 115.0)  # 15 s for 1.5 of 4 seeds: 25 s to go
    fraction, text = job_progress(state)
    assert fraction == pytest.approx(1.5 / 4) and text == "seed 2/4  step 7  1.23 cm  about 25 s left"
    state.snap = SimpleNamespace(busy=True, seed_of=(1, 1), progress=0.01, step=1, objective_cm=None, job="refine")
    assert job_progress(state)[1] == "step 1"  # one seed, too early for an estimate
    state.session.is_take = True  # a take's refine runs its windows in turn
    state.snap = SimpleNamespace(busy=True, seed_of=(3, 6), progress=0.5, step=9, objective_cm=None, job="refine")
    assert job_progress(state)[1].startswith("window 3/6  step 9")
