"""Autosave after every committed edit, and recovery of sessions that did not close cleanly.

A session autosaves its whole history (the project format of editing.files, atomically) on a
small thread of its own, newest request wins, so the worker never waits for the disk. The file
lives beside the project (`.walk.dno.autosave` for `walk.dno`) or, for an untitled session, in
`autosave_dir()`. A clean `Session.close()` deletes it; one left behind by a process that is no
longer running is a crashed session, which `find_recoverable` lists for the app to offer.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from editing.history import Entry
from editing.motion import EditError

log = logging.getLogger(__name__)
SUFFIX = ".autosave"


def autosave_dir() -> Path:
    """$DNO_STUDIO_AUTOSAVE, else ~/.local/state/dno-studio/autosave."""
    env = os.environ.get("DNO_STUDIO_AUTOSAVE")
    return Path(env) if env else Path.home() / ".local" / "state" / "dno-studio" / "autosave"


def autosave_path(project: Path | None) -> Path:
    """Where a session autosaves: beside its project, or a fresh untitled name in autosave_dir()."""
    if project is not None:
        return project.parent / f".{project.name}{SUFFIX}"
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return autosave_dir() / f"untitled-{stamp}-{os.getpid()}.dno{SUFFIX}"


def _alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


@dataclass(frozen=True)
class Recoverable:
    """An autosave left behind: its file, the project it belongs to (None: untitled), its history labels."""

    path: Path
    project: Path | None
    pid: int
    saved_at: float
    labels: tuple[str, ...]


def read_meta(path: Path) -> dict:
    """The `meta` block of an autosave / project file ({} if unreadable)."""
    try:
        with zipfile.ZipFile(path) as zf:
            doc = json.loads(zf.read("project.json"))
        return {**doc.get("meta", {}), "labels": [e.get("label", "") for e in doc.get("entries", [])]}
    except (OSError, zipfile.BadZipFile, KeyError, json.JSONDecodeError, ValueError):
        return {}


def find_recoverable(*folders: Path) -> list[Recoverable]:
    """Autosaves in `folders` (default: autosave_dir()) whose session process is gone, newest first (an untitled
    one with no history entry holds nothing to recover and is left out)."""
    out = []
    for folder in folders or (autosave_dir(),):
        for path in sorted(Path(folder).glob(f"*{SUFFIX}")) + sorted(Path(folder).glob(f".*{SUFFIX}")):
            meta = read_meta(path)
            pid = int(meta.get("pid", -1))
            if not meta or _alive(pid):  # a running session (this process included) still owns it
                continue
            project = meta.get("project")
            if not meta.get("labels") and not project:  # untitled and no edit committed: nothing to recover
                continue
            out.append(Recoverable(path, Path(project) if project else None, pid, float(meta.get("saved_at", 0.0)),
                                   tuple(meta.get("labels", ()))))
    return sorted(set(out), key=lambda r: -r.saved_at)


def discard(r: Recoverable) -> None:
    """Delete an autosave left behind (the person chose not to recover it); an error if it is still
    owned by a running session."""
    meta = read_meta(r.path)
    if meta and _alive(int(meta.get("pid", -1))):
        raise EditError(f"{r.path} belongs to a running session; close that session instead of discarding it")
    r.path.unlink(missing_ok=True)


def describe(r: Recoverable) -> str:
    """A line telling autosaves apart: the project (or untitled), when it was last saved, its entries and
    the newest of them."""
    when = time.strftime("%d %b %H:%M", time.localtime(r.saved_at)) if r.saved_at > 0 else "unknown time"
    newest = f", last: {r.labels[-1]}" if r.labels else ""
    count = f"{len(r.labels)} {'entry' if len(r.labels) == 1 else 'entries'}"
    return f"{r.project.name if r.project else 'untitled'}, saved {when}: {count}{newest}"


class Saver:
    """A thread that runs the newest pending save; `flush()` waits until none is pending."""

    def __init__(self, name: str = "dno-autosave"):
        self._cv = threading.Condition()
        self._pending: Callable[[], None] | None = None
        self._running = False
        self._stop = False
        self.error: str | None = None
        self.saves = 0
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def request(self, save: Callable[[], None]) -> None:
        with self._cv:
            self._pending = save
            self._cv.notify_all()

    def flush(self, timeout: float | None = None) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while self._pending is not None or self._running:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cv.wait(left)
        return True

    def close(self) -> None:
        self.flush(30.0)
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join(5.0)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stop:
                    self._cv.wait()
                if self._pending is None:
                    return
                save, self._pending, self._running = self._pending, None, True
            try:
                save()
                self.error = None
                self.saves += 1
            except EditError as e:
                self.error = str(e)
                log.error("autosave failed: %s", e)
            finally:
                with self._cv:
                    self._running = False
                    self._cv.notify_all()


class Autosaver:
    """A session's autosave: where it goes (fixed, beside the project, or untitled) and its Saver.
    A session that is given a project later moves its autosave beside it (removing the untitled one)."""

    def __init__(self, fixed: Path | None = None):
        self.fixed, self.file = fixed, None
        self.saver = Saver()

    def request(self, project: Path | None, entries: list[Entry], index: int, prior_id: str, meta: dict) -> None:
        from editing.files import save_project

        self.request_write(project, lambda target: save_project(target, entries, index, prior_id, meta))

    def request_write(self, project: Path | None, write: Callable[[Path], None]) -> None:
        """Queue write(autosave file) (a take project's writer; `request` is a clip history's)."""
        stale = None
        if self.file is None or (self.fixed is None and project is not None and self.file != autosave_path(project)):
            stale, self.file = self.file, self.fixed or autosave_path(project)
            self.file.parent.mkdir(parents=True, exist_ok=True)
        target = self.file

        def save() -> None:
            write(target)
            if stale is not None:
                stale.unlink(missing_ok=True)

        self.saver.request(save)

    def close(self, remove: bool) -> None:
        self.saver.close()
        if remove and self.file is not None:
            self.file.unlink(missing_ok=True)
