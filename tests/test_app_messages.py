"""Messages, the loss plot's axis, where file dialogs start and the handle tooltip (app.messages,
app.panels.optimizer.loss_limits, app.panels.files, app.panels.viewport)."""

from __future__ import annotations

import numpy as np
import pytest

from app import events as ev
from app import messages
from app.messages import Messages, readable
from app.panels import files
from app.panels.optimizer import LOSS_FLOOR, loss_limits
from app.recent import Prefs
from editing import EditError


def overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def test_errors_read_as_sentences_without_python_names():
    refused = readable("drag", EditError("unknown joint 'wrist'; use one of: pelvis, left_hip"))
    assert refused == "Could not move the joint: unknown joint 'wrist'; use one of: pelvis, left_hip."
    bug = readable("set weight", TypeError("set_weight() missing 1 required positional argument: 'weight'"))
    assert bug.startswith("Could not change the weight because of a bug") and bug.endswith(".")
    assert "argument" not in bug and "set_weight" not in bug and "()" not in bug
    session = messages.readable_session_error("internal error in drag right_wrist @ 3: KeyError: 'frame'")
    assert session.startswith("Something went wrong in drag right_wrist @ 3; the log has the details")


def test_messages_go_away_by_themselves_unless_the_mouse_holds_them():
    m = Messages()
    m.error("could not save")
    m.info("wrote out.bvh")
    t = m.items[0].at
    m.expire(t + Messages.SECONDS["info"] + 0.1)
    assert m.errors == ["Could not save."] and len(m.items) == 1
    m.expire(t + 60.0, hold=True)
    assert len(m.items) == 1  # held while hovered ...
    m.expire(t + 60.0 + Messages.SECONDS["error"] + 0.1)
    assert m.items == []  # ... and gone afterwards
    for i in range(10):
        m.error(f"error {i}")
    assert len(m.items) == Messages.LIMIT


def test_the_loss_axis_stays_within_the_datas_finite_range():
    lo, hi = loss_limits(np.array([5.0, 1.0, 1e-306, 0.0, np.inf, np.nan]), np.array([1e-153, 2.0]))
    assert hi == pytest.approx(5.0 * 1.3) and lo >= 5.0 * 1e-6 / 1.3 and lo >= LOSS_FLOOR / 1.3
    assert loss_limits(np.array([np.nan, 0.0])) == (LOSS_FLOOR, 1.0)
    lo, hi = loss_limits(np.array([2.0, 2.0]))
    assert lo < 2.0 < hi and hi / lo < 20


@pytest.fixture
def hs(studio_of):
    return studio_of((1280, 720))


def test_an_error_toast_stays_clear_of_the_run_status_and_goes_away(hs, monkeypatch):
    hs.state.act("drag", hs.state.session.drag, "no_such_joint", 0, (0, 1, 0))
    hs.play([], then=2)
    rects = hs.state.rects
    toast = rects["messages"]
    assert overlap(toast, rects["viewport image"]) and not overlap(toast, rects["panel Optimizer"])
    if "viewport status" in rects:
        assert not overlap(toast, rects["viewport status"])
    assert hs.state.messages.errors[0].startswith("Could not move the joint: unknown joint 'no_such_joint'")
    x0, y0, x1, y1 = rects["message 0 close"]
    hs.play(ev.click((x0 + x1) / 2, (y0 + y1) / 2))
    assert hs.state.messages.items == []
    hs.state.act("drag", hs.state.session.drag, "no_such_joint", 0, (0, 1, 0))
    later = messages.time.monotonic() + Messages.SECONDS["error"] + 1
    monkeypatch.setattr(messages.time, "monotonic", lambda: later)
    hs.play(ev.click(5, 700) + [[]])  # the mouse away from the toast
    assert hs.state.messages.items == []


def test_file_dialogs_start_at_home_then_in_the_last_folder_used(hs, tmp_path, project_paths):
    files.request(hs.state, "export_bvh")
    assert hs.state.panels.pop("file_dialog").directory == Prefs().folder()
    assert Prefs().folder() == type(tmp_path).home()  # nothing remembered yet: home
    (tmp_path / "takes").mkdir()
    files.perform(hs.studio, "export_bvh", tmp_path / "takes" / "walk.bvh")
    hs.state.session.wait()
    files.request(hs.state, "open")
    assert hs.state.panels.pop("file_dialog").directory == tmp_path / "takes"
    assert Prefs().folder() == tmp_path / "takes"  # persisted for the next run


def test_hovering_a_handle_names_the_joint(hs):
    xy = hs.joint_xy("left_wrist")
    hs.hover(*xy)
    assert hs.state.hovered == 20 and hs.studio.viewport.tooltip == "left_wrist"
    hs.hover(xy[0] + 300, xy[1] + 200)
    assert hs.studio.viewport.tooltip is None


def test_status_lines_count_steps_in_english():
    from app.panels.common import steps_text

    assert [steps_text(n) for n in (0, 1, 2, 40)] == ["0 steps", "1 step", "2 steps", "40 steps"]
