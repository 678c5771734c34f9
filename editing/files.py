"""Files of the session: motion import (BVH, HumanML3D .npy), export (BVH, .npy), the project file.

Every reader turns any problem with a file into an `EditError` that names the file and says what
to do; nothing here touches session state. Every writer writes a temporary file in the target's
folder and renames it over the target (atomic on POSIX), so a crash never leaves half a file.

Project file (.dno): a zip holding `project.json` (format, prior identity, history index, per
entry: label, seed, settings, constraints, info) and one `z/NNNN.npy` latent (F, 263) per entry.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import tokenize
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dno.motion.placement import HEADING_SIGMA, canonicalize
from dno.motion.representation import FEATURE_DIM, features_to_joints_np
from dno.motion.skeleton import NUM_JOINTS
from editing.constraints import Constraint
from editing.history import Entry
from editing.motion import Detail, EditError, Motion, Settings

FORMAT = "dno-studio-project"
VERSION = 2  # 2: detail offsets of imported documents (detail/*.npy)
MOTION_SUFFIXES = (".bvh", ".bvh.gz", ".npy")
_READ_ERRORS = (ValueError, OSError, EOFError, zlib.error, UnicodeDecodeError, IndexError, KeyError, OverflowError)


def suffix(path: Path) -> str:
    name = path.name.lower()
    return ".bvh.gz" if name.endswith(".bvh.gz") else path.suffix.lower()


# --- atomic writing -------------------------------------------------------------------------

def write_atomic(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call write(tmp) on a temporary file beside `path` (same suffix), fsync it, rename it over
    `path`, fsync the folder. The target is either the old file or the complete new one."""
    path = Path(path)
    if not path.parent.is_dir():
        raise EditError(f"cannot write {path}: the folder {path.parent} does not exist; create it first")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + suffix(path), dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    mode = path.stat().st_mode & 0o777 if path.exists() else 0o644  # mkstemp makes 0600 files
    try:
        write(tmp)
        os.chmod(tmp, mode)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        raise EditError(f"cannot write {path}: {e}; check the folder is writable and the disk has room") from e
    finally:
        tmp.unlink(missing_ok=True)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return path


# --- import ---------------------------------------------------------------------------------

def _check_joints(joints: np.ndarray, source: str) -> np.ndarray:
    if not np.all(np.isfinite(joints)):
        raise EditError(f"{source}: the motion has non-finite joint positions; fix or re-export the file")
    span = float(np.ptp(joints[..., 1])) if joints.size else 0.0
    if not 0.3 < span < 3.5:
        hint = " (it looks like centimetres: divide by 100)" if 30 < span < 350 else ""
        raise EditError(f"{source}: the joints span {span:.3g} units in height, not a human in metres{hint}")
    return joints


def _npy_joints(path: Path) -> np.ndarray:
    """Joints (F, 22, 3) from a HumanML3D .npy of features (F, 263) or joints (F, 22, 3)."""
    try:
        a = np.load(path, allow_pickle=False)
    except (*_READ_ERRORS, SyntaxError, tokenize.TokenError, MemoryError) as e:  # a damaged header or data
        raise EditError(f"{path}: not a readable .npy array ({e}); save it with numpy.save") from e
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
        raise EditError(f"{path}: expected a numeric array, got {getattr(a, 'dtype', type(a))}")
    if a.ndim in (3, 4) and a.shape[0] == 1 and a.shape[-1] in (3, FEATURE_DIM):
        a = a[0]
    if a.shape == (NUM_JOINTS, 3):  # one pose: a motion of one frame
        a = a[None]
    if a.ndim == 2 and a.shape[1] == FEATURE_DIM:
        if not np.all(np.isfinite(a)):
            raise EditError(f"{path}: the features contain non-finite values; fix the file")
        return features_to_joints_np(a.astype(np.float32))
    if a.ndim == 3 and a.shape[1:] == (NUM_JOINTS, 3):
        return a.astype(np.float32)
    raise EditError(f"{path}: a motion .npy holds an array of shape {a.shape}; expected joints (F, {NUM_JOINTS}, 3), "
                    f"one pose ({NUM_JOINTS}, 3) or HumanML3D features (F, {FEATURE_DIM})")


def _bvh_joints(path: Path, offsets: np.ndarray | None, skeleton: str | None) -> np.ndarray:
    """BVH → joints via dno.motion.retarget. A file already on the 22 t2m joints (DNO Studio's own export)
    keeps its joint positions; other skeletons are retargeted onto `offsets`."""
    from dno.motion.bvh import read_bvh
    from dno.motion.retarget import detect_skeleton, retarget

    try:
        bvh = read_bvh(path)
        name = skeleton or detect_skeleton(bvh.names)
        return retarget(bvh, name, canonical=name != "t2m", offsets=offsets)
    except FileNotFoundError as e:
        raise EditError(f"{path}: {e}") from e
    except _READ_ERRORS as e:
        raise EditError(f"cannot import {path}: {e}") from e


def read_joints(path: str | Path, offsets: np.ndarray | None = None, skeleton: str | None = None) -> np.ndarray:
    """A motion file → all its joints (F, 22, 3) float32 at 20 fps, where the file puts them (a .npy
    pose (22, 3) is one frame). BVH is retargeted onto `offsets` (22, 3) (default: the shipped
    skeleton; `skeleton` picks a joint map, default detected)."""
    path = Path(path)
    kind = suffix(path)
    if kind not in MOTION_SUFFIXES:
        raise EditError(f"{path}: unknown motion format {kind!r}: it is neither {', '.join(MOTION_SUFFIXES[:-1])} "
                        f"nor {MOTION_SUFFIXES[-1]}; save the motion as one of those")
    if not path.is_file():
        raise EditError(f"{path}: no such file")
    return _npy_joints(path) if kind == ".npy" else _bvh_joints(path, offsets, skeleton)


def read_motion(path: str | Path, offsets: np.ndarray, max_frames: int, start: int = 0, frames: int | None = None,
                skeleton: str | None = None) -> np.ndarray:
    """A motion file → joints (F, 22, 3) float32 in the prior's placement (frame 0's pelvis over the
    origin facing +Z), frames [start, start + frames) at 20 fps; see read_joints, prepare_joints."""
    return prepare_joints(read_joints(path, offsets, skeleton), str(path), max_frames, start, frames)


def prepare_joints(joints: np.ndarray, source: str, max_frames: int, start: int = 0,
                   frames: int | None = None) -> np.ndarray:
    """Joints (F, 22, 3) metres → frames [start, start + frames), checked (finite, a human in metres,
    2..max_frames frames), in the prior's placement (frame 0's pelvis over the origin facing +Z)."""
    joints = np.asarray(joints)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or joints.dtype.kind not in "fiu":
        raise EditError(f"{source}: a motion is joints (F, {NUM_JOINTS}, 3) in metres, got {joints.shape}")
    total = len(joints)
    joints = joints[start : None if frames is None else start + frames]
    if len(joints) < 2:
        raise EditError(f"{source}: {total} frames, and [{start}, {start + (frames or total)}) leaves fewer than 2")
    if len(joints) > max_frames:
        raise EditError(f"{source}: {len(joints)} frames ({len(joints) / 20:.1f} s at 20 fps); the prior takes at "
                        f"most {max_frames}; import a part with start= and frames=")
    joints = _check_joints(joints.astype(np.float32), source)
    return canonicalize(joints, floor=False, sigma=HEADING_SIGMA).astype(np.float32)


# --- export ---------------------------------------------------------------------------------

def export_bvh(path: str | Path, motion: Motion, offsets: np.ndarray, unit: str = "m", exact: bool = True) -> Path:
    """BVH of the 22-joint skeleton `offsets` (22, 3), local rotations by IK, in metres (Blender's
    importer brings it in at true size, Y up) or centimetres.

    exact: every joint also carries position channels (its translation from its parent, per frame),
    so the file reproduces the motion's joint positions even where decoded bones are not exactly the
    skeleton's lengths. exact=False writes rotations only (the root alone translates): the classic
    rig, whose positions are off by the bone-length error (up to ~16 cm at the wrists with the
    shipped prior, measured).
    """
    from dno.motion.bvh import write_bvh
    from dno.motion.skeleton import FPS, JOINT_NAMES, PARENTS, ik

    joints = motion.joints.astype(np.float64)
    rotations = ik(joints, offsets)
    if not exact:
        return write_atomic(path, lambda tmp: write_bvh(tmp, JOINT_NAMES, PARENTS, offsets, joints[:, 0], rotations,
                                                        1.0 / FPS, unit=unit))
    return write_atomic(path, lambda tmp: _write_exact_bvh(tmp, joints, rotations, offsets, unit))


def _write_exact_bvh(path: Path, joints: np.ndarray, rotations: np.ndarray, offsets: np.ndarray, unit: str) -> None:
    """BVH with 6 channels on every joint: translation t_j = G_parent^T (p_j - p_parent) and the local
    rotation (ZYX Euler), so that FK gives back joints (F, 22, 3) exactly."""
    from dno.motion.bvh import write_bvh
    from dno.motion.skeleton import FPS, JOINT_NAMES, PARENTS

    if unit not in ("m", "cm"):
        raise EditError(f"unit must be 'm' or 'cm', got {unit!r}")
    glob = [rotations[:, 0]]
    for j in range(1, len(PARENTS)):
        glob.append(glob[PARENTS[j]] @ rotations[:, j])
    translations = np.stack([joints[:, 0]] + [np.einsum("fji,fj->fi", glob[p], joints[:, j] - joints[:, p])
                                              for j, p in enumerate(PARENTS) if j > 0], axis=1)
    write_bvh(path, JOINT_NAMES, PARENTS, offsets, joints[:, 0], rotations, 1.0 / FPS, unit=unit,
              translations=translations)


def export_npy(path: str | Path, motion: Motion, features: bool = False) -> Path:
    """joints (F, 22, 3) or raw HumanML3D features (F, 263) as .npy."""
    a = motion.features if features else motion.joints

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.save(f, np.asarray(a, np.float32))

    return write_atomic(path, write)


# --- project --------------------------------------------------------------------------------

def prior_id(prior) -> str:
    """A fingerprint of the prior's weights and feature statistics (a latent's meaning depends on them)."""
    h = hashlib.sha256()
    for k, v in sorted(prior.model.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().float().contiguous().numpy().tobytes())
    h.update(prior.mean.numpy().tobytes())
    h.update(prior.std.numpy().tobytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Project:
    """A project file's contents."""

    entries: list[Entry]
    index: int
    prior_id: str
    meta: dict


def _entry_record(e: Entry, name: str) -> dict:
    return {"label": e.label, "seed": e.seed, "serial": e.serial, "z": name, "settings": e.settings.to_dict(),
            "constraints": [c.to_json() for c in e.constraints], "info": e.info}


def save_project(path: str | Path, entries: list[Entry], index: int, prior_fingerprint: str,
                 meta: dict | None = None) -> Path:
    """Write the history atomically (see the module docstring)."""
    records = [_entry_record(e, f"z/{i:04d}.npy") for i, e in enumerate(entries)]
    details = {e.settings.detail.digest: e.settings.detail for e in entries if e.settings.detail is not None}
    doc = {"format": FORMAT, "version": VERSION, "prior_id": prior_fingerprint, "index": index,
           "entries": records, "details": {d: f"detail/{d}.npy" for d in details}, "meta": meta or {}}

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            zf.writestr("project.json", json.dumps(doc, indent=1))
            arrays = [(r["z"], e.z) for r, e in zip(records, entries, strict=True)]
            arrays += [(doc["details"][d], detail.offsets) for d, detail in details.items()]
            for name, array in arrays:
                buf = io.BytesIO()
                np.save(buf, array)
                zf.writestr(name, buf.getvalue())

    return write_atomic(path, write)


def _entry(zf: zipfile.ZipFile, r: dict, details: dict[str, Detail]) -> Entry:
    z = np.load(io.BytesIO(zf.read(r["z"])), allow_pickle=False)
    if z.ndim != 2 or z.shape[1] != FEATURE_DIM or not np.all(np.isfinite(z)):
        raise EditError(f"latent {r['z']} is not a finite (F, {FEATURE_DIM}) array")
    settings = Settings.from_dict(r["settings"], details)
    if settings.detail is not None and settings.detail.frames != len(z):
        raise EditError(f"latent {r['z']} has {len(z)} frames but its detail offsets {settings.detail.frames}")
    return Entry(z.astype(np.float32), tuple(Constraint.from_json(c) for c in r["constraints"]),
                 settings, str(r["label"]), int(r["seed"]), dict(r.get("info", {})), int(r.get("serial", 0)))


def _details(zf: zipfile.ZipFile, names: dict) -> dict[str, Detail]:
    out = {}
    for digest, name in dict(names).items():
        detail = Detail(np.load(io.BytesIO(zf.read(name)), allow_pickle=False))
        if detail.digest != digest:
            raise EditError(f"detail offsets {name} do not match their digest {digest}: the file is damaged")
        out[digest] = detail
    return out


def load_project(path: str | Path) -> Project:
    """Read a project file; an EditError says what is wrong with it."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            doc = json.loads(zf.read("project.json"))
            if doc.get("format") != FORMAT:
                raise EditError(f"{path} is not a DNO Studio project (format {doc.get('format')!r})")
            if int(doc.get("version", 0)) > VERSION:
                raise EditError(f"{path} was written by a newer DNO Studio (version {doc['version']}); update")
            details = _details(zf, doc.get("details", {}))
            entries = [_entry(zf, r, details) for r in doc["entries"]]
    except EditError:
        raise
    except (zipfile.BadZipFile, json.JSONDecodeError, TypeError, *_READ_ERRORS) as e:
        raise EditError(f"cannot open project {path}: {e}; it is damaged or not a .dno file "
                        f"(look for its autosave beside it)") from e
    index = int(doc.get("index", len(entries) - 1))
    if entries and not 0 <= index < len(entries):
        raise EditError(f"cannot open project {path}: history index {index} outside 0..{len(entries) - 1}")
    return Project(entries, index, str(doc.get("prior_id", "")), dict(doc.get("meta", {})))


# --- takes (long takes on their own rig, editing.take_document) -------------------------------

TAKE_SUFFIXES = (".bvh", ".bvh.gz", ".amc", ".amc.gz")


def open_take(path: str | Path, max_frames: int, joint_map=None, force: bool = False):
    """(Take, TakeView) of the motion file `path` when it is edited as a take: an ASF/AMC take, or a
    BVH longer than `max_frames` at 20 fps (or any BVH when `force` / a joint map is given); None
    for a clip the session imports whole."""
    from dno.motion.joint_map import JointMapError
    from dno.motion.skeleton import FPS
    from dno.motion.take import TakeError, read_take, take_view

    path = Path(path)
    name = path.name.lower()
    if not name.endswith(TAKE_SUFFIXES):
        return None
    if not path.is_file():
        raise EditError(f"{path}: no such file")
    try:
        take = read_take(path)
        frames20 = int(take.duration_s * FPS) + 1
        if not (force or joint_map is not None or ".amc" in name or frames20 > max_frames):
            return None
        return take, take_view(take, joint_map)
    except (JointMapError, TakeError) as e:
        raise EditError(str(e)) from e
    except _READ_ERRORS as e:
        raise EditError(f"cannot open {path}: {e}") from e


def export_take(path: str | Path, take, view, original: np.ndarray, edited: np.ndarray) -> Path:
    """The take on its own rig (hierarchy, names, channel order, units, frame time) with the edit
    original → edited t2m joints (F20, 22, 3) applied at its native rate (dno.motion.take_edit)."""
    from dno.motion.take import write_take
    from dno.motion.take_edit import apply_edit

    out = apply_edit(take, original, edited, view=view)
    return write_atomic(path, lambda tmp: write_take(tmp, out))


def export_take_npy(path: str | Path, take, view, original: np.ndarray, edited: np.ndarray) -> Path:
    """Every joint of the edited take on its own rig (F, J, 3) float32, metres, at its native rate, in
    the file's own axes (as `Take.global_positions` gives them)."""
    from dno.motion.take_edit import apply_edit

    out = apply_edit(take, original, edited, view=view)
    positions = out.global_positions() * out.metres_per_unit

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.save(f, positions.astype(np.float32))

    return write_atomic(path, write)
