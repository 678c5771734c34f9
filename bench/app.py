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
           several frames, directions and lengths; per drag: the seconds from the release until
           the edit has converged and committed, the distance dragged and the objective error;
           on the default motion, and with --open FILE also on that BVH (`follow_opened`).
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
from dno.motion.skeleton import CM_PER_M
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


def follow(hs: HeadlessStudio, timeout: float) -> dict:
    """Person-paced wrist drags through the UI; the time each takes to converge after the release."""
    s, rows = hs.state, []
    for k, (dx, dy) in enumerate(FOLLOW_MOVES):
        frame = min(s.frames - 1, 20 + 13 * k)
        go_to_frame(hs, frame)
        joint = "right_wrist" if k % 2 == 0 else "left_wrist"
        before = s.joints[frame].copy()
        x, y = hs.joint_xy(joint)
        hs.hover(x, y)
        _frame(hs, [ev.MouseButton(ev.LEFT, True)])
        t_press = time.perf_counter()
        for i in range(1, 25):  # 0.4 s of mouse movement
            _frame(hs, [ev.MouseMove(x + dx * i / 24, y + dy * i / 24)])
        _frame(hs, [ev.MouseButton(ev.LEFT, False)])
        t_release = time.perf_counter()
        end = t_release + timeout
        while time.perf_counter() < end and (s.snap is None or s.snap.busy or s.session.busy):
            _frame(hs, [])
        done = time.perf_counter()
        hs.settle(timeout)
        entry = s.session.history.current
        (c,) = [c for c in entry.constraints if c.kind == "drag"] or [None]
        j = s.session.rig.index(joint)
        moved = float(np.linalg.norm(np.asarray(c.get("to")) - before[j]) * CM_PER_M) if c is not None else float("nan")
        rows.append({"frame": frame, "joint": joint, "dragged_cm": round(moved, 2),
                     "after_release_s": round(done - t_release, 3), "from_press_s": round(done - t_press, 3),
                     "objective_cm": entry.info.get("objective_cm"), "steps": entry.info.get("steps")})
        s.session.undo()
        hs.settle(timeout)
    after = np.array([r["after_release_s"] for r in rows])
    obj = np.array([r["objective_cm"] if r["objective_cm"] is not None else np.nan for r in rows], float)
    return {"median_after_release_s": round(float(np.median(after)), 3),
            "max_after_release_s": round(float(after.max()), 3),
            "median_objective_cm": round(float(np.nanmedian(obj)), 3), "drags": rows}


def run(prior: Path | None, size: tuple[int, int], frames: int, warmup: int, timeout: float,
        opened: Path | None = None) -> dict:
    load_before = _load()
    host = Host.for_prior(prior, autosave=False, find_recoverable=False)
    host.start()
    out: dict = {}
    try:
        with HeadlessStudio(host, size) as hs:
            hs.settle(timeout)
            out["follow"] = follow(hs, timeout)
            if opened is not None:  # the same drags on an opened BVH (unlabelled, with detail offsets)
                hs.state.session.import_motion(opened, frames=120)
                hs.settle(timeout)
                out["follow_opened"] = {"file": opened.name, **follow(hs, timeout)}
                hs.state.session.undo()
                hs.settle(timeout)
            full_scene(hs, timeout)
            # A long run, so the measurement sees steps streaming the whole time.
            hs.state.act("configure", hs.state.session.configure, max_steps=400, tol_cm=0.0)
            for scenario in ("drag", "orbit"):
                out[scenario] = measure(hs, scenario, frames, warmup)
                hs.state.session.cancel()
                hs.settle(timeout)
            renderer = str(hs.ctx.info.get("GL_RENDERER", "?"))
    finally:
        host.close()
    return {"median_ms": out["drag"]["median_ms"], "p95_ms": out["drag"]["p95_ms"], **out,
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
    args = p.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    result = run(args.prior, (w, h), args.frames, args.warmup, args.timeout, args.open)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
