"""MP4 output: frames of (H, W, 3) uint8 encoded as H.264 with imageio's ffmpeg."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class Mp4Writer:
    """Appends RGB frames (H, W, 3) uint8 to an H.264 MP4 at `fps`; parent folders are created.

    >>> with Mp4Writer("clip.mp4", fps=20) as video:
    ...     video.append(rgb)
    """

    def __init__(self, path: str | Path, fps: float) -> None:
        import imageio.v2 as imageio  # imported here: only video output needs ffmpeg

        self.path, self.fps, self.frames = Path(path), fps, 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # H.264's 4:2:0 chroma needs even sides: imageio pads to a multiple of 2 rather than 16
        self._writer = imageio.get_writer(self.path, fps=fps, codec="libx264", quality=8, macro_block_size=2)

    def append(self, rgb: np.ndarray) -> None:
        self._writer.append_data(rgb)
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
