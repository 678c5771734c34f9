"""Scripted interactions through synthetic input (the same events a user's mouse makes), shared by
the README screenshots, the benchmark and the tests.

Each function drives a HeadlessStudio (or anything with .frame / .play / .joint_xy / .world_xy)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from app import events as ev
from app.headless import HeadlessStudio
from app.host import Host
from render import save_png


def root_xz(joints: np.ndarray) -> np.ndarray:
    """The root's ground position (F, 2) of joints (F, J, 3): joint 0, as a rig's parents come first."""
    return joints[:, 0, [0, 2]]


def go_to_frame(hs: HeadlessStudio, frame: int, look: bool = True) -> None:
    """Stop playback at `frame` and (look) aim the camera at the pose there, as the F key does."""
    from app.viewport_controller import frame_character

    hs.state.playing = False
    hs.state.set_frame(frame)
    if look:
        frame_character(hs.state)
        hs.state.camera = hs.state.camera.zoom(1.5)
    hs.frame()


def drag_joint(hs: HeadlessStudio, joint: str, delta: tuple[float, float], steps: int = 8,
               release: bool = True, frames_per_step: int = 1) -> None:
    """Press on a joint's handle, move by `delta` window pixels in `steps`, release."""
    x, y = hs.joint_xy(joint)
    hs.hover(x, y)
    hs.frame([ev.MouseButton(ev.LEFT, True)])
    for i in range(1, steps + 1):
        t = i / steps
        hs.frame([ev.MouseMove(x + t * delta[0], y + t * delta[1])])
        for _ in range(frames_per_step - 1):
            hs.frame()
    if release:
        hs.frame([ev.MouseButton(ev.LEFT, False)])


def ground_stroke(hs: HeadlessStudio, points: np.ndarray, steps_per_segment: int = 3) -> list[list[ev.Event]]:
    """Event frames of a left-button stroke through ground points (N, 2) of (x, z)."""
    xy = [hs.world_xy(np.array([p[0], 0.0, p[1]])) for p in points]
    frames: list[list[ev.Event]] = [[ev.MouseMove(*xy[0])], [ev.MouseButton(ev.LEFT, True)]]
    for a, b in zip(xy[:-1], xy[1:], strict=True):
        for i in range(1, steps_per_segment + 1):
            t = i / steps_per_segment
            frames.append([ev.MouseMove(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))])
    frames.append([ev.MouseButton(ev.LEFT, False)])
    return frames


def draw_curve(hs: HeadlessStudio, length_m: float = 2.5, bend: float = 0.8) -> None:
    """Draw a curved root path with the path tool, starting under the character."""
    root = root_xz(hs.state.joints)
    start = root[0]
    heading = root[-1] - start
    heading = heading / (np.linalg.norm(heading) + 1e-9) if np.linalg.norm(heading) > 0.2 else np.array([0.0, 1.0])
    side = np.array([heading[1], -heading[0]])
    t = np.linspace(0.0, 1.0, 12)
    pts = start + np.outer(t * length_m, heading) + np.outer(bend * np.sin(t * math.pi), side)
    hs.state.tool = "path"
    hs.play(ground_stroke(hs, pts))
    hs.state.tool = "drag"


def place_obstacle(hs: HeadlessStudio, centre: tuple[float, float], radius: float) -> None:
    """Click the ground at `centre` with the obstacle tool and drag out `radius`."""
    hs.state.tool = "obstacle"
    a = hs.world_xy(np.array([centre[0], 0.0, centre[1]]))
    b = hs.world_xy(np.array([centre[0] + radius, 0.0, centre[1]]))
    hs.play(ev.drag(a, b, steps=5))
    hs.state.tool = "drag"


def stream(hs: HeadlessStudio, steps: int, timeout: float = 60.0) -> None:
    """Run UI frames while the optimisation streams, until `steps` steps were seen or it ended."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        hs.frame()
        snap = hs.state.snap
        if snap is None or not snap.busy or len(hs.state.loss.steps) >= steps:
            return
        time.sleep(0.005)


DEMOS = ("none", "drag", "path", "obstacle")


def run_demo(hs: HeadlessStudio, demo: str, timeout: float = 600.0) -> None:
    """A scripted edit through synthetic input: "drag" the right wrist up at frame 40, draw a
    curved root "path", or put an "obstacle" on the walk; each waits for the result."""
    s = hs.state
    if demo == "drag":
        go_to_frame(hs, min(40, s.frames - 1))
        drag_joint(hs, "right_wrist", (70, -110))
        hs.settle(timeout)
    elif demo == "path":
        s.frame_motion(s.joints)
        go_to_frame(hs, s.frames // 2, look=False)
        root = root_xz(s.joints)
        draw_curve(hs, length_m=float(np.linalg.norm(root[-1] - root[0])))
        hs.settle(timeout)
        s.view.onion, s.view.onion_count, s.view.onion_step = True, 4, 12
    elif demo == "obstacle":
        s.frame_motion(s.joints)
        go_to_frame(hs, s.frames // 2, look=False)
        root = root_xz(s.joints)
        walk = root[-1] - root[0]
        side = np.array([walk[1], -walk[0]]) / (np.linalg.norm(walk) + 1e-9)
        mid = root[s.frames // 2] + 0.12 * side
        place_obstacle(hs, (float(mid[0]), float(mid[1])), 0.35)
        hs.settle(timeout)
        s.view.onion, s.view.onion_count, s.view.onion_step = True, 4, 12
        go_to_frame(hs, s.frames // 2 + 14, look=False)
    elif demo != "none":
        raise ValueError(f"unknown demo {demo!r}; choose one of {', '.join(DEMOS)}")


def screenshot(host: Host, out: Path, size: tuple[int, int] = (1600, 900), demo: str = "none",
               timeout: float = 600.0) -> Path:
    """Render the editor headless after an optional scripted demo (see run_demo) and save a PNG."""
    with HeadlessStudio(host, size) as hs:
        hs.settle(timeout)
        run_demo(hs, demo, timeout)
        hs.play([], then=3)
        return save_png(out, hs.read_rgb())
