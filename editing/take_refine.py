"""Refine a long take (a part of `editing.take_document.TakeDocument`): `tasks.refinement` window by window,
one undo step.

Each window of the take's grid in turn (fitted on first touch, as an edit's) refines what the take showed
over its frames when the refine began (`before`): its document's refine (Document.refine) remakes that
stretch from the prior and puts smooth offsets back onto it (R_k). The take then shows the windows' results
blended by their weights w_k (dno.optim.windows.blend_weights) normalised over every window of the grid:
after window k it has gained (w_k / W)(R_k - before), W = the sum of all windows' weights, so once every
window has run each frame is the weighted mean of the results of the windows reaching it, and a frame no
refined window reaches yet keeps `before` (a cancelled or partial refine fades into it over a ramp). A
window's document adds exactly that share to what it shows (`gain`, `keep`). Refining each window's own
input, not its neighbour's result, keeps an overlap from being refined twice (a smoothed stretch smoothed
again). A window whose motion the prior cannot make comes back smoothed (editing.problems.warp_refine); the
entry's label counts them. Every window's commit joins one entry of the take's undo order; a cancel keeps
the windows refined so far in it (its label says how many), a failed window stops the job where it is (its
error is reported).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dno.optim.windows import blend_weights
from editing.motion import EditConfig, EditError
from editing.problems import SMOOTHED_NOTE
from editing.snapshot import Event
from editing.take_window import Window


@dataclass(eq=False)
class TakeRefine:
    """A refine of the take, running: the windows still to do (grid indices), the ones committed so far."""

    epoch: int
    seed: int
    edit: EditConfig
    pending: list[int]
    total: int
    before: np.ndarray  # (F20, 22, 3) the take's joints when the refine began, what every window refines
    weight: np.ndarray  # (F20,) W: the sum of every grid window's blend weights
    running: Window | None = None
    done: list[Window] = field(default_factory=list)
    smoothed: list[Window] = field(default_factory=list)  # done, but smoothed: the prior cannot make their motion

    def label(self, cancelled: bool = False) -> str:
        """The entry's label: how many windows were refined, how many of them smoothed instead (motion the
        prior cannot make), and whether a cancel stopped it."""
        windows = f"{self.total} window{'s' if self.total != 1 else ''}"
        done = windows if len(self.done) == self.total else f"{len(self.done)} of {windows}"
        smoothed = f", {len(self.smoothed)} smoothed" if self.smoothed else ""
        return f"refine take ({done}{smoothed}{', cancelled' if cancelled else ''})"


class TakeRefineCommands:
    """TakeDocument's refine (it provides grid, windows, motion, active, _fit, _switch, _settings, _order, _pos,
    _publish, snapshot)."""

    _job: TakeRefine | None = None

    def refine(self, epoch: int, seed: int, edit: EditConfig, count: int = 1,
               frames: tuple[int, int] | None = None) -> None:
        """Queue the take's refine: every window of the grid (or those reaching native frames first..last of
        `frames`), one after another (the worker steps them)."""
        if count != 1:
            raise EditError(f"a long take is refined with one seed ({count} asked): set Seeds to 1 (open a clip of "
                            f"the take to compare seeds)")
        windows = list(range(len(self.grid)))
        if frames is not None:
            first, last = (int(f) for f in frames)
            if not 0 <= first <= last < self.native_frames:
                raise EditError(f"refine frames {first}-{last}: the take has frames 0-{self.native_frames - 1}")
            lo, hi = self.grid20.to20(first), self.grid20.to20(last)
            windows = [k for k, (a, b) in enumerate(self.grid) if a <= hi and lo < b]
        self._switch(None)
        weight = np.zeros(self.frames)
        for start, stop in self.grid:
            weight[start:stop] += blend_weights((start, stop), self.frames, self.ramp)
        self._job = TakeRefine(epoch, seed, edit, windows, len(windows), np.array(self.motion.joints), weight)

    def _job_work(self) -> bool:
        """The job wants a step: a window still to refine, or the running window's run."""
        j = self._job
        return j is not None and (bool(j.pending) or (j.running is not None and j.running.doc.has_work()))

    def _job_step(self, epoch: int) -> None:
        """Start the next window's refine (fitting it first if no edit touched it yet); a window whose run ended
        without a commit (it failed: its error is reported) ends the job."""
        j = self._job
        if j.running is not None and j.running not in j.done:
            self._job = None
            return
        k = j.pending.pop(0)
        w = self.windows.get(k)
        if w is None:
            w = self._fit(epoch, k, replace(self._settings(), edit=j.edit))
            if w is None:  # a cancel came during the fit; drop() ends the job
                return
            self.windows[k] = w
        self.active = j.running = w
        before = w.placement.to_local(j.before[w.start:w.stop])  # what the window refines
        gain = 1.0 / j.weight[w.start:w.stop]  # the take gains w (R - before) / W, so the document
        # shows M + (R - before) / W
        keep = np.asarray(w.doc.motion.joints, np.float64) - gain[:, None, None] * before
        w.doc.refine(epoch, j.seed, j.edit, joints=before.astype(np.float32), keep=keep.astype(np.float32),
                     gain=gain.astype(np.float32),
                     label=f"refine frames {self.grid20.to_native(w.start)}-{self.grid20.to_native(w.stop - 1)} "
                           f"(window {j.total - len(j.pending)} of {j.total})")

    def _job_commit(self, w: Window) -> str | None:
        """A window's commit during the job: the take's entry label for it (the first window's commit opens the
        entry, the others join it: `_joins`), or None when the commit is not the job's."""
        j = self._job
        if j is None or w is not j.running:
            return None
        j.done.append(w)
        if w.doc.history.current.info.get("note") == SMOOTHED_NOTE:
            j.smoothed.append(w)
        label = j.label()
        if not j.pending:
            self._job = None
        return label

    def _joins(self, w: Window) -> bool:
        """Whether window w's commit joins the last entry of the order (a running refine's second window on)."""
        j = self._job
        return j is not None and w is j.running and self._holds(j)

    def _holds(self, j: TakeRefine) -> bool:
        """Whether the last entry in effect is job j's (it has committed a window, and nothing came after)."""
        return bool(j.done) and self._pos > 0 and self._order[self._pos - 1][0][-1] is j.done[-1]

    def _job_drop(self, epoch: int) -> None:
        """A cancel: the job ends; the windows refined so far stay, as one entry that says so."""
        j = self._job
        if j is None or j.epoch == epoch:
            return
        self._job = None
        if self._holds(j):
            self._order[self._pos - 1] = (self._order[self._pos - 1][0], j.label(cancelled=True))
            self._publish(Event("cancel", self.snapshot(), f"cancelled the take's refine after {len(j.done)} of "
                                                           f"{j.total} windows (undo removes them)"))
