"""Editing a long take through the session: open, the first edit in a region not yet fitted, drags
anywhere in the take, what stays bit-exact, the seams, the edit on the exported source rig, memory.

    python -m bench.take_session --data DIR --json OUT [--minutes 10] [--drags 12]

The take is built from DIR's Bandai takes as bench.takes builds its (joined, resampled to 120 fps;
never committed). Each drag is a grab (which fits the window on first touch) and a drag of the right
wrist 10-15 cm at a random frame, waited for. Figures:
- open_s: `Session.open` until ready to edit (no fit); first_edit_s: the first drag's grab + drag
  until committed, the window fitted on the way;
- drag: {median_s, p95_s, objective_cm}: drags in windows already fitted (drag call → committed),
  and the median distance of the wrist from its target on the shown (native) motion;
  fit_s: the median grab of a fresh window (inversion + fit);
- unchanged_max_m: the largest change of any joint on native frames outside the touched windows (must be 0);
- seam_jerk_ratio: mean jerk of the edited 20 fps joints on the windows' blend ramps / elsewhere in the touched
  windows;
- edit_in_source_rig_cm: the exported source-rig file read back: the wrist's largest distance, over the dragged
  frames, from the session's edited wrist (the edit as the file carries it); last_target_in_source_rig_cm: the
  last drag's wrist in the file vs its target (an earlier target may have been moved by a later drag);
- export_s, peak_rss_mb (VmHWM of this process), the machine's load.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.takes import bandai_files, join_takes, peak_rss_mb, resample_take
from dno.motion.skeleton import CM_PER_M, JOINT_NAMES
from dno.motion.take import read_take, take_joints, write_take
from dno.optim.windows import core

WRIST = JOINT_NAMES.index("right_wrist")


def _drag(s, frame: int, rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
    """Grab and drag the right wrist at native `frame`; (target, grab_s, drag_s)."""
    to = s.motion.joints[frame, WRIST] + rng.uniform(-0.1, 0.1, 3) * np.array([1.0, 0.5, 1.0]) + [0, 0.05, 0]
    t0 = time.perf_counter()
    s.grab("right_wrist", frame)
    s.wait()
    t1 = time.perf_counter()
    s.drag("right_wrist", frame, tuple(to))
    s.wait()
    return to, t1 - t0, time.perf_counter() - t1


def _jerk(joints: np.ndarray) -> np.ndarray:
    """Per-frame mean joint jerk (F,) of joints (F, 22, 3) (third differences, centred; 0 at the ends)."""
    out = np.zeros(len(joints))
    out[2:-1] = np.linalg.norm(np.diff(joints, 3, axis=0), axis=-1).mean(axis=1)
    return out


def seam_ratio(doc) -> float:
    """Mean jerk on the touched windows' blend ramps over the mean jerk elsewhere in those windows."""
    jerk = _jerk(doc.motion.joints.astype(np.float64))
    ramps, inside = np.zeros(doc.frames, bool), np.zeros(doc.frames, bool)
    for w in doc.windows.values():
        a, b = core((w.start, w.stop), doc.frames, doc.ramp)
        inside[w.start:w.stop] = True
        ramps[w.start:a] = ramps[b:w.stop] = True
    rest = inside & ~ramps
    return float(jerk[ramps].mean() / max(jerk[rest].mean(), 1e-12)) if ramps.any() and rest.any() else 1.0


def measure(path: Path, out_dir: Path, drags: int, seed: int = 0) -> dict:
    from editing import Session

    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    s = Session.open(path, autosave=False)
    open_s = time.perf_counter() - t0
    doc = s._doc
    source = np.array(s.motion.joints)
    frames = rng.integers(doc.to_native(doc.ramp * 3), doc.native_frames - doc.to_native(doc.ramp * 3), drags)
    targets, fits, times, errors = [], [], [], []
    first_edit_s = None
    for i, f in enumerate(frames):
        fresh = doc.to20(int(f)) not in {g for w in doc.windows.values() for g in range(w.start, w.stop)}
        to, grab_s, drag_s = _drag(s, int(f), rng)
        targets.append((int(f), to))
        errors.append(float(np.linalg.norm(s.motion.joints[f, WRIST] - to)))
        if i == 0:
            first_edit_s = grab_s + drag_s
        elif fresh:
            fits.append(grab_s)
        if not fresh or i > 0:
            times.append(drag_s)
        # a second drag in the same region: a fitted window
        to2, _, drag2_s = _drag(s, int(f) + 3, rng)
        targets.append((int(f) + 3, to2))
        times.append(drag2_s)
        errors.append(float(np.linalg.norm(s.motion.joints[int(f) + 3, WRIST] - to2)))
    touched = np.zeros(doc.native_frames, bool)  # native frames a window's change reaches: those after its
    for w in doc.windows.values():  # neighbours' last untouched 20 fps frame, up to the next one after it
        first = int(np.floor((w.start - 1) * doc.ratio)) + 1 if w.start > 0 else 0
        touched[first: int(np.ceil(w.stop * doc.ratio))] = True
    unchanged = float(np.abs(s.motion.joints[~touched] - source[~touched]).max()) if (~touched).any() else 0.0
    t0 = time.perf_counter()
    s.export_bvh(out_dir / "session_edited.bvh")
    s.wait()
    export_s = time.perf_counter() - t0
    exported = take_joints(read_take(out_dir / "session_edited.bvh"), doc.native_fps)
    dragged = [f for f, _ in targets]
    in_rig = float(np.linalg.norm(exported[dragged, WRIST] - s.motion.joints[dragged, WRIST], axis=-1).max())
    last_frame, last_to = targets[-1]
    last_in_rig = float(np.linalg.norm(exported[last_frame, WRIST] - last_to))
    figures = {"file": str(path), "native_frames": doc.native_frames, "fps": doc.native_fps,
               "windows_fitted": len(doc.windows), "open_s": round(open_s, 3), "first_edit_s": round(first_edit_s, 3),
               "fit_s": round(float(np.median(fits)), 3) if fits else None,
               "drag": {"median_s": round(float(np.median(times)), 3),
                        "p95_s": round(float(np.percentile(times, 95)), 3),
                        "objective_cm": float(f"{np.median(errors) * CM_PER_M:.3g}"),
                        "max_cm": float(f"{np.max(errors) * CM_PER_M:.3g}"), "count": len(times)},
               "unchanged_max_m": unchanged, "seam_jerk_ratio": round(seam_ratio(doc), 3),
               "edit_in_source_rig_cm": float(f"{in_rig * CM_PER_M:.3g}"),
               "last_target_in_source_rig_cm": float(f"{last_in_rig * CM_PER_M:.3g}"), "export_s": round(export_s, 3)}
    s.close()
    figures["peak_rss_mb"] = peak_rss_mb()
    return figures


def _measure_in_child(path: str, out_dir: str, drags: int, queue) -> None:
    queue.put(measure(Path(path), Path(out_dir), drags))


def measure_fresh(path: Path, out_dir: Path, drags: int) -> dict:
    """`measure` in a fresh process, so its peak memory is the session's alone (not the take's building)."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    child = ctx.Process(target=_measure_in_child, args=(str(path), str(out_dir), drags, queue))
    child.start()
    figures = queue.get()
    child.join()
    return figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="the mocap folder (with bandai/) or the Bandai folder")
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--drags", type=int, default=6, help="drag places (each dragged twice: fresh, then fitted)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_take_session_") as tmp:
        tmp = Path(tmp)
        path = tmp / "take_120fps.bvh"
        write_take(path, resample_take(join_takes(bandai_files(args.data), args.minutes * 60), 120.0))
        results = measure_fresh(path, tmp, args.drags)
    results["load"] = Path("/proc/loadavg").read_text().split()[:3]
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=1))
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
