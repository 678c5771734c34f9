"""The session's whole-motion task commands (a part of `editing.session.Session`): generate,
in-between, blend, complete, refine, choosing an alternative, imports and latents. Like every
Session command they check their arguments here and queue the work on the document."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from editing import files
from editing.history import latent_array
from editing.motion import EditError, Settings, joint_index

if TYPE_CHECKING:
    from collections.abc import Sequence


class TaskCommands:
    """Whole-motion commands of `Session` (it provides _settings, _submit, _doc, _reader, _import_file, prior)."""

    # Each task takes `count`: run it for the seeds seed .. seed + count - 1, one after another, and
    # commit one history entry whose alternatives are their results (it shows the last; `choose`).

    def generate(self, seed: int = 0, frames: int = 120, content: str | None = None, style: str | None = None,
                 count: int = 1) -> None:
        """A new motion sampled from the prior (optionally labelled)."""
        settings = replace(self._settings, content=content, style=style)
        self._submit("task", "generate", lambda e: self._doc.generate(e, seed, frames, settings, count))

    def inbetween(self, start: np.ndarray | None = None, end: np.ndarray | None = None, frames: int | None = None,
                  seed: int = 0, count: int = 1) -> None:
        """A new motion from pose `start` (22, 3) to pose `end` over `frames` (defaults: the current motion's)."""
        edit = self._settings.edit
        self._submit("task", "in-between", lambda e: self._doc.inbetween(e, start, end, frames, seed, edit, count))

    def blend(self, other: str | Path | np.ndarray, window: int = 10, seed: int = 0, count: int = 1) -> None:
        """The current motion followed by `other` (a motion file or joints (F, 22, 3)), blended over `window` frames."""
        edit = self._settings.edit
        joints = self._reader(other) if isinstance(other, (str, Path)) else np.asarray(other, np.float32)
        self._submit("task", "blend", lambda e: self._doc.blend(e, joints, window, seed, edit, count))

    def complete(self, joints: Sequence[str | int], seed: int = 0, count: int = 1) -> None:
        """A new motion that keeps only `joints` of the current one (every frame) and fills in the rest."""
        idx = tuple(sorted({joint_index(j) for j in joints}))
        edit = self._settings.edit
        self._submit("task", "complete", lambda e: self._doc.complete(e, idx, seed, edit, count))

    def refine(self, seed: int = 0, count: int = 1, frames: tuple[int, int] | None = None) -> None:
        """Clean up a noisy motion (e.g. a jittery import): the prior remakes it with planted feet
        (`tasks.refinement`'s configuration), then smooth offsets put it back where the motion is; a motion
        the prior cannot make comes back smoothed (its entry's note says so). On a long take, every window
        in turn (one seed), as one undo step (editing.take_refine); frames (first, last), the file's own
        frame numbers: only the windows reaching them."""
        edit = self._settings.edit
        if frames is None:
            self._submit("task", "refine", lambda e: self._doc.refine(e, seed, edit, count))
            return
        if not self.is_take:
            raise EditError("refine(frames=...) picks the windows of a long take; a clip is refined whole")
        self._submit("task", "refine", lambda e: self._doc.refine(e, seed, edit, count, frames=tuple(frames)))

    def choose(self, index: int) -> None:
        """Show alternative `index` of the current entry (`snapshot().alternatives`, a task run for several
        seeds) in its place: no new undo step; undo goes back to before the task."""
        self._submit("commit", f"choose alternative {index}", lambda e: self._doc.choose(e, int(index)))

    def import_motion(self, source: str | Path | np.ndarray, start: int = 0, frames: int | None = None,
                      skeleton: str | None = None, label: str | None = None) -> None:
        """Import frames [start, start + frames) of a .bvh / .bvh.gz / .npy file, or of joints (F, 22, 3)
        metres, as a new history entry: DDIM inversion, then a DNO fit streamed like an edit."""
        settings = self._settings
        if isinstance(source, np.ndarray):
            label = label or "import joints"
            joints = files.prepare_joints(source, label, self.prior.model.cfg.max_frames, start, frames)
        else:
            label = label or f"import {Path(source).name}"
            joints = self._reader(source, start, frames, skeleton)
            if start == 0 and frames is None and skeleton is None:  # a long take opens as a take (in place)
                self._submit("import", label, lambda e: self._import_file(e, Path(source), joints, label, settings))
                return
        self._submit("import", label, lambda e: self._doc.import_joints(e, joints, label, settings))

    def load_latent(self, z, label: str = "latent", settings: Settings | None = None) -> None:
        """Make latent z (F, 263) the current motion (a new entry)."""
        z, settings = latent_array(z), settings or self._settings
        self._submit("task", label, lambda e: self._doc.load_latent(e, z, label, settings))
