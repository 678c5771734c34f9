"""`Motion`: a decoded motion as an immutable bundle of arrays (the value every layer above shows)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dno.motion.representation import FEATURE_DIM
from dno.motion.skeleton import FPS, NUM_JOINTS


def readonly(a: np.ndarray, dtype=np.float32) -> np.ndarray:
    """A read-only copy of `a` as `dtype`."""
    out = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Motion:
    """A decoded motion: joints (F, 22, 3) float32 metres, Y up, 20 fps, and the raw HumanML3D
    features (F, 263) float32 it was recovered from. Both read-only."""

    joints: np.ndarray
    features: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "joints", readonly(self.joints))
        object.__setattr__(self, "features", readonly(self.features))
        f = len(self.joints)
        if self.joints.shape != (f, NUM_JOINTS, 3) or self.features.shape != (f, FEATURE_DIM):
            raise ValueError(f"Motion needs joints (F, {NUM_JOINTS}, 3) and features (F, {FEATURE_DIM}) with the "
                             f"same F, got {self.joints.shape} and {self.features.shape}")

    @property
    def frames(self) -> int:
        return len(self.joints)

    @property
    def seconds(self) -> float:
        return self.frames / FPS
