"""What the editor remembers between runs, in small JSON files in its config folder: the recently
used files (recent.json) and a few preferences (editor.json: the window size, the last folder a
file dialog used). ImGui keeps the panel layout and sizes beside them (imgui.ini, app.window)."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)
LIMIT = 10


def config_dir() -> Path:
    """$DNO_STUDIO_CONFIG, else ~/.config/dno-studio."""
    env = os.environ.get("DNO_STUDIO_CONFIG")
    return Path(env) if env else Path.home() / ".config" / "dno-studio"


def _read(path: Path, default):
    """The JSON value in `path` if it is of `default`'s type, else `default` (missing or broken file)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return default
    return data if isinstance(data, type(default)) else default


def _write(path: Path, data) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1))
    except OSError as e:  # a read-only home must not stop the editor
        log.warning("could not write %s: %s", path, e)


class RecentFiles:
    def __init__(self, path: Path | None = None) -> None:
        self.path = path or config_dir() / "recent.json"
        self.items: list[str] = [str(p) for p in _read(self.path, []) if isinstance(p, str)][:LIMIT]

    def add(self, path: str | Path) -> None:
        p = str(Path(path).resolve())
        self.items = [p] + [q for q in self.items if q != p][: LIMIT - 1]
        _write(self.path, self.items)


class Prefs:
    """Preferences by name ("window": [w, h] logical px, "folder": the last dialog folder), written at once."""

    def __init__(self, path: Path | None = None) -> None:
        self.path = path or config_dir() / "editor.json"
        self.values: dict = _read(self.path, {})

    def get(self, key: str, default=None):
        return self.values.get(key, default)

    def set(self, key: str, value) -> None:
        if self.values.get(key) != value:
            self.values[key] = value
            _write(self.path, self.values)

    def window_size(self) -> tuple[int, int] | None:
        """The remembered window size, if there is a sane one."""
        size = self.get("window")
        ok = isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and 100 <= v <= 16384 for v in size)
        return (size[0], size[1]) if ok else None

    def folder(self) -> Path:
        """The folder the last file dialog was in, if it still exists, else the home folder."""
        folder = self.get("folder")
        if isinstance(folder, str) and Path(folder).is_dir():
            return Path(folder)
        return Path.home()
