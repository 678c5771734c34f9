"""Undo history: immutable entries (latent, constraints, settings, label, seed), bounded by bytes.

An entry's latent z (F, 263) is the complete description of its motion under the prior and its
settings (deterministic DDIM); restoring an entry re-decodes it. `History` is a plain value
container with no threads: the session's worker is its only writer.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dno.motion.representation import FEATURE_DIM
from editing.constraints import Constraint
from editing.motion import Detail, Settings, readonly

DEFAULT_LIMIT_BYTES = 256 * 1024 * 1024


@dataclass(frozen=True, eq=False)
class Alternative:
    """One result of a task run for several seeds: what its entry becomes when this one is chosen.
    z (F, 263) float32, read-only; detail: the offsets its motion is shown with (a warped in-between or
    blend), None for none."""

    z: np.ndarray
    seed: int
    label: str
    info: dict = field(default_factory=dict)
    detail: Detail | None = None

    def __post_init__(self):
        object.__setattr__(self, "z", readonly(self.z))


@dataclass(frozen=True, eq=False)
class Entry:
    """One committed state. z (F, 263) float32 read-only; info: how it was made (steps, reason,
    objective_cm, ...), for display only. A task run for several seeds is one entry whose
    `alternatives` are its results, one per seed; `chosen` is the one it shows (`choose`)."""

    z: np.ndarray
    constraints: tuple[Constraint, ...]
    settings: Settings
    label: str
    seed: int = 0
    info: dict = field(default_factory=dict)
    serial: int = 0  # a number unique within a session, for listeners and tests
    alternatives: tuple[Alternative, ...] = ()
    chosen: int = 0

    def __post_init__(self):
        object.__setattr__(self, "z", readonly(self.z))
        if self.z.ndim != 2 or self.z.shape[1] != FEATURE_DIM:
            raise ValueError(f"an entry's latent must be (F, {FEATURE_DIM}), got {self.z.shape}")

    @property
    def frames(self) -> int:
        return int(self.z.shape[0])

    @property
    def nbytes(self) -> int:
        detail = self.settings.detail.offsets.nbytes if self.settings.detail is not None else 0
        others = sum(int(a.z.nbytes) + (a.detail.offsets.nbytes if a.detail is not None else 0)
                     for i, a in enumerate(self.alternatives) if i != self.chosen)
        return int(self.z.nbytes) + others + detail + 512 * (1 + len(self.constraints))  # latents dominate

    def choose(self, index: int, serial: int) -> Entry:
        """This entry showing alternative `index` instead (same constraints, settings but the alternative's
        detail, and alternatives)."""
        alt = self.alternatives[index]
        return replace(self, z=alt.z, settings=replace(self.settings, detail=alt.detail), seed=alt.seed,
                       label=alt.label, info=dict(alt.info), chosen=index, serial=serial)

    def same_state(self, other: Entry) -> bool:
        """Same latent, constraints and settings (label, info and serial aside)."""
        return (self.constraints == other.constraints and self.settings == other.settings
                and self.z.shape == other.z.shape and bool(np.array_equal(self.z, other.z)))


class History:
    """A linear undo history: entries[0..] with a current index; a push after undo drops the redo
    branch. When the entries exceed `limit_bytes`, the oldest are dropped first, never the current."""

    def __init__(self, limit_bytes: int = DEFAULT_LIMIT_BYTES):
        if limit_bytes <= 0:
            raise ValueError(f"limit_bytes must be > 0, got {limit_bytes}")
        self.limit_bytes = limit_bytes
        self.entries: list[Entry] = []
        self.index = -1  # -1: empty
        self.dropped = 0  # entries dropped by the byte limit so far

    @property
    def current(self) -> Entry | None:
        return self.entries[self.index] if self.entries else None

    @property
    def can_undo(self) -> bool:
        return self.index > 0

    @property
    def can_redo(self) -> bool:
        return 0 <= self.index < len(self.entries) - 1

    @property
    def nbytes(self) -> int:
        return sum(e.nbytes for e in self.entries)

    def push(self, entry: Entry) -> None:
        del self.entries[self.index + 1 :]
        self.entries.append(entry)
        self.index = len(self.entries) - 1
        self._trim()

    def replace_current(self, entry: Entry) -> None:
        """Put `entry` in place of the current one (a drag gesture's later commits), dropping any redo."""
        if self.current is None:
            self.push(entry)
            return
        del self.entries[self.index :]
        self.push(entry)

    def undo(self) -> Entry | None:
        """Move back one entry; None (and no change) at the oldest."""
        if not self.can_undo:
            return None
        self.index -= 1
        return self.entries[self.index]

    def redo(self) -> Entry | None:
        """Move forward one entry; None (and no change) at the newest."""
        if not self.can_redo:
            return None
        self.index += 1
        return self.entries[self.index]

    def labels(self) -> list[str]:
        return [e.label for e in self.entries]

    def restore(self, entries: list[Entry], index: int) -> None:
        """Replace the whole history (used when a project file is opened)."""
        if entries and not 0 <= index < len(entries):
            raise ValueError(f"history index {index} is outside 0..{len(entries) - 1}")
        self.entries, self.index = list(entries), (index if entries else -1)
        self._trim()

    def _trim(self) -> None:
        total = self.nbytes
        while total > self.limit_bytes and len(self.entries) > 1:
            victim = 0 if self.index > 0 else 1  # the oldest that is not the current one
            total -= self.entries[victim].nbytes
            del self.entries[victim]
            if victim < self.index:
                self.index -= 1
            self.dropped += 1


def latent_array(z) -> np.ndarray:
    """A latent as float32 numpy (F, 263) from a tensor or array of (F, 263) or (1, F, 263)."""
    a = z.detach().cpu().numpy() if hasattr(z, "detach") else np.asarray(z)
    a = a[0] if a.ndim == 3 and a.shape[0] == 1 else a
    return np.ascontiguousarray(a, dtype=np.float32)
