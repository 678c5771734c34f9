"""Takes benchmark: open, view, edit on the source rig and export long, fast takes.

    python -m bench.takes --data DIR --json OUT [--blender PATH | --no-blender]

DIR holds the Bandai takes (DIR/bandai/*.bvh.gz or DIR/*.bvh.gz). Test takes are built from them
with the project's own writer (never committed): Bandai takes joined end to end (each one's
pelvis track continuing where the last ended) and resampled from 30 fps to 120 fps (rotations by
normalised quaternion interpolation). Figures:
- open_s: read a 30 s 120 fps take and compute its 20 fps t2m joints (`read_take` + `take_joints`);
- roundtrip_mm: the take re-exported unedited (`write_take`), read back: largest t2m joint difference;
- edit_in_source_rig_cm: a synthetic edit (the right arm swung about the shoulder, the wrist pulled
  towards it, the body turned and moved on 2 s of the take), applied through `apply_edit`, written, read back: the right
  wrist's largest distance from its target (and the median), with apply_s and export_s;
- long: the same open / edit / export on a 10-minute 120 fps take in a fresh process, with its
  peak_rss_mb; native_30fps: the same on an unmodified Bandai take (30 fps: the 20 fps view falls
  between its frames);
- blender (if Blender runs): the 30 s take cut to 10 s and its unedited and edited exports
  imported by Blender's own importer: every bone head on every frame, source vs re-export
  (roundtrip_mm), and the edited wrist vs its target (edit_cm).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import shutil
import subprocess
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dno.motion.bvh import channel_starts
from dno.motion.skeleton import CM_PER_M, JOINT_NAMES
from dno.motion.take import Take, read_take, take_joints, take_view, write_take
from dno.motion.take_edit import apply_edit

SCRIPT = Path(__file__).resolve().parent / "blender_bvh.py"
WRIST = JOINT_NAMES.index("right_wrist")
MM_PER_M = 1000.0


def bandai_files(data: Path) -> list[Path]:
    files = sorted((data / "bandai").glob("*.bvh.gz")) or sorted(data.glob("*.bvh.gz"))
    if not files:
        raise SystemExit(f"no Bandai takes (*.bvh.gz) in {data} or {data / 'bandai'}")
    return files


def _position_columns(take: Take, joint: int) -> dict[str, int]:
    starts = channel_starts(take.channels)
    return {ch[0]: starts[joint] + k for k, ch in enumerate(take.channels[joint]) if ch.endswith("position")}


def join_takes(files: list[Path], seconds: float) -> Take:
    """Takes of one rig end to end until `seconds` long; the pelvis' X/Z channels continue."""
    first = read_take(files[0])
    pelvis = first.names.index(str(take_view(first).joint_map["pelvis"]))
    cols = _position_columns(first, pelvis)
    parts, end, total = [], None, 0.0
    for path in files:
        rows = np.array(read_take(path).rows())  # a Take's arrays are read-only
        if end is not None:
            for axis in "XZ":
                if axis in cols:
                    rows[:, cols[axis]] += end[axis] - rows[0, cols[axis]]
        end = {axis: rows[-1, c] for axis, c in cols.items()}
        parts.append(rows)
        total += len(rows) * first.frame_time
        if total >= seconds:
            break
    rows = np.concatenate(parts)[: int(round(seconds / first.frame_time)) + 1]
    return replace(first, values=rows, source=f"{len(parts)} joined Bandai takes")


def resample_take(take: Take, fps: float) -> Take:
    """The take at `fps`: positions linear, rotations by normalised quaternion interpolation."""
    n = int(np.floor(take.duration_s * fps + 1e-6)) + 1
    t = np.arange(n) / fps / take.frame_time
    i0 = np.minimum(np.floor(t).astype(int), take.num_frames - 1)
    i1 = np.minimum(i0 + 1, take.num_frames - 1)
    w = (t - i0)[:, None]
    rows = take.rows()
    out = rows[i0] * (1 - w) + rows[i1] * w
    starts = channel_starts(take.channels)
    for j, chans in enumerate(take.channels):
        cols = [starts[j] + k for k, ch in enumerate(chans) if ch.endswith("rotation")]
        if len(cols) != 3:
            continue
        order = "".join(chans[c - starts[j]][0] for c in cols)
        q = Rotation.from_euler(order, rows[:, cols], degrees=True).as_quat()
        q1 = q[i1] * np.sign((q[i0] * q[i1]).sum(1, keepdims=True) + 1e-12)
        mixed = q[i0] * (1 - w) + q1 * w
        out[:, cols] = Rotation.from_quat(mixed / np.linalg.norm(mixed, axis=1, keepdims=True)).as_euler(
            order, degrees=True)
    return replace(take, values=out, frame_time=1.0 / fps, source=f"{take.source} at {fps:g} fps")


def arm_edit(joints: np.ndarray, start: int, stop: int) -> np.ndarray:
    """joints (F, 22, 3) with the right arm swung about the shoulder, the wrist pulled 30 % of the way
    to the shoulder, and the body turned and moved, on frames [start, stop) (a smooth hump, zero outside)."""
    bump = np.zeros(len(joints))
    k = np.arange(start, stop)
    bump[k] = np.sin(np.pi * (k - start + 1) / (stop - start + 1))
    out = joints.astype(np.float64).copy()
    shoulder = out[:, JOINT_NAMES.index("right_shoulder")]
    swing = Rotation.from_rotvec(np.outer(bump, [0.0, 0.3, 0.9])).as_matrix()
    for name in ("right_elbow", "right_wrist"):
        j = JOINT_NAMES.index(name)
        out[:, j] = shoulder + np.einsum("fij,fj->fi", swing, out[:, j] - shoulder)
    wrist = JOINT_NAMES.index("right_wrist")
    out[:, wrist] += bump[:, None] * 0.3 * (shoulder - out[:, wrist])  # not rigid: the rig's elbow must bend
    turn = Rotation.from_rotvec(np.outer(bump, [0.0, 0.4, 0.0])).as_matrix()
    out = out[:, :1] + np.einsum("fij,fkj->fki", turn, out - out[:, :1])
    return out + bump[:, None, None] * np.array([0.2, 0.0, 0.1])


def measure(path: Path, out_dir: Path) -> dict:
    """open / roundtrip / edit / export figures of the take file at `path`."""
    t0 = time.perf_counter()
    take = read_take(path)
    view = take_view(take)
    before = take_joints(take, view=view)
    open_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    write_take(out_dir / "unedited.bvh", take)
    write_s = time.perf_counter() - t0
    roundtrip_m = np.abs(take_joints(read_take(out_dir / "unedited.bvh"), view=view) - before).max()
    start = len(before) // 3
    after = arm_edit(before, start, start + 40)  # 2 s at 20 fps
    t0 = time.perf_counter()
    edited = apply_edit(take, before, after, view=view)
    apply_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    write_take(out_dir / "edited.bvh", edited)
    export_s = time.perf_counter() - t0
    wrist = np.linalg.norm(take_joints(read_take(out_dir / "edited.bvh"), view=view)[:, WRIST] - after[:, WRIST],
                           axis=-1)
    return {"file": str(path), "frames": take.num_frames, "fps": round(take.fps, 3), "joints": take.num_joints,
            "values_dtype": str(take.values.dtype), "open_s": round(open_s, 3), "write_s": round(write_s, 3),
            "roundtrip_mm": float(roundtrip_m * MM_PER_M),
            "edit_in_source_rig_cm": float(f"{wrist.max() * CM_PER_M:.3g}"),
            "edit_median_cm": float(f"{np.median(wrist[start:start + 40]) * CM_PER_M:.3g}"),
            "apply_s": round(apply_s, 3), "export_s": round(export_s, 3)}


def peak_rss_mb() -> float:
    """This process' peak resident memory: VmHWM (ru_maxrss would carry the parent's over exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return round(int(line.split()[1]) / 1024, 1)
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def _measure_in_child(path: str, out_dir: str, queue) -> None:
    figures = measure(Path(path), Path(out_dir))
    figures["peak_rss_mb"] = peak_rss_mb()
    queue.put(figures)


def measure_fresh(path: Path, out_dir: Path) -> dict:
    """`measure` in a fresh process, so its peak memory is the take's alone."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    child = ctx.Process(target=_measure_in_child, args=(str(path), str(out_dir), queue))
    child.start()
    figures = queue.get()
    child.join()
    return figures


def blender_check(blender: str, take_path: Path, out_dir: Path, seconds: float = 10.0) -> dict:
    """Source, unedited and edited exports of a `seconds` cut imported by Blender: bone heads compared."""
    take = read_take(take_path)
    cut = replace(take, values=take.values[: int(seconds * take.fps) + 1])
    view = take_view(cut)
    write_take(out_dir / "b_source.bvh", cut)
    source = read_take(out_dir / "b_source.bvh")
    write_take(out_dir / "b_unedited.bvh", source)
    before = take_joints(source, view=view)
    after = arm_edit(before, 60, 100)
    write_take(out_dir / "b_edited.bvh", apply_edit(source, before, after, view=view))
    t0 = time.perf_counter()
    subprocess.run([blender, "-b", "--factory-startup", "--python", str(SCRIPT), "--", "heads",
                    str(out_dir / "heads.json"), *(str(out_dir / f"b_{k}.bvh") for k in ("source", "unedited",
                                                                                          "edited"))],
                   check=True, capture_output=True, timeout=1800)
    files = json.loads((out_dir / "heads.json").read_text())["files"]
    src, unedited, edited = (np.array(f["heads"]) for f in files)
    hand = files[0]["names"].index(str(view.joint_map["right_wrist"]))
    # Blender's importer: file (x, y, z) Y up → Blender (x, -z, y) Z up, in file units
    target = after[:, WRIST] @ view.up / take.metres_per_unit
    target_blender = np.stack([target[:, 0], -target[:, 2], target[:, 1]], axis=1)
    frames = np.round(np.arange(len(after)) * cut.fps / 20).astype(int)
    edit_err = np.linalg.norm(edited[frames, hand] - target_blender, axis=-1) * take.metres_per_unit
    return {"frames": int(src.shape[0]), "bones": int(src.shape[1]), "blender_s": round(time.perf_counter() - t0, 1),
            "roundtrip_mm": float(np.abs(unedited - src).max() * take.metres_per_unit * MM_PER_M),
            "edit_cm": float(f"{edit_err.max() * CM_PER_M:.3g}")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="the mocap folder (with bandai/) or the Bandai folder")
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--blender", default=shutil.which("blender"), help="Blender executable (default: on PATH)")
    ap.add_argument("--no-blender", action="store_true")
    ap.add_argument("--long-minutes", type=float, default=10.0)
    args = ap.parse_args()
    files = bandai_files(args.data)
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench_takes_") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        write_take(tmp / "take_30s_120fps.bvh", resample_take(join_takes(files, 30.0), 120.0))
        write_take(tmp / "take_long_120fps.bvh", resample_take(join_takes(files, args.long_minutes * 60), 120.0))
        results["build_s"] = round(time.perf_counter() - t0, 1)
        results["take_30s"] = measure_fresh(tmp / "take_30s_120fps.bvh", tmp)
        results["long"] = measure_fresh(tmp / "take_long_120fps.bvh", tmp)
        results["native_30fps"] = measure_fresh(max(files[:40], key=lambda f: f.stat().st_size), tmp)
        for key in ("open_s", "roundtrip_mm", "edit_in_source_rig_cm", "export_s"):
            results[key] = results["take_30s"][key]
        results["peak_rss_mb"] = results["long"]["peak_rss_mb"]
        if args.blender and not args.no_blender:
            results["blender"] = blender_check(args.blender, tmp / "take_30s_120fps.bvh", tmp)
    results["load"] = Path("/proc/loadavg").read_text().split()[:3] if Path("/proc/loadavg").exists() else None
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=1))
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
