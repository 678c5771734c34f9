"""Blender as the real client of a take's export: its own BVH importer (bench/blender_bvh.py, run headless)
reads the source file and our exports, and every bone's head is compared on every frame.

Blender's importer turns the file's Y-up world into its Z-up one: file (x, y, z) → Blender (x, -z, y),
in file units (scale 1). Frame k of a file is Blender frame k + 1, heads[k] here.
"""

from __future__ import annotations

import gzip
import json
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dno.motion.skeleton import CM_PER_M, MM_PER_M

SCRIPT = Path(__file__).resolve().parent / "blender_bvh.py"
BLENDER_TIMEOUT_S = 1800


def find_blender(explicit: str | None = None) -> str | None:
    """The Blender executable: `explicit`, else `blender` on PATH; None without one."""
    return explicit or shutil.which("blender")


@dataclass(frozen=True)
class BlenderBones:
    """One file as Blender imported it: bone names and heads (F, B, 3) in Blender's world, file units."""

    names: tuple[str, ...]
    heads: np.ndarray


def _plain(path: Path, out_dir: Path) -> Path:
    """`path`, or a decompressed copy of it in out_dir if it is gzip-compressed (Blender reads plain BVH)."""
    if path.suffix.lower() != ".gz":
        return path
    plain = out_dir / path.name[:-3]
    with gzip.open(path, "rb") as src, open(plain, "wb") as dst:
        shutil.copyfileobj(src, dst)
    return plain


def blender_heads(blender: str, paths: list[Path], out_json: Path) -> list[BlenderBones]:
    """Import each of `paths` (.bvh or .bvh.gz) with Blender's own importer (one headless run); their bones'
    heads per frame."""
    cmd = [blender, "-b", "--factory-startup", "--python", str(SCRIPT), "--", "heads", str(out_json),
           *(str(_plain(p, out_json.parent)) for p in paths)]
    out_json.unlink(missing_ok=True)
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=BLENDER_TIMEOUT_S)
    if done.returncode != 0 or not out_json.is_file():
        tail = "\n".join((done.stdout + done.stderr).splitlines()[-15:])
        raise RuntimeError(f"Blender could not import {', '.join(p.name for p in paths)} (exit {done.returncode}):\n"
                           f"{tail}")
    files = json.loads(out_json.read_text())["files"]
    return [BlenderBones(tuple(f["names"]), np.asarray(f["heads"], np.float64)) for f in files]


def world_to_blender(points: np.ndarray, up: np.ndarray, metres_per_unit: float) -> np.ndarray:
    """Points (..., 3) in the take's world (metres, Y up: world = up @ file * metres_per_unit) → Blender's
    world (file units, Z up)."""
    file = np.asarray(points, np.float64) @ up / metres_per_unit
    return np.stack([file[..., 0], -file[..., 2], file[..., 1]], axis=-1)


def largest_difference_mm(a: BlenderBones, b: BlenderBones, metres_per_unit: float,
                          frames: np.ndarray | None = None) -> float:
    """The largest distance between the same bone's heads in a and b on `frames` (default all), mm."""
    if a.names != b.names or a.heads.shape != b.heads.shape:
        raise ValueError(f"Blender's bones differ: {len(a.names)} bones x {len(a.heads)} frames vs "
                         f"{len(b.names)} x {len(b.heads)}")
    frames = np.arange(len(a.heads)) if frames is None else frames
    if not len(frames):
        return 0.0
    gap = np.linalg.norm(a.heads[frames] - b.heads[frames], axis=-1).max()
    return float(gap * metres_per_unit * MM_PER_M)


def check_edit_in_blender(blender: str, source: Path, unedited: Path, edited: Path, edit: dict, out_dir: Path) -> dict:
    """Blender's view of a take's exports. edit (from bench.take_drags.measure_source_rig): up (3, 3),
    metres_per_unit, outside (native frames no edit window reaches), drags [{bone, frame, to}] (targets in
    the take's world, metres).

    roundtrip_mm: source vs the unedited export, every bone, every frame; outside_max_mm: source vs the
    edited export on the frames outside the edit's windows (0 to the file's precision); objective_cm: the
    largest distance of a dragged bone's head in the edited export from its target; changed_max_mm: how
    far the edit moved any bone inside its windows (that it did edit)."""
    t0 = time.perf_counter()
    src, plain, moved = blender_heads(blender, [source, unedited, edited], out_dir / "blender_heads.json")
    mpu, up = float(edit["metres_per_unit"]), np.asarray(edit["up"], np.float64)
    outside = np.asarray(edit["outside"], int)
    inside = np.setdiff1d(np.arange(len(src.heads)), outside)
    gaps = []
    for d in edit["drags"]:
        head = moved.heads[d["frame"], src.names.index(d["bone"])]
        gaps.append(np.linalg.norm(head - world_to_blender(np.asarray(d["to"]), up, mpu)) * mpu)
    return {"frames": int(src.heads.shape[0]), "bones": int(src.heads.shape[1]),
            "roundtrip_mm": largest_difference_mm(src, plain, mpu),
            "outside_max_mm": largest_difference_mm(src, moved, mpu, outside),
            "outside_frames": int(len(outside)),
            "changed_max_mm": round(largest_difference_mm(src, moved, mpu, inside), 1),
            "objective_cm": float(f"{max(gaps) * CM_PER_M:.3g}"),
            "blender_s": round(time.perf_counter() - t0, 1)}
