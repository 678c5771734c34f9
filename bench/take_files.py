"""Test takes for bench.takes, built from the shared mocap with the project's own writer (never
committed), and the process plumbing the takes benchmark measures in.

- `join_takes`: Bandai takes end to end until a length is reached, each one's pelvis X/Z track
  continuing where the last ended;
- `resample_take`: a take at another frame rate (positions linear, rotations by normalised quaternion
  interpolation), e.g. Bandai's 30 fps → 120 fps;
- `source_rig_take`: the longest CMU take (iClone's `CC_Base_*` rig, 60 fps, fingers): a foreign rig;
- `in_fresh_process`: run a measurement in a spawned process, so its peak memory is its own.
"""

from __future__ import annotations

import multiprocessing
import queue as queue_module
import resource
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dno.motion.bvh import channel_starts
from dno.motion.take import Take, read_take, take_view


def bandai_files(data: Path) -> list[Path]:
    """The Bandai takes in data/bandai (or data itself), sorted."""
    files = sorted((data / "bandai").glob("*.bvh.gz")) or sorted(data.glob("*.bvh.gz"))
    if not files:
        raise SystemExit(f"no Bandai takes (*.bvh.gz) in {data} or {data / 'bandai'}")
    return files


def source_rig_take(data: Path) -> Path | None:
    """The longest CMU iClone take in data/cmu (or data/../cmu), None if there is none."""
    for folder in (data / "cmu", data.parent / "cmu"):
        files = sorted(folder.glob("*.bvh.gz"))
        if files:
            return max(files, key=lambda f: f.stat().st_size)
    return None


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


def peak_rss_mb() -> float:
    """This process' peak resident memory: VmHWM (ru_maxrss would carry the parent's over exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return round(int(line.split()[1]) / 1024, 1)
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def _call_in_child(fn: Callable[..., dict], args: tuple, queue) -> None:
    try:
        figures = fn(*args)
        figures["peak_rss_mb"] = peak_rss_mb()
        queue.put(figures)
    except BaseException as e:  # noqa: BLE001 — reported to the parent, which raises it
        queue.put({"error": f"{type(e).__name__}: {e}"})
        raise


def in_fresh_process(fn: Callable[..., dict], *args) -> dict:
    """fn(*args) (a module-level function returning a dict) in a spawned process, with that process'
    peak_rss_mb added; a RuntimeError if it failed."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    child = ctx.Process(target=_call_in_child, args=(fn, args, queue))
    child.start()
    figures = None
    while figures is None:
        try:
            figures = queue.get(timeout=5.0)
        except queue_module.Empty:
            if not child.is_alive():
                raise RuntimeError(f"{fn.__name__} died in its process (exit code {child.exitcode})") from None
    child.join()
    if "error" in figures:
        raise RuntimeError(f"{fn.__name__}{args!r} failed in its process: {figures['error']}")
    return figures
