"""A smoke run of the real window: open it, wait for the default motion, type into the console (every
plain shortcut key among the text: the document must not change), drag a joint with synthetic
events (through the glfw window's event path), wait for the edit to commit, save a screenshot of
the window's framebuffer and print a JSON summary.

    DISPLAY=:99 python -m app.smoke --prior PRIOR.pt --out shot.png [--open TAKE.bvh --export OUT.bvh]

With --open the window opens that file (a long take opens as a take); with --export, after the drag
commits, Ctrl+Z undoes it through the window's keys and the undone document is exported there (the
call the File menu makes), so the run shows a take opened, edited, undone and written back.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from imgui_bundle import imgui

from app import events as ev
from app.host import Host

TYPED = "print(22)  # f k p 1 2 3\n"  # what the smoke run types into the console


def document_state(state) -> dict:
    """What typing must not change: history, constraints, tool, playhead, playback, selection."""
    snap = state.snap
    return {"labels": list(snap.labels), "index": snap.index, "constraints": [c.id for c in snap.constraints],
            "tool": state.tool, "frame": state.frame, "playing": state.playing, "selected": state.selected}


class SmokeDriver:
    """Drives the window frame by frame: wait, type into the console, drag `joint` by `delta` pixels,
    wait, capture, quit."""

    def __init__(self, out: Path, joint: str = "right_wrist", delta: tuple[float, float] = (50, -60),
                 timeout: float = 240.0, export: Path | None = None) -> None:
        self.out, self.joint, self.delta, self.export = out, joint, delta, export
        self.deadline = time.monotonic() + timeout
        self.phase, self.plan, self.result = "load", [], {}
        self._capture = False

    def __call__(self, studio, n: int) -> list | None:
        state = studio.state
        if time.monotonic() > self.deadline:
            self.result["error"] = f"timed out in phase {self.phase}"
            return None
        idle = state.session is not None and not state.session.busy and state.snap is not None
        if self.phase == "load" and idle and state.snap.motion is not None and "console input" not in state.rects:
            imgui.set_window_focus("Console")  # its tab to the front (it shares a dock with History)
            return []
        if self.phase == "load" and idle and state.snap.motion is not None:
            self.before = document_state(state)
            self.plan = self._type(studio)
            self.phase = "type"
        if self.phase == "type":
            if self.plan:
                return self.plan.pop(0)
            if not idle or studio.console.running:
                return []
            self.result["typing"] = {"unchanged": document_state(state) == self.before, "after": document_state(state),
                                     "console": [line.text for line in studio.console.snapshot_lines()[-2:]]}
            self.plan, self.phase = self._drag(studio), "drag"
        if self.phase == "drag":
            if self.plan:
                return self.plan.pop(0)
            self.phase = "settle"
        if self.phase == "settle" and idle and state.snap.version == state.session.snapshot().version \
                and self.export is not None:
            self.result["edited"] = {"labels": list(state.snap.labels),
                                     "constraints": [c.id for c in state.snap.constraints]}
            self.phase, self.plan = "undo", ev.chord(imgui.Key.left_ctrl, imgui.Key.z) + [[], []]
        if self.phase == "undo" and self.plan:
            return self.plan.pop(0)
        if self.phase == "undo" and idle and state.snap.version == state.session.snapshot().version:
            state.session.export_bvh(self.export)
            state.session.wait()
            self.result["exported"] = str(self.export)
            self.phase = "settle"
            self.export = None
            return []
        if self.phase == "settle" and idle and state.snap.version == state.session.snapshot().version:
            self.phase, self._capture = "capture", True
            studio.canvas.invalidate()
            return []
        if self.phase == "done":
            return None
        return []

    def _type(self, studio) -> list[list]:
        x0, y0, x1, y1 = studio.state.rects["console input"]
        return ev.click((x0 + x1) / 2, (y0 + y1) / 2) + ev.type_text(TYPED) + [[], [], []]

    def _drag(self, studio) -> list[list]:
        state, vp = studio.state, studio.viewport
        u, v, _ = state.camera.project(state.pose[state.rig.index(self.joint)], vp.px)
        x, y = vp.origin[0] + u / vp.scale[0], vp.origin[1] + v / vp.scale[1]
        self.result["press"] = [x, y]
        return ev.drag((x, y), (x + self.delta[0], y + self.delta[1]), steps=8) + [[], []]

    def after(self, studio, screen) -> None:
        """Called after each drawn frame, before the buffers swap: the capture happens here."""
        if not self._capture:
            return
        from render import save_png

        w, h = screen.viewport[2], screen.viewport[3]
        rgb = np.frombuffer(screen.read(viewport=(0, 0, w, h), components=3, alignment=1), np.uint8)
        save_png(self.out, rgb.reshape(h, w, 3)[::-1])
        snap = studio.state.snap
        self.result.update(out=str(self.out), size=[w, h], labels=list(snap.labels), index=snap.index,
                           constraints=[c.id for c in snap.constraints])
        self._capture, self.phase = False, "done"


def main(argv: list[str] | None = None) -> int:
    from app.window import WindowUnavailable, run

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--prior", type=Path, default=None)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--size", type=int, nargs=2, default=(1280, 760))
    p.add_argument("--open", type=Path, default=None, help="a motion or take to open instead of the default motion")
    p.add_argument("--export", type=Path, default=None, help="after the drag: undo it (Ctrl+Z) and export here")
    args = p.parse_args(argv)
    host = Host.for_prior(args.prior, args.open, autosave=False, find_recoverable=False)
    host.start()
    driver = SmokeDriver(args.out, export=args.export)
    try:
        run(host, tuple(args.size), "DNO Studio (smoke)", driver=driver, ini_path=args.out.with_suffix(".ini"))
    except WindowUnavailable as e:
        print(json.dumps({"error": f"window unavailable: {e}"}))
        return 3
    print(json.dumps(driver.result))
    return 0 if "out" in driver.result else 1


if __name__ == "__main__":
    sys.exit(main())
