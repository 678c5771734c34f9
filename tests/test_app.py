"""The editor UI, headless: the whole UI renders into an offscreen EGL framebuffer and synthetic
mouse / key events go through ImGui exactly as a window's do. Assertions are on the session's
state and on the pixels. A tiny random prior keeps the optimisation fast; a Gate is not needed
because every check waits (without timing) for the session to be idle.
"""

from __future__ import annotations

import numpy as np
import pytest
from imgui_bundle import imgui

from app import events as ev
from app.demo import drag_joint, ground_stroke, place_obstacle
from app.headless import HeadlessStudio
from app.host import DefaultMotion, Host
from app.panels import files
from render import Palette

F = 40
SIZE = (1100, 640)
K = imgui.Key


@pytest.fixture
def gl(headless_gl):
    return headless_gl


@pytest.fixture
def hs(studio_of):
    return studio_of(SIZE, F)


def constraint(hs: HeadlessStudio, cid: str):
    return next((c for c in hs.state.snap.constraints if c.id == cid), None)


def colour_near(rgb: np.ndarray, xy: tuple[float, float], colour, radius: int = 3, tol: int = 40) -> bool:
    """Whether a pixel within `radius` of xy has `colour` (an RGBA tuple in [0, 1]) within `tol`."""
    x, y = int(round(xy[0])), int(round(xy[1]))
    patch = rgb[max(y - radius, 0):y + radius + 1, max(x - radius, 0):x + radius + 1].astype(int)
    want = np.array([round(c * 255) for c in colour[:3]])
    return bool((np.abs(patch - want).max(axis=-1) <= tol).any())


def test_the_whole_ui_renders_with_the_default_motion(hs):
    s = hs.state
    assert s.snap.motion.frames == F and s.snap.labels == ("generate motion (seed 1, 40 frames)",)
    rgb = hs.read_rgb()
    assert rgb.shape == (SIZE[1], SIZE[0], 3)
    assert colour_near(rgb, hs.joint_xy("pelvis"), Palette().handle_normal, radius=2)  # a handle on the pelvis
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 500  # panels, text, shading: not a flat clear colour
    assert hs.studio.viewport.px[0] > SIZE[0] // 2


def test_hovering_a_handle_highlights_it(hs):
    xy = hs.joint_xy("right_wrist")
    hs.hover(*xy)
    assert hs.state.hovered == 21
    assert colour_near(hs.read_rgb(), xy, Palette().handle_hovered, radius=3)
    hs.hover(xy[0] + 200, xy[1] + 200)
    assert hs.state.hovered is None


def test_dragging_a_handle_moves_the_joint_on_a_camera_facing_plane_and_commits(hs):
    hs.state.set_frame(12)
    hs.frame()
    cam, before = hs.state.camera, hs.state.pose[21].copy()
    x0, y0 = hs.joint_xy("right_wrist")
    drag_joint(hs, "right_wrist", (20, -15), steps=6)  # within the arm's reach: a far target is projected
    hs.settle()
    c = constraint(hs, "drag:right_wrist@12")
    assert c is not None and hs.state.selected == 21
    to = np.asarray(c.get("to"))
    size = hs.studio.viewport.px
    u, v, depth = cam.project(to, size)
    ox, oy = hs.studio.viewport.origin
    assert abs(ox + u - (x0 + 20)) < 1.0 and abs(oy + v - (y0 - 15)) < 1.0  # the target follows the cursor
    assert abs(depth - cam.project(before, size)[2]) < 1e-6  # at the joint's depth: a camera-facing plane
    assert hs.state.snap.labels[-1] == "drag right_wrist @ 12" and not hs.state.snap.busy
    # the run status shows what the committed entry reached, not the prior's last step
    assert hs.state.result.objective_cm == hs.state.session.history.current.info["objective_cm"]
    assert hs.state.ghost is not None and np.allclose(hs.state.ghost[12, 21], before, atol=1e-6)


def test_ctrl_z_undoes_and_ctrl_shift_z_redoes(hs):
    drag_joint(hs, "left_wrist", (30, -30), steps=3)
    hs.settle()
    assert hs.state.snap.index == 1
    hs.play(ev.chord(K.left_ctrl, K.z))
    hs.settle()
    assert hs.state.snap.index == 0 and hs.state.snap.constraints == ()
    hs.play(ev.chord(K.left_ctrl, K.left_shift, K.z))
    hs.settle()
    assert hs.state.snap.index == 1 and constraint(hs, "drag:left_wrist@0") is not None


def test_the_path_tool_draws_a_root_path_over_the_selected_range(hs):
    hs.play(ev.chord(K._2))
    assert hs.state.tool == "path"
    hs.state.range = (5, 30)
    root = hs.state.joints[0, 0, [0, 2]]
    stroke = root + np.array([[0.0, 0.0], [0.3, 0.5], [0.8, 1.0], [1.5, 1.2]])
    hs.play(ground_stroke(hs, stroke))
    hs.settle()
    c = constraint(hs, "path")
    assert c is not None and list(c.get("frames")) == list(range(5, 31))
    pts = np.asarray(c.get("points"))
    assert np.allclose(pts[0], stroke[0], atol=0.05) and np.allclose(pts[-1], stroke[-1], atol=0.05)
    assert hs.state.draft_path is None


def test_the_obstacle_tool_places_and_sizes_a_cylinder(hs):
    root = hs.state.joints[F // 2, 0, [0, 2]]
    place_obstacle(hs, (float(root[0]) + 0.6, float(root[1])), 0.4)
    hs.settle()
    c = constraint(hs, "obstacle:1")
    assert c is not None
    assert np.allclose(c.get("center"), (root[0] + 0.6, root[1]), atol=0.03) and abs(c.get("radius") - 0.4) < 0.03


def test_orbit_pan_zoom_and_frame(hs):
    cx, cy = hs.viewport_centre()
    empty = (cx + 260, cy - 150)  # sky, away from the character
    cam = hs.state.camera
    hs.play(ev.drag(empty, (empty[0] + 80, empty[1])))
    assert hs.state.camera.yaw != cam.yaw and hs.state.selected is None
    cam = hs.state.camera
    shift = [[ev.Key(K.left_shift, True)]], [[ev.Key(K.left_shift, False)]]
    hs.play(shift[0] + ev.drag(empty, (empty[0], empty[1] + 50)) + shift[1])
    assert hs.state.camera.target != cam.target and hs.state.camera.yaw == cam.yaw
    d = hs.state.camera.distance
    hs.play([[ev.MouseMove(*empty)], [ev.Scroll(0, 2)]])
    assert hs.state.camera.distance < d
    hs.play(ev.chord(K.f))
    pelvis = hs.state.pose[0]
    assert np.linalg.norm(np.asarray(hs.state.camera.target)[[0, 2]] - pelvis[[0, 2]]) < 0.3


def test_space_plays_and_the_timeline_scrubs(hs):
    hs.play(ev.chord(K.space))
    assert hs.state.playing
    start = hs.state.playhead
    hs.frame(dt=0.25)
    assert hs.state.playhead == pytest.approx(start + 0.25 * 20, abs=0.2)
    hs.play(ev.chord(K.space))
    assert not hs.state.playing
    # the strip spans the Timeline window's width: click at its right end
    win = imgui_window_rect(hs, "Timeline")
    hs.play(ev.click(win[0] + win[2] - 40, win[1] + win[3] - 20))
    assert hs.state.frame > F * 0.8


def test_shift_drag_on_the_timeline_selects_a_range_and_right_click_clears_it(hs):
    win = imgui_window_rect(hs, "Timeline")
    y = win[1] + win[3] - 20
    a, b = win[0] + 0.3 * win[2], win[0] + 0.7 * win[2]
    shift = [[ev.Key(K.left_shift, True)]]
    hs.play(shift + ev.drag((a, y), (b, y), steps=5) + [[ev.Key(K.left_shift, False)]])
    assert hs.state.range is not None
    first, last = hs.state.range
    assert 0 < first < last < F - 1 and last - first > F * 0.25  # from where the drag began to where it ended
    hs.play(ev.click((a + b) / 2, y, button=ev.RIGHT))
    assert hs.state.range is None


def imgui_window_rect(hs: HeadlessStudio, name: str) -> tuple[float, float, float, float]:
    imgui.set_current_context(hs.studio.imgui_ctx)
    w = imgui.internal.find_window_by_name(name)
    return w.pos.x, w.pos.y, w.size.x, w.size.y


def test_pin_toggles_with_p(hs):
    hs.state.selected = 20
    hs.play(ev.chord(K.p))
    hs.settle()
    assert constraint(hs, "pin:left_wrist@0-0") is not None
    hs.play(ev.chord(K.p))
    hs.settle()
    assert constraint(hs, "pin:left_wrist@0-0") is None


def test_console_code_runs_in_the_session_namespace(hs):
    console = hs.studio.console
    console.submit("cid = s.drag('left_wrist', 3, (0.3, 1.2, 0.25))")
    console.submit("cid")
    assert console.wait_idle()
    hs.settle()
    assert constraint(hs, "drag:left_wrist@3") is not None
    assert console.lines[-1].text == "'drag:left_wrist@3'"
    console.submit("1/0")
    console.wait_idle()
    assert "ZeroDivisionError" in console.lines[-1].text


def test_errors_are_messages_not_crashes(hs, monkeypatch):
    hs.state.act("drag", hs.state.session.drag, "no_such_joint", 0, (0, 1, 0))
    assert any("unknown joint" in m for m in hs.state.messages.errors)
    from app.panels import optimizer

    monkeypatch.setattr(optimizer, "status", lambda state: 1 / 0)
    hs.play([], then=2)  # the broken panel is reported; every other panel and the frame carry on
    assert any("The Optimizer panel hit a bug in the editor (ZeroDivisionError)" in m for m in hs.state.messages.errors)
    n = len(hs.state.messages.items)
    hs.state.messages.dismiss(0)
    assert len(hs.state.messages.items) == n - 1


def check_exported_view(hs: HeadlessStudio, path) -> None:
    """The PNG at `path` is the 3D view at EXPORT_SIZE: the body's colour on the spine, chest and neck
    (where the current camera projects them), the sky's gradient in the top corners, no handles."""
    from PIL import Image

    from app.exports import EXPORT_SIZE

    rgb = np.asarray(Image.open(path).convert("RGB"))
    assert rgb.shape == (EXPORT_SIZE[1], EXPORT_SIZE[0], 3)
    palette = Palette()
    for joint in (3, 6, 12):  # spine, chest, neck: lit body, not a handle (exports hide them)
        u, v, _ = hs.state.camera.project(hs.state.pose[joint], EXPORT_SIZE)
        assert colour_near(rgb, (u, v), palette.body, radius=2), joint
        assert not colour_near(rgb, (u, v), palette.handle_normal, radius=0, tol=10), joint
    zenith, horizon = (np.array(c[:3]) * 255 for c in (palette.sky_zenith, palette.sky_horizon))
    for corner in (rgb[:40, :40], rgb[:40, -40:]):
        mean = corner.reshape(-1, 3).mean(axis=0)
        assert (np.minimum(zenith, horizon) - 2 <= mean).all() and (mean <= np.maximum(zenith, horizon) + 2).all(), mean
        assert np.abs(mean - np.array(palette.body[:3]) * 255).max() > 60  # the character stands out


def test_file_commands_export_and_import(hs, tmp_path):
    files.perform(hs.studio, "export_bvh", tmp_path / "out.bvh")
    files.perform(hs.studio, "export_png", tmp_path / "view")
    files.perform(hs.studio, "save", tmp_path / "proj")
    hs.state.session.wait()
    assert (tmp_path / "out.bvh").stat().st_size > 1000
    check_exported_view(hs, tmp_path / "view.png")
    assert (tmp_path / "proj.dno").exists() and hs.studio.recent.items[0].endswith("proj.dno")
    files.perform(hs.studio, "open", tmp_path / "out.bvh")
    hs.settle()
    assert hs.state.snap.labels[-1] == "import out.bvh"


def test_the_gizmo_moves_the_selected_joint_along_one_axis(hs):
    hs.state.selected = 21
    hs.play([], then=2)
    before = hs.state.pose[21].copy()
    o, x = np.array(hs.world_xy(before)), np.array(hs.world_xy(before + np.array([0.3, 0.0, 0.0])))
    along = (x - o) / np.linalg.norm(x - o)
    start = o + 25 * along  # on the gizmo's X arrow (its length is a share of the view)
    hs.hover(*start)
    hs.play(ev.drag(tuple(start), tuple(start + 40 * along), steps=4))
    hs.settle()
    to = np.asarray(constraint(hs, "drag:right_wrist@0").get("to"))
    assert to[0] > before[0] + 0.05 and np.allclose(to[1:], before[1:], atol=1e-5)  # x moved, y and z did not


def test_mp4_export_runs_a_few_frames_per_ui_frame(hs, tmp_path):
    hs.state.range = (0, 9)
    files.perform(hs.studio, "export_mp4", tmp_path / "clip")
    assert hs.studio.video is not None  # the export is under way, the UI keeps running
    for _ in range(20):
        if hs.studio.video is None:
            break
        hs.frame()
    assert hs.studio.video is None and (tmp_path / "clip.mp4").stat().st_size > 1000


def test_a_task_for_three_seeds_is_one_history_entry_whose_alternatives_the_history_panel_offers(hs):
    from app.panels import tasks

    f = tasks.form(hs.state)
    f.count, f.seed, f.frames = 3, 5, F
    tasks._run(hs.state, f, "generate", lambda seed, n: hs.state.session.generate(seed, F, count=n))
    hs.settle()
    hs.play([], then=2)
    snap = hs.state.snap
    assert len(snap.labels) == 2 and snap.index == 1 and snap.chosen == 2
    assert snap.alternatives == tuple(f"generate motion (seed {k}, {F} frames) ({k - 4} of 3)" for k in (5, 6, 7))
    x0, y0, x1, y1 = hs.state.rects["history alternative 0"]  # under the entry in the History panel
    hs.play(ev.click(x0 + 8, (y0 + y1) / 2))
    hs.settle()
    assert hs.state.snap.chosen == 0 and hs.state.snap.labels[-1].startswith("generate motion (seed 5")
    assert len(hs.state.snap.labels) == 2


def test_the_refine_button_commits_the_priors_motion_with_offsets_back_onto_the_motion(studio_of):
    hs = studio_of((1100, 1000), F)  # tall enough that the Tasks panel shows its last button
    imgui.set_current_context(hs.studio.imgui_ctx)
    imgui.set_window_focus("Tasks")
    hs.play([], then=2)
    before = hs.state.snap.motion.joints
    x0, y0, x1, y1 = hs.state.rects["tasks refine"]
    hs.play(ev.click((x0 + x1) / 2, (y0 + y1) / 2))
    hs.settle()
    hs.play([], then=2)
    snap, entry = hs.state.snap, hs.state.session.history.entries[-1]
    assert snap.labels[-1] == "refine" and len(snap.labels) == 2
    assert entry.settings.detail is not None and entry.info["warp_cm"] > 0  # the offsets, committed as detail
    assert snap.motion.joints.shape == before.shape and not np.allclose(snap.motion.joints, before)


def test_recovering_an_autosave_replaces_the_session(hs, tmp_path):
    drag_joint(hs, "left_wrist", (20, -20), steps=2)
    hs.settle()
    hs.state.session.save(tmp_path / "crashed.dno")
    hs.state.session.wait()
    old = hs.state.session
    hs.state.host.recover(tmp_path / "crashed.dno")
    hs.settle()
    assert hs.state.session is not old and hs.studio.console.namespace["s"] is hs.state.session
    assert hs.state.snap.labels[-1] == "drag left_wrist @ 0"
    hs.state.session.close()


def test_the_recovery_dialog_tells_autosaves_apart_and_discards_one_then_all(hs, tmp_path):
    from editing import find_recoverable
    from tests.test_session_crash import orphan

    drag_joint(hs, "left_wrist", (20, -20), steps=2)
    hs.settle()
    for name in ("a", "b"):  # two sessions' leftovers (no live process owns a saved project)
        hs.state.session.save(tmp_path / f"{name}.dno")
        hs.state.session.wait()
        orphan(tmp_path / f"{name}.dno")
    found = find_recoverable(tmp_path)
    assert len(found) == 2
    hs.state.host.recoverable = found
    hs.state.panels.pop("recovery_done", None)
    hs.settle()
    first, second = found
    x0, y0, x1, y1 = hs.state.rects[f"recovery discard {first.path.name}"]
    hs.play(ev.click((x0 + x1) / 2, (y0 + y1) / 2))
    hs.settle()
    assert not first.path.exists() and second.path.exists() and hs.state.host.recoverable == [second]
    x0, y0, x1, y1 = hs.state.rects["recovery discard all"]
    hs.play(ev.click((x0 + x1) / 2, (y0 + y1) / 2))
    hs.settle()
    assert not second.path.exists() and hs.state.host.recoverable == [] and hs.state.panels.get("recovery_done")
    assert hs.state.snap.labels[-1] == "drag left_wrist @ 0"  # the open session is untouched


def test_open_a_bvh_drag_draw_a_path_undo_both_play_and_export(hs, tmp_path):
    """The issue's acceptance path, through the UI's own code paths."""
    hs.state.session.export_bvh(tmp_path / "walk.bvh")
    hs.state.session.wait()
    files.perform(hs.studio, "open", tmp_path / "walk.bvh")
    hs.settle()
    opened = hs.state.snap.index
    hs.state.set_frame(10)
    drag_joint(hs, "right_wrist", (40, -40), steps=4)
    hs.settle()
    hs.play(ev.chord(K._2))
    root = hs.state.joints[0, 0, [0, 2]]
    hs.play(ground_stroke(hs, root + np.array([[0.0, 0.0], [0.4, 0.6], [1.0, 1.2]])))
    hs.settle()
    assert hs.state.snap.index == opened + 2 and {c.kind for c in hs.state.snap.constraints} == {"drag", "path"}
    for _ in range(2):
        hs.play(ev.chord(K.left_ctrl, K.z))
        hs.settle()
    assert hs.state.snap.index == opened and hs.state.snap.constraints == ()
    hs.play(ev.chord(K.space))
    hs.frame(dt=0.5)
    assert hs.state.playing and hs.state.frame > 10
    files.perform(hs.studio, "export_bvh", tmp_path / "result.bvh")
    hs.state.session.wait()
    assert (tmp_path / "result.bvh").read_text().startswith("HIERARCHY")


def test_a_high_dpi_framebuffer_keeps_picking_and_drawing_in_window_coordinates(gl, tiny_session):
    session = tiny_session()
    host = Host.ready(session, default=DefaultMotion(seed=1, frames=F, content=None))
    with HeadlessStudio(host, (900, 560), ctx=gl, scale=2.0) as hs:
        hs.settle()
        assert hs.read_rgb().shape == (1120, 1800, 3) and hs.studio.viewport.scale == (2.0, 2.0)
        x, y = hs.joint_xy("right_wrist")  # window coordinates
        hs.hover(x, y)
        assert hs.state.hovered == 21
        assert colour_near(hs.read_rgb(), (2 * x, 2 * y), Palette().handle_hovered, radius=5)
    session.close()


def test_the_constraints_panel_shows_weights_and_applies_them_through_the_session(hs):
    cid = hs.state.session.drag("left_wrist", 3, (0.3, 1.2, 0.25))
    hs.settle()
    hs.play([], then=2)  # the panel draws its weight column for the new constraint
    assert not any("hit a bug" in m for m in hs.state.messages.errors)
    hs.state.act("set weight", hs.state.session.set_weight, cid, 3.0)
    hs.settle()
    assert constraint(hs, cid).weight == 3.0
    hs.state.act("set weight", hs.state.session.set_weight, cid, 0.0)
    assert any("weight must be" in m for m in hs.state.messages.errors)
