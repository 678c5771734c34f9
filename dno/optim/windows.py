"""Windows of a long take for the prior, and the blend of their edits back into the take.

The prior decodes at most `max_frames` frames (196 at 20 fps); a take is longer. Its 20 fps joints
are cut into windows of that length every half length (`window_grid`), so every frame lies at least
a quarter window inside some window. An edit goes to one window (`pick_window`); what the window's
decoded motion changes (its delta against the motion the window was fitted to) reaches the take
weighted by `blend_weights`: 1 inside, a raised cosine over `ramp` frames at each inner end, so the
change fades in and out with zero slope and frames outside the window keep their bits (`blend`).
`Placement` moves a window between the take's world and the canonical placement the prior works in.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np

from dno.motion.placement import GROUND, HEADING_SIGMA, heading, rotate_y

RAMP_FRAMES = 20  # frames over which a window's change fades into the take (1 s at 20 fps)


def window_grid(frames: int, length: int) -> tuple[tuple[int, int], ...]:
    """(start, stop) of windows of `length` frames, one every length // 2 frames, the last ending at
    `frames`; one window (0, frames) when the take is no longer than `length`."""
    if frames < 2 or length < 4:
        raise ValueError(f"windows need a take of >= 2 frames and a window of >= 4, got {frames} and {length}")
    if frames <= length:
        return ((0, frames),)
    stride = length // 2
    starts = list(range(0, frames - length, stride)) + [frames - length]
    return tuple((s, s + length) for s in dict.fromkeys(starts))


def core(window: tuple[int, int], frames: int, ramp: int = RAMP_FRAMES) -> tuple[int, int]:
    """The frames [first, last) of `window` whose blend weight is 1 (the ramps left out)."""
    start, stop = window
    return (start if start == 0 else start + ramp, stop if stop == frames else stop - ramp)


def pick_window(grid: Sequence[tuple[int, int]], edited: Sequence[int], frames: int, ramp: int = RAMP_FRAMES,
                fitted: Collection[int] = ()) -> int:
    """The window (index into `grid`) an edit of the frames `edited` goes to: a fitted one whose core
    holds them all if there is one, else the one whose centre is nearest their middle. A ValueError
    when no window's core can hold them (the edit spans more than a window)."""
    first, last = int(min(edited)), int(max(edited))
    holds = [i for i, w in enumerate(grid) if core(w, frames, ramp)[0] <= first and last < core(w, frames, ramp)[1]]
    if not holds:
        longest = max(b - a for a, b in (core(w, frames, ramp) for w in grid))
        raise ValueError(f"the edit spans frames {first}..{last}; one edit reaches at most {longest} frames of a long "
                         f"take: split it into several edits")
    done = [i for i in holds if i in fitted]
    middle = (first + last) / 2
    return min(done or holds, key=lambda i: abs((grid[i][0] + grid[i][1]) / 2 - middle))


def blend_weights(window: tuple[int, int], frames: int, ramp: int = RAMP_FRAMES) -> np.ndarray:
    """(stop - start,) float64: 1 inside the window, rising as a raised cosine over its first `ramp`
    frames and falling over its last (not at the take's own first and last frame), never 0 inside."""
    start, stop = window
    w = np.ones(stop - start)
    rise = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, ramp + 1) / (ramp + 1))  # (0, 1), zero slope at both ends
    if start > 0:
        w[:ramp] = rise
    if stop < frames:
        w[len(w) - ramp:] = rise[::-1]
    return w


def blend(base: np.ndarray, layers: Sequence[tuple[int, np.ndarray, np.ndarray]]) -> np.ndarray:
    """base (F, J, 3) plus each layer (start, weights (n,), delta (n, J, 3)) times its weights, as a new
    array of base's dtype; frames no layer reaches with a non-zero delta keep base's exact values."""
    out = np.array(base)
    for start, weights, delta in layers:
        changed = np.flatnonzero(np.abs(delta).max(axis=(1, 2)) > 0)
        rows = start + changed
        out[rows] = (out[rows] + weights[changed, None, None] * delta[changed]).astype(out.dtype)
    return out


@dataclass(frozen=True)
class Placement:
    """A rigid move about +Y: world → local is p ↦ rotate_y(p − origin, −phi). origin (3,) has y = 0."""

    phi: float
    origin: np.ndarray

    @staticmethod
    def canonical(joints: np.ndarray) -> Placement:
        """The placement that puts joints (F, 22, 3) as dno.motion.placement.canonicalize(floor=False,
        sigma=HEADING_SIGMA) does: frame 0's pelvis over the origin, frame 0 facing +Z."""
        phi0 = float(heading(np.asarray(joints, np.float64), HEADING_SIGMA)[0])
        return Placement(phi0, np.asarray(joints[0, 0], np.float64) * np.array(GROUND))

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) → local, float64."""
        return rotate_y(np.asarray(points, np.float64) - self.origin, -self.phi)

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Local points (..., 3) → world, float64."""
        return rotate_y(np.asarray(points, np.float64), self.phi) + self.origin

    def vectors_to_world(self, vectors: np.ndarray) -> np.ndarray:
        """Local displacements (..., 3) → world displacements (rotation only), float64."""
        return rotate_y(np.asarray(vectors, np.float64), self.phi)

    def ground_to_local(self, points: np.ndarray) -> np.ndarray:
        """World ground points (..., 2) as (x, z) → local (x, z)."""
        p = np.asarray(points, np.float64)
        full = np.stack([p[..., 0], np.zeros(p.shape[:-1]), p[..., 1]], -1)
        return self.to_local(full)[..., [0, 2]]

    def ground_to_world(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, np.float64)
        full = np.stack([p[..., 0], np.zeros(p.shape[:-1]), p[..., 1]], -1)
        return self.to_world(full)[..., [0, 2]]
