"""UI frame time of the whole editor while a DNO run streams, headless:
`python -m bench.app [--prior P] [--size 1280x720] [--frames 240] [--json OUT]`.

The editor (every panel, the viewport with the full scene: handles, ghost, onion skins, motion
paths, root trajectory, a root-path constraint, an obstacle, a drag target, the live loss plot)
runs on an offscreen EGL framebuffer through `Studio.frame`, the code the window runs. A frame is
timed from the first event to a glFinish, so it includes what the software rasteriser spends.

Frames are paced at 60 Hz as the window's vsync paces them (the time left over is slept, which
is when the DNO worker gets the CPU it shares with the UI); a frame's time is the work alone.

Scenarios, each while the session's worker streams a DNO run into the viewport:
  drag   - the mouse drags a wrist around a circle, a new target every frame (coalesced into one
           run): the interaction the editor exists for. Headline median_ms / p95_ms.
  orbit  - the drag is held still and the camera orbits every frame, so the 3D view is redrawn
           every frame as well: the worst case.
  follow - drags as a person makes them (press on a wrist, move for 0.4 s at 60 Hz, release) at
           several frames, directions and lengths: `lag_cm` {median, p95}, the shown wrist against
           the newest target the UI sent, every frame from 0.1 s after the press to the release;
           `after_release_s` {median, max} until the edit committed; and how local the committed
           edit is (dno.evaluation.locality: objective_cm, content_p95_cm, pose_cm, planted_foot_cm);
           on the default motion, and with --open FILE also on that BVH (`follow_opened`).
  unreachable - a console drag 2 m away: `s_to_settle`, `projected`, the note the entry carries.
  tasks  - the Tasks panel's in-between and blend on the default motion (bench.app_tasks): `median_s`
           to the commit and `keys_cm` on the motion then shown, for `inbetween` and `blend`.
`redrawn_*` are the same figures over only the frames that changed the picture (a frame where
nothing changed draws nothing); `steps_streamed` counts the optimisation steps the UI showed.
Frame times are inflated while other jobs use the cores: `load_before` / `load_after` record them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from app import events as ev
from app.demo import draw_curve, go_to_frame, place_obstacle
from app.headless import HeadlessStudio
from app.host import DEFAULT_MOTION, Host
from bench import app_tasks
from dno.evaluation import locality
from dno.motion.skeleton import CM_PER_M
from editing import constraints as cons
from editing import drags
from render import sync


def _load() -> dict:
    try:
        up = subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        up = ""
    return {"uptime": up, "loadavg": list(os.getloadavg()), "cpus": os.cpu_count()}


def _stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"median_ms": round(float(np.median(a)), 2), "p95_ms": round(float(np.percentile(a, 95)), 2),
            "mean_ms": round(float(a.mean()), 2), "fps_median": round(1000.0 / float(np.median(a)), 1)}


PERIOD_S = 1 / 60
SCENARIOS = ("follow", "unreachable", "tasks", "drag", "orbit")


def _frame(hs: HeadlessStudio, events: list) -> float:
    """One UI frame (finished on the GPU), then sleep out the 60 Hz period; returns the work in ms."""
    t0 = time.perf_counter()
    hs.frame(events, dt=PERIOD_S)
    with hs.ctx:
        sync.finish()  # as the window's swap_buffers does, the wait releases the GIL for the worker
    spent = time.perf_counter() - t0
    time.sleep(max(0.0, PERIOD_S - spent))
    return spent * 1e3


def full_scene(hs: HeadlessStudio, timeout: float) -> None:
    """A root path, an obstacle, onion skins and motion paths: the busy case of the viewport."""
    s = hs.state
    draw_curve(hs)
    hs.settle(timeout)
    mid = s.joints[s.frames // 2, 0, [0, 2]]
    place_obstacle(hs, (float(mid[0]) + 0.6, float(mid[1]) + 0.2), 0.3)
    hs.settle(timeout)
    s.view.onion, s.view.motion_paths, s.view.ghost = True, True, True
    go_to_frame(hs, s.frames // 3)


def measure(hs: HeadlessStudio, scenario: str, frames: int, warmup: int) -> dict:
    """Press on the wrist and start the run, then time frames while it streams."""
    s = hs.state
    s.selected = None
    x0, y0 = hs.joint_xy("right_wrist")
    hs.hover(x0, y0)
    hs.frame([ev.MouseButton(ev.LEFT, True)])
    hs.frame([ev.MouseMove(x0, y0 - 40)])
    ms, drawn, steps = [], [], set()
    for i in range(warmup + frames):
        t = i / 40.0
        if scenario == "drag":
            events = [ev.MouseMove(x0 + 40 * math.sin(t), y0 - 80 + 40 * math.cos(t))]
        else:
            s.camera = s.camera.orbit(0.01, 0.0)
            events = []
        dt = _frame(hs, events)
        if i >= warmup:
            ms.append(dt)
            if hs.studio.drawn:
                drawn.append(dt)
            if s.snap is not None and s.snap.busy:
                steps.add((s.snap.job, s.snap.step))
    busy = bool(s.snap is not None and s.snap.busy)
    hs.frame([ev.MouseButton(ev.LEFT, False)])
    redrawn = {f"redrawn_{k}": v for k, v in _stats(drawn).items()} if drawn else {}
    return {**_stats(ms), "frames": len(ms), "redrawn_frames": len(drawn), **redrawn,
            "steps_streamed": len(steps), "busy_at_end": busy}


FOLLOW_MOVES = ((30, -45), (-25, -20), (40, 5), (-15, 35), (20, -70), (-45, -30))  # window pixels: 15-40 cm
LAG_FROM_S = 0.1  # lag is measured on every frame from this long after the press to the release


class Sent:
    """Records the targets the UI sends through `Session.drag` (the cursor's target on the camera plane)."""

    def __init__(self, session):
        self.session, self.drag, self.targets = session, session.drag, []
        session.drag = self

    def __call__(self, joint, frame, to, hold=None):
        self.targets.append((joint, frame, tuple(to), hold))
        return self.drag(joint, frame, to, hold)

    def close(self) -> None:
        del self.session.drag  # the class's method again


def _person_drag(hs: HeadlessStudio, sent: Sent, frame: int, joint: str, dx: float, dy: float) -> dict:
    """Press on `joint`, move for 0.4 s at 60 Hz, release; the dragged joint's distance from the newest
    sent target on every frame from LAG_FROM_S after the press (`lag`; `lag_reach`: from that target
    moved onto the arm's reach, where the joint can go), and the times."""
    s = hs.state
    j = s.session.rig.index(joint)
    start = np.array(s.session.motion.joints)
    x, y = hs.joint_xy(joint)
    hs.hover(x, y)
    sent.targets.clear()
    _frame(hs, [ev.MouseButton(ev.LEFT, True)])
    t_press, lag, lag_reach = time.perf_counter(), [], []
    for i in range(1, 25):  # 0.4 s of mouse movement
        _frame(hs, [ev.MouseMove(x + dx * i / 24, y + dy * i / 24)])
        if time.perf_counter() - t_press >= LAG_FROM_S and sent.targets and s.joints is not None:
            shown, to = s.joints[frame, j], sent.targets[-1][2]
            reachable = drags.within_reach(cons.drag(j, frame, to), start)[0].get("to")
            lag.append(float(np.linalg.norm(shown - np.asarray(to)) * CM_PER_M))
            lag_reach.append(float(np.linalg.norm(shown - np.asarray(reachable)) * CM_PER_M))
    _frame(hs, [ev.MouseButton(ev.LEFT, False)])
    return {"t_press": t_press, "t_release": time.perf_counter(), "lag": lag, "lag_reach": lag_reach}


def follow(hs: HeadlessStudio, timeout: float) -> dict:
    """Person-paced wrist drags through the UI: how far the shown wrist is from the cursor's target while
    dragging, the time each takes to converge after the release, and how local the result is."""
    s, rows, lags, reach_lags, sent = hs.state, [], [], [], Sent(hs.state.session)
    try:
        for k, (dx, dy) in enumerate(FOLLOW_MOVES):
            frame = min(s.frames - 1, 20 + 13 * k)
            go_to_frame(hs, frame)
            joint = "right_wrist" if k % 2 == 0 else "left_wrist"
            before = np.array(s.session.motion.joints)
            drag = _person_drag(hs, sent, frame, joint, dx, dy)
            end = drag["t_release"] + timeout
            while time.perf_counter() < end and (s.snap is None or s.snap.busy or s.session.busy):
                _frame(hs, [])
            done = time.perf_counter()
            hs.settle(timeout)
            rows.append(_drag_row(s.session, joint, frame, before, drag, done))
            lags += drag["lag"]
            reach_lags += drag["lag_reach"]
            s.session.undo()
            hs.settle(timeout)
    finally:
        sent.close()
    after = np.array([r["after_release_s"] for r in rows])
    return {"lag_cm": _spread(lags), "lag_reach_cm": _spread(reach_lags),
            "after_release_s": {"median": round(float(np.median(after)), 3), "max": round(float(after.max()), 3)},
            **locality.summarise([r["figures"] for r in rows]), "drags": rows}


def _spread(cm: list[float]) -> dict:
    a = np.asarray(cm) if cm else np.full(1, np.nan)
    return {"median": round(float(np.median(a)), 2), "p95": round(float(np.percentile(a, 95)), 2), "frames": len(cm)}


def _drag_row(session, joint: str, frame: int, before: np.ndarray, drag: dict, done: float) -> dict:
    entry = session.history.current
    (c,) = [c for c in entry.constraints if c.kind == "drag"] or [None]
    j = session.rig.index(joint)
    target = np.asarray(c.get("to")) if c is not None else before[frame, j]
    figures = locality.drag_figures(before, session.motion.joints, j, frame, frame, target)
    return {"frame": frame, "joint": joint, "dragged_cm": round(float(np.linalg.norm(target - before[frame, j])
                                                                      * CM_PER_M), 2),
            "after_release_s": round(done - drag["t_release"], 3), "from_press_s": round(done - drag["t_press"], 3),
            "lag_cm_median": round(float(np.median(drag["lag"])), 2) if drag["lag"] else None,
            "run_objective_cm": entry.info.get("objective_cm"), "steps": entry.info.get("steps"),
            "reason": entry.info.get("reason"), "note": entry.info.get("note"), "figures": figures}


UNREACHABLE_M = 2.0  # a console drag this far from the wrist, sideways and back


def unreachable(hs: HeadlessStudio, timeout: float) -> dict:
    """A drag (as the console makes it) to a point UNREACHABLE_M away: the seconds until it settles,
    whether the target was projected onto the arm's reach, and where the wrist ended."""
    s = hs.state
    frame = s.frames // 2
    j = s.session.rig.index("right_wrist")
    wrist = np.array(s.session.motion.joints[frame, j])
    target = wrist + UNREACHABLE_M * np.array([-0.6, 0.0, -0.8])
    t0 = time.perf_counter()
    s.session.drag("right_wrist", frame, tuple(float(v) for v in target))
    end = t0 + timeout
    while time.perf_counter() < end and s.session.busy:
        _frame(hs, [])
    settled = time.perf_counter() - t0
    hs.settle(timeout)
    entry = s.session.history.current
    ended = np.array(s.session.motion.joints[frame, j])
    out = {"s_to_settle": round(settled, 3), "projected": bool(entry.info.get("projected", False)),
           "note": entry.info.get("note"), "reason": entry.info.get("reason"),
           "objective_cm": entry.info.get("objective_cm"),
           "wrist_to_target_cm": round(float(np.linalg.norm(ended - target) * CM_PER_M), 2),
           "wrist_moved_cm": round(float(np.linalg.norm(ended - wrist) * CM_PER_M), 2)}
    s.session.undo()
    hs.settle(timeout)
    return out


def run(prior: Path | None, size: tuple[int, int], frames: int, warmup: int, timeout: float,
        opened: Path | None = None, scenarios: tuple[str, ...] = SCENARIOS) -> dict:
    load_before = _load()
    host = Host.for_prior(prior, autosave=False, find_recoverable=False)
    host.start()
    out: dict = {}
    try:
        with HeadlessStudio(host, size) as hs:
            hs.settle(timeout)
            if "follow" in scenarios:
                out["follow"] = follow(hs, timeout)
            if "unreachable" in scenarios:
                out["unreachable"] = unreachable(hs, timeout)
            if "tasks" in scenarios:
                out |= app_tasks.tasks(hs, _frame, timeout)
            if opened is not None and "follow" in scenarios:  # the same drags on an opened BVH (detail offsets)
                hs.state.session.import_motion(opened, frames=120)
                hs.settle(timeout)
                out["follow_opened"] = {"file": opened.name, **follow(hs, timeout)}
                hs.state.session.undo()
                hs.settle(timeout)
            full_scene(hs, timeout)
            # A long run, so the measurement sees steps streaming the whole time.
            hs.state.act("configure", hs.state.session.configure, max_steps=400, tol_cm=0.0)
            for scenario in [x for x in ("drag", "orbit") if x in scenarios]:
                out[scenario] = measure(hs, scenario, frames, warmup)
                hs.state.session.cancel()
                hs.settle(timeout)
            renderer = str(hs.ctx.info.get("GL_RENDERER", "?"))
    finally:
        host.close()
    drag = out.get("drag", {})
    return {"median_ms": drag.get("median_ms"), "p95_ms": drag.get("p95_ms"), **out,
            "size": list(size), "renderer": renderer, "python": platform.python_version(),
            "default_motion": f"{DEFAULT_MOTION.content} seed {DEFAULT_MOTION.seed}, {DEFAULT_MOTION.frames} frames",
            "load_before": load_before, "load_after": _load()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="UI frame time of the editor while DNO streams (headless)")
    p.add_argument("--prior", type=Path, default=None, help="default: assets/prior.pt (or the training checkpoint)")
    p.add_argument("--size", default="1280x720")
    p.add_argument("--frames", type=int, default=240)
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--timeout", type=float, default=600.0)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--open", type=Path, default=None, help="a BVH to run the follow drags on too (first 120 frames)")
    p.add_argument("--scenarios", default=",".join(SCENARIOS), help="a comma-separated subset of these")
    args = p.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    result = run(args.prior, (w, h), args.frames, args.warmup, args.timeout, args.open,
                 tuple(args.scenarios.split(",")))
    text = json.dumps(result, indent=2)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
