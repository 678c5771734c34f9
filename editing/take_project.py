"""A take's project file: the source take by path and hash (never a resampled copy), and the history
of every window an edit touched.

A zip (.dno) holding `project.json` (format, prior identity, the take's path, sha256 and joint map,
per window: frames, placement, history index and entry records as editing.files writes them, and
the order of the edits across windows) plus `w<k>/z/NNNN.npy` latents, `w<k>/fitted.npy` (the
window's joints (n, 22, 3) its fit decoded to: the zero of its change) and `detail/<digest>.npy`.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from editing.files import _READ_ERRORS, _details, _entry, _entry_record, write_atomic
from editing.history import Entry
from editing.motion import EditError

FORMAT = "dno-studio-take-project"
VERSION = 2  # 2: an edit of the order may span several windows (a refine of the take); 1: one window each


def file_hash(path: str | Path) -> str:
    """sha256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class WindowRecord:
    """One touched window: frames [start, stop) at 20 fps, placement (phi, origin (3,)), fitted joints
    (n, 22, 3), its history entries and index."""

    index: int
    start: int
    stop: int
    phi: float
    origin: np.ndarray
    fitted: np.ndarray
    entries: list[Entry]
    history_index: int


@dataclass(frozen=True, eq=False)
class TakeProject:
    """A take project's contents. order: the edits in the order made, (the indices of the windows the edit
    committed in, label); pos: how many of them are in effect (the rest are redo)."""

    take_path: Path
    take_hash: str
    joint_map: dict
    windows: list[WindowRecord]
    order: list[tuple[tuple[int, ...], str]]
    pos: int
    prior_id: str
    meta: dict


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(array))
    return buf.getvalue()


def save_take_project(path: str | Path, project: TakeProject) -> Path:
    """Write a take project atomically (see the module docstring)."""
    arrays: dict[str, np.ndarray] = {}
    windows = []
    details = {}
    for w in project.windows:
        records = [_entry_record(e, f"w{w.index}/z/{i:04d}.npy") for i, e in enumerate(w.entries)]
        arrays.update({r["z"]: e.z for r, e in zip(records, w.entries, strict=True)})
        arrays[f"w{w.index}/fitted.npy"] = np.asarray(w.fitted, np.float64)
        details.update({e.settings.detail.digest: e.settings.detail for e in w.entries if e.settings.detail})
        windows.append({"index": w.index, "start": w.start, "stop": w.stop, "phi": w.phi,
                        "origin": [float(v) for v in w.origin], "history_index": w.history_index, "entries": records})
    arrays.update({f"detail/{d}.npy": detail.offsets for d, detail in details.items()})
    doc = {"format": FORMAT, "version": VERSION, "prior_id": project.prior_id,
           "take": {"path": str(project.take_path), "sha256": project.take_hash, "joint_map": project.joint_map},
           "windows": windows, "order": [[list(ks), label] for ks, label in project.order], "pos": project.pos,
           "details": {d: f"detail/{d}.npy" for d in details}, "meta": project.meta,
           "entries": [{"label": label} for _, label in project.order[: project.pos]]}  # what read_meta lists

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            zf.writestr("project.json", json.dumps(doc, indent=1))
            for name, array in arrays.items():
                zf.writestr(name, _npy(array))

    return write_atomic(path, write)


def is_take_project(path: str | Path) -> bool:
    """Whether `path` is a readable take project (False for a clip project or anything else)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return json.loads(zf.read("project.json")).get("format") == FORMAT
    except (zipfile.BadZipFile, json.JSONDecodeError, KeyError, OSError, ValueError):
        return False


def _window(zf: zipfile.ZipFile, r: dict, details: dict) -> WindowRecord:
    entries = [_entry(zf, e, details) for e in r["entries"]]
    fitted = np.load(io.BytesIO(zf.read(f"w{int(r['index'])}/fitted.npy")), allow_pickle=False)
    return WindowRecord(int(r["index"]), int(r["start"]), int(r["stop"]), float(r["phi"]),
                        np.asarray(r["origin"], np.float64), fitted, entries, int(r["history_index"]))


def load_take_project(path: str | Path) -> TakeProject:
    """Read a take project; an EditError says what is wrong with it."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            doc = json.loads(zf.read("project.json"))
            if doc.get("format") != FORMAT or int(doc.get("version", 0)) > VERSION:
                raise EditError(f"{path} is not a take project this DNO Studio reads (format {doc.get('format')!r}, "
                                f"version {doc.get('version')})")
            details = _details(zf, doc.get("details", {}))
            windows = [_window(zf, r, details) for r in doc["windows"]]
        take = doc["take"]
        order = [(_indices(ks), str(label)) for ks, label in doc["order"]]
    except EditError:
        raise
    except (zipfile.BadZipFile, json.JSONDecodeError, TypeError, *_READ_ERRORS) as e:
        raise EditError(f"cannot open take project {path}: {e}; it is damaged (look for its autosave beside it)") from e
    return TakeProject(Path(take["path"]), str(take["sha256"]), dict(take.get("joint_map") or {}), windows, order,
                       int(doc["pos"]), str(doc.get("prior_id", "")), dict(doc.get("meta", {})))


def _indices(ks) -> tuple[int, ...]:
    """An order entry's windows: a list of indices, or (version 1) one index."""
    return tuple(int(k) for k in ks) if isinstance(ks, list) else (int(ks),)


def check_source(project: TakeProject, where: Path) -> None:
    """The take file a project refers to must still be there, unchanged."""
    if not project.take_path.is_file():
        raise EditError(f"{where} edits the take {project.take_path}, which is missing; put it back at that path")
    if file_hash(project.take_path) != project.take_hash:
        raise EditError(f"{where} edits the take {project.take_path}, which has changed since (its sha256 differs); "
                        f"restore the original file, or open the new one as a new take")
