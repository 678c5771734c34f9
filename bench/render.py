"""Frame time of the full viewport scene, headless: `python -m bench.render [--json OUT]`.

The scene is the busy case of the editor: the character with handles, the ghost of the pre-edit
motion, 6 onion skins, root / target / motion paths, a target and an obstacle, at 1280x720 with
4x MSAA. A frame is timed from the first GL call to `ctx.finish()`, so it is what the GPU (here:
Mesa llvmpipe on the CPU) really spends; read-back to numpy is timed separately.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from render import HeadlessRenderer
from tests.render_scenes import full_scene, walk


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def run(size: tuple[int, int] = (1280, 720), samples: int = 4, frames: int = 120, warmup: int = 10) -> dict:
    """Time `frames` renders of the full scene, moving the pose each frame as playback would."""
    motion = walk(frames=60)
    scenes = [full_scene(frame=f) for f in range(8, 52)]
    draw_ms: list[float] = []
    read_ms: list[float] = []
    with HeadlessRenderer(size, samples=samples) as hr, hr.ctx:
        for i in range(warmup + frames):
            scene = scenes[i % len(scenes)]
            t0 = time.perf_counter()
            hr.draw(scene)
            hr.ctx.finish()
            t1 = time.perf_counter()
            hr.target.read_rgb()
            t2 = time.perf_counter()
            if i >= warmup:
                draw_ms.append((t1 - t0) * 1e3)
                read_ms.append((t2 - t1) * 1e3)
        renderer = hr.ctx.info.get("GL_RENDERER", "?")
        samples_used = hr.renderer.samples
    del motion
    return {
        "median_ms": round(statistics.median(draw_ms), 3),
        "p95_ms": round(_percentile(draw_ms, 95), 3),
        "mean_ms": round(statistics.fmean(draw_ms), 3),
        "readback_median_ms": round(statistics.median(read_ms), 3),
        "frames": frames,
        "size": list(size),
        "msaa_samples": samples_used,
        "gl_renderer": renderer,
        "cpu_count": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "python": platform.python_version(),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="also write the results to this JSON file")
    parser.add_argument("--size", default="1280x720", help="WIDTHxHEIGHT (default 1280x720)")
    parser.add_argument("--samples", type=int, default=4, help="MSAA samples (default 4)")
    parser.add_argument("--frames", type=int, default=120, help="timed frames (default 120)")
    args = parser.parse_args(argv)
    w, h = (int(x) for x in args.size.lower().split("x"))
    result = run((w, h), args.samples, args.frames)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    return result


if __name__ == "__main__":
    main()
