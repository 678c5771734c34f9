"""Recently used files, kept in a small JSON file in the editor's config folder."""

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


class RecentFiles:
    def __init__(self, path: Path | None = None) -> None:
        self.path = path or config_dir() / "recent.json"
        self.items: list[str] = []
        try:
            data = json.loads(self.path.read_text())
            self.items = [str(p) for p in data if isinstance(p, str)][:LIMIT]
        except (OSError, ValueError):
            self.items = []

    def add(self, path: str | Path) -> None:
        p = str(Path(path).resolve())
        self.items = [p] + [q for q in self.items if q != p][: LIMIT - 1]
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text(json.dumps(self.items, indent=1))
        except OSError as e:  # a read-only home must not stop the editor
            log.warning("could not write %s: %s", self.path, e)
