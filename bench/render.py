"""Frame time of the full viewport scene, headless: `python -m bench.render [--json OUT]`.

The scene is the busy case of the editor: the character with handles, the ghost of the pre-edit
motion, 6 onion skins, root / target / motion paths, a target and an obstacle, at 1280x720 with
4x MSAA, played frame by frame. A frame is timed from the first GL call to `ctx.finish()`, so it
is what the GPU (here: Mesa llvmpipe on the CPU) really spends; read-back to numpy is timed
separately. The headline figures keep the camera still, as the editor does unless "follow" is
on; `follow_*` figures move the camera every frame (no cached backdrop).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.scenes import full_scene
from render import HeadlessRenderer


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def _time(hr: HeadlessRenderer, scenes: list, frames: int, warmup: int) -> tuple[list[float], list[float], float]:
    """Wall-clock draw times, read-back times (ms) and CPU ms per frame (all threads of this process)."""
    draw_ms: list[float] = []
    read_ms: list[float] = []
    cpu = 0.0
    for i in range(warmup + frames):
        scene = scenes[i % len(scenes)]
        c0, t0 = time.process_time(), time.perf_counter()
        hr.draw(scene)
        hr.ctx.finish()
        t1, c1 = time.perf_counter(), time.process_time()
        hr.target.read_rgb()
        t2 = time.perf_counter()
        if i >= warmup:
            draw_ms.append((t1 - t0) * 1e3)
            read_ms.append((t2 - t1) * 1e3)
            cpu += (c1 - c0) * 1e3
    return draw_ms, read_ms, cpu / frames


def run(size: tuple[int, int] = (1280, 720), samples: int = 4, frames: int = 120, warmup: int = 10) -> dict:
    """Time `frames` renders of the full scene, the pose moving each frame as in playback."""
    load_before = os.getloadavg()
    moving = [full_scene(frame=f) for f in range(8, 52)]
    still = [replace(s, camera=moving[len(moving) // 2].camera) for s in moving]
    with HeadlessRenderer(size, samples=samples) as hr, hr.ctx:
        renderer = str(hr.ctx.info.get("GL_RENDERER", "?"))
        samples_used = hr.renderer.samples
        draw_ms, read_ms, cpu_ms = _time(hr, still, frames, warmup)
        follow_ms, _, follow_cpu = _time(hr, moving, frames // 2, warmup)
    return {
        "median_ms": round(statistics.median(draw_ms), 3),
        "p95_ms": round(_percentile(draw_ms, 95), 3),
        "mean_ms": round(statistics.fmean(draw_ms), 3),
        "min_ms": round(min(draw_ms), 3),
        "cpu_ms_per_frame": round(cpu_ms, 3),
        "readback_median_ms": round(statistics.median(read_ms), 3),
        "follow_median_ms": round(statistics.median(follow_ms), 3),
        "follow_p95_ms": round(_percentile(follow_ms, 95), 3),
        "follow_cpu_ms_per_frame": round(follow_cpu, 3),
        "frames": frames,
        "size": list(size),
        "msaa_samples": samples_used,
        "gl_renderer": renderer,
        "cpu_count": os.cpu_count(),
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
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
