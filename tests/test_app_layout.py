"""The editor's layout at a laptop's 1280x720: every panel, toolbar button, constraint label and the
timeline's last number lie inside the window and inside their panel (the rectangles are recorded
while the UI draws, app.panels.common.record)."""

from __future__ import annotations

import pytest

from app import demo

SIZE = (1280, 720)
TOOLBAR = ("Drag", "Path", "Obstacle", "Ghost", "Onion skins", "Motion paths", "Gizmo", "Follow", "Frame", "Pin")
TIMELINE = ("|<", "<", "Play", ">", ">|", "Loop", "Speed", "counter", "Range", "Clear", "Hold over range",
            "last number")


def inside(rect, box, slack: float = 0.5) -> bool:
    return (rect[0] >= box[0] - slack and rect[1] >= box[1] - slack and rect[2] <= box[2] + slack
            and rect[3] <= box[3] + slack)


@pytest.fixture
def hs(studio_of):
    hs = studio_of(SIZE, 40)
    s = hs.state.session
    s.drag("right_wrist", 12, (0.3, 1.5, 0.3))  # constraints with long labels in the Document panel
    s.pin("left_ankle", (3, 30))
    hs.settle()
    hs.state.selected = 21  # Pin enabled
    hs.state.range = (3, 30)
    hs.play([], then=3)
    return hs


def test_every_panel_and_toolbar_button_fits_at_1280x720(hs):
    rects = hs.state.rects
    window = (0.0, 0.0, *SIZE)
    panels = {k: v for k, v in rects.items() if k.startswith("panel ")}
    assert {"panel Viewport", "panel Timeline", "panel Document", "panel Optimizer"} <= set(panels)
    for name, rect in panels.items():
        assert inside(rect, window), (name, rect)
    owners = {"toolbar": "panel Viewport", "timeline": "panel Timeline", "constraint": "panel Document"}
    for prefix, panel in owners.items():
        mine = {k: v for k, v in rects.items() if k.startswith(prefix + " ")}
        for name, rect in mine.items():
            assert inside(rect, panels[panel]) and inside(rect, window), (name, rect, panels[panel])
    assert {f"toolbar {b}" for b in TOOLBAR} <= set(rects)
    assert {f"timeline {b}" for b in TIMELINE} <= set(rects)
    assert len([k for k in rects if k.startswith("constraint ")]) == 2


def test_a_screenshot_at_1280x720_shows_the_character(hs, tmp_path):
    demo.go_to_frame(hs, 12)
    hs.play([], then=2)
    x, y = hs.joint_xy("right_wrist")
    vp = hs.state.rects["panel Viewport"]
    assert vp[0] < x < vp[2] and vp[1] < y < vp[3]
