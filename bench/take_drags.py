"""The session side of bench.takes: each function opens a take through `editing.Session` (its public
API, as a script or the GUI drives it), edits, exports and returns figures (bench.takes documents
them). They run in fresh processes (bench.take_files.in_fresh_process): arguments are plain paths.

Two reads go behind the API, never inside a timed span: which windows the edits touched
(`Session._doc.windows`: which frames must stay bit-exact, and whether a drag fitted a new window), and
the 20 fps edited joints on the windows' blend ramps for the seam ratio (`_doc.motion`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from bench.take_files import peak_rss_mb
from dno.motion.skeleton import CM_PER_M, MM_PER_M
from dno.motion.take import read_take, take_view
from dno.optim.windows import core

FOLLOW_S = 0.2  # the third drag of a place: the other wrist this long after the first


def _session(path: Path, prior: Path | None):
    """(Session, prior_load_s, open_s): the prior loaded first (once per app start), then the take opened
    until the session is ready to edit (Session.open returned and nothing is queued)."""
    from dno.prior.prior import load_prior
    from editing import Session

    t0 = time.perf_counter()
    loaded = load_prior(prior)
    t1 = time.perf_counter()
    s = Session.open(path, loaded, autosave=False, as_take=True)
    s.wait()
    return s, t1 - t0, time.perf_counter() - t1


def timed_drag(s, joint: str, frame: int, to: np.ndarray, release: bool = True) -> float:
    """Mouse-down (grab), one drag to `to` and mouse-up (release), waited for until committed: seconds.
    Without `release` the mouse is held still: the run goes on until it ends by itself (its tolerance,
    its steps, or settle_s after the last target), which times the prior's own run, not the IK commit."""
    t0 = time.perf_counter()
    s.grab(joint, frame)
    s.drag(joint, frame, tuple(float(v) for v in to))
    if release:
        s.release(joint, frame)
    s.wait()
    return time.perf_counter() - t0


def timed_export(s, path: Path) -> float:
    """export_bvh (onto the source rig) until the file is written: seconds."""
    t0 = time.perf_counter()
    s.export_bvh(path)
    s.wait()
    return time.perf_counter() - t0


def outside_windows(s) -> np.ndarray:
    """Native frames no touched window's change reaches (sorted indices): those before a window's first
    20 fps frame's preceding native interval and from its stop on (the native rate interpolates between
    20 fps frames, so the ratio - 1 frames before a window's start move with its first weight)."""
    doc = s._doc
    touched = np.zeros(doc.native_frames, bool)
    for w in doc.windows.values():
        first = int(np.floor((w.start - 1) * doc.ratio)) + 1 if w.start > 0 else 0
        touched[first: int(np.ceil(w.stop * doc.ratio))] = True
    return np.flatnonzero(~touched)


def seam_ratio(s) -> float:
    """Mean joint jerk of the edited 20 fps motion on the touched windows' blend ramps over its mean jerk
    on the rest of those windows (1: the joins look like the motion around them)."""
    doc = s._doc
    joints = doc.motion.joints.astype(np.float64)
    jerk = np.zeros(len(joints))
    jerk[2:-1] = np.linalg.norm(np.diff(joints, 3, axis=0), axis=-1).mean(axis=1)  # third differences, centred
    ramps, inside = np.zeros(doc.frames, bool), np.zeros(doc.frames, bool)
    for w in doc.windows.values():
        a, b = core((w.start, w.stop), doc.frames, doc.ramp)
        inside[w.start:w.stop] = True
        ramps[w.start:a] = ramps[b:w.stop] = True
    rest = inside & ~ramps
    return float(jerk[ramps].mean() / max(jerk[rest].mean(), 1e-12)) if ramps.any() and rest.any() else 1.0


Asked = dict[tuple[int, int], np.ndarray]  # (joint index, native frame the user dragged at) → its last target (3,)


def _moved_constraints(s, asked: Asked) -> int:
    """How many of the drags asked for sit at another frame among the session's drag constraints (a take's
    drag is met on the prior's 20 fps grid and shown there, in the file's frames)."""
    held = {(int(c.get("joint")), int(c.get("frame"))) for c in s.snapshot().constraints if c.kind == "drag"}
    return len(set(asked) - held)


def _target(s, joint: str, frame: int, rng: np.random.Generator) -> np.ndarray:
    """The joint's place at `frame` moved 5-15 cm (more across than up)."""
    offset = rng.uniform(-0.1, 0.1, 3) * np.array([1.0, 0.5, 1.0]) + np.array([0.0, 0.05, 0.0])
    return np.asarray(s.motion.joints[frame, s.rig.index(joint)], np.float64) + offset


def _drag_places(s, places: int, rng: np.random.Generator) -> dict:
    """At each of `places` random frames: the right wrist (a region not yet fitted, usually), the right
    wrist again at the same frame to a new target, the left wrist FOLLOW_S later: times, the dragged
    joint's distance from its target at the dragged frame right after each drag, and the drags asked."""
    fresh, fitted, held, errors, asked = [], [], [], [], {}
    margin = int(5 * s.rig.fps)
    follow = int(round(FOLLOW_S * s.rig.fps))
    for f in rng.integers(margin, s.motion.frames - margin - follow, places):
        for joint, frame, release in (("right_wrist", int(f), True), ("right_wrist", int(f), True),
                                      ("left_wrist", int(f) + follow, True), ("left_wrist", int(f) + follow, False)):
            to = _target(s, joint, frame, rng)
            windows = len(s._doc.windows)
            seconds = timed_drag(s, joint, frame, to, release)
            if not release:
                held.append(seconds)
            else:
                (fresh if len(s._doc.windows) > windows else fitted).append(seconds)
            errors.append(float(np.linalg.norm(s.motion.joints[frame, s.rig.index(joint)] - to)))
            asked[(s.rig.index(joint), frame)] = to
    return {"fresh": fresh, "fitted": fitted, "held": held, "errors": errors, "asked": asked}


def _misses(joints: np.ndarray, asked: Asked) -> float:
    """The largest distance of a dragged joint in joints (F, 22, 3) from its target at its dragged frame, m."""
    return max((float(np.linalg.norm(joints[f, j] - to)) for (j, f), to in asked.items()), default=0.0)


def _gaps(a: np.ndarray, b: np.ndarray, asked: Asked) -> float:
    """The largest distance between the dragged joints of a and b (F, 22, 3) at their dragged frames, m."""
    return max((float(np.linalg.norm(a[f, j] - b[f, j])) for j, f in asked), default=0.0)


def _exported_joints(path: Path, fps: float) -> np.ndarray:
    """The exported file read back by our reader: its t2m joints (F, 22, 3) at the file's rate."""
    from dno.motion.take import take_joints

    return take_joints(read_take(path), fps)


def measure_long(path: str, out_dir: str, places: int, prior: str | None, seed: int = 0) -> dict:
    """Drags all over a long take, what stayed bit-exact, the seams, the export and the session's memory."""
    rng = np.random.default_rng(seed)
    s, prior_s, open_s = _session(Path(path), prior and Path(prior))
    source = np.array(s.motion.joints)
    drags = _drag_places(s, places, rng)
    outside = outside_windows(s)
    unchanged = float(np.abs(s.motion.joints[outside] - source[outside]).max()) if len(outside) else 0.0
    held = _misses(s.motion.joints, drags["asked"])
    export = Path(out_dir) / "long_edited.bvh"
    export_s = timed_export(s, export)
    rss = peak_rss_mb()  # before the checks below read the export back
    rows_in, rows_out = read_take(path).values, read_take(export).values
    rows_changed = float(np.abs(rows_out[outside].astype(np.float64) - rows_in[outside]).max()) if len(outside) else 0.0
    exported = _exported_joints(export, s.rig.fps)
    to_target, to_shown = _misses(exported, drags["asked"]), _gaps(exported, s.motion.joints, drags["asked"])
    fitted = drags["fitted"]
    figures = {"file": str(path), "native_frames": s.motion.frames, "fps": s.rig.fps, "prior_load_s": round(prior_s, 2),
               "open_s": round(open_s, 3), "first_edit_s": round(drags["fresh"][0], 3),
               "fresh_edit_s": [round(t, 3) for t in drags["fresh"]],
               "drag": {"median_s": round(float(np.median(fitted)), 3),
                        "p95_s": round(float(np.percentile(fitted, 95)), 3),
                        "objective_cm": float(f"{np.median(drags['errors']) * CM_PER_M:.3g}"),
                        "max_cm": float(f"{np.max(drags['errors']) * CM_PER_M:.3g}"), "count": len(fitted)},
               "drag_held": {"median_s": round(float(np.median(drags["held"])), 3),
                             "max_s": round(float(np.max(drags["held"])), 3), "count": len(drags["held"])},
               "windows_fitted": len(s._doc.windows), "unchanged_max_m": unchanged,
               "unchanged_file_rows_max": rows_changed, "seam_jerk_ratio": round(seam_ratio(s), 3),
               "edit_in_source_rig_cm": float(f"{to_target * CM_PER_M:.3g}"),
               "held_in_session_cm": float(f"{held * CM_PER_M:.3g}"),
               "export_vs_session_cm": float(f"{to_shown * CM_PER_M:.3g}"),
               "drags_met_at_another_frame": _moved_constraints(s, drags["asked"]),
               "export_s": round(export_s, 3), "peak_rss_mb": rss}
    s.close()
    return figures


def _all_joints_mm(a: Path, b: Path) -> float:
    """The largest distance between the same joint of two files of one rig, every joint and frame, in mm."""
    ta, tb = read_take(a), read_take(b)
    gap = np.linalg.norm(ta.global_positions() - tb.global_positions(), axis=-1).max()
    return float(gap * ta.metres_per_unit * MM_PER_M)


def measure_open(path: str, out_dir: str, prior: str | None) -> dict:
    """A take opened ready to edit, and exported unedited: the reader's round trip over every joint."""
    s, prior_s, open_s = _session(Path(path), prior and Path(prior))
    export = Path(out_dir) / "open_unedited.bvh"
    export_s = timed_export(s, export)
    figures = {"file": str(path), "native_frames": s.motion.frames, "fps": s.rig.fps,
               "prior_load_s": round(prior_s, 2), "open_s": round(open_s, 3), "export_s": round(export_s, 3),
               "roundtrip_reader_mm": _all_joints_mm(Path(path), export)}
    s.close()
    return figures


def measure_source_rig(path: str, out_dir: str, prior: str | None, offset: tuple[float, float, float]) -> dict:
    """A source-rig take exported unedited, then with the right wrist dragged by `offset` (m) at its middle
    frame: the files, the reader's figures and what bench.take_blender.check_edit_in_blender needs."""
    s, _, open_s = _session(Path(path), prior and Path(prior))
    out = Path(out_dir)
    timed_export(s, out / "rig_unedited.bvh")
    frame = s.motion.frames // 2
    to = np.asarray(s.motion.joints[frame, s.rig.index("right_wrist")], np.float64) + np.asarray(offset)
    edit_s = timed_drag(s, "right_wrist", frame, to)
    export_s = timed_export(s, out / "rig_edited.bvh")
    take = read_take(path)
    view = take_view(take)  # the map and up axis the session guessed the same way (dno.motion.take)
    asked = {(s.rig.index("right_wrist"), frame): to}
    to_target = _misses(_exported_joints(out / "rig_edited.bvh", s.rig.fps), asked)
    outside = outside_windows(s)
    drags = [{"bone": str(view.joint_map[s.rig.joint_names[j]]), "frame": f, "to": t.tolist()}
             for (j, f), t in asked.items()]
    figures = {"file": str(path), "native_frames": s.motion.frames, "fps": s.rig.fps, "bones": take.num_joints,
               "open_s": round(open_s, 3), "edit_s": round(edit_s, 3), "export_s": round(export_s, 3),
               "roundtrip_reader_mm": _all_joints_mm(Path(path), out / "rig_unedited.bvh"),
               "objective_reader_cm": float(f"{to_target * CM_PER_M:.3g}"), "frame": frame,
               "objective_session_cm": float(f"{_misses(s.motion.joints, asked) * CM_PER_M:.3g}"),
               "drags_met_at_another_frame": _moved_constraints(s, asked),
               "edit": {"up": view.up.tolist(), "metres_per_unit": take.metres_per_unit, "outside": outside.tolist(),
                        "drags": drags},
               "files": [str(path), str(out / "rig_unedited.bvh"), str(out / "rig_edited.bvh")]}
    s.close()
    return figures
