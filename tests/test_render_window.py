"""The same Renderer draws into a real window's default framebuffer (glfw on a virtual X display)
and produces the picture the headless EGL path produces."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bench.scenes import full_scene
from render import HeadlessRenderer, HeadlessUnavailable

ROOT = Path(__file__).resolve().parent.parent
SIZE = (320, 180)

WINDOW_SCRIPT = textwrap.dedent("""
    import sys
    import glfw
    import moderngl
    import numpy as np
    from PIL import Image
    from render import Renderer
    from bench.scenes import full_scene

    if not glfw.init():
        sys.exit(3)
    glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
    glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
    glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
    glfw.window_hint(glfw.SAMPLES, 0)  # the renderer keeps its own MSAA buffer
    window = glfw.create_window({w}, {h}, "DNO Studio test", None, None)
    if not window:
        sys.exit(3)
    glfw.make_context_current(window)
    ctx = moderngl.create_context()
    screen = ctx.detect_framebuffer()
    renderer = Renderer(ctx)
    renderer.render(full_scene(), screen, ({w}, {h}))
    rgb = np.frombuffer(screen.read(viewport=(0, 0, {w}, {h}), components=3, alignment=1), np.uint8)
    Image.fromarray(rgb.reshape({h}, {w}, 3)[::-1].copy()).save(sys.argv[1])
    renderer.release()
    glfw.terminate()
""")


def test_window_framebuffer_matches_headless(tmp_path):
    if shutil.which("xvfb-run") is None:
        pytest.skip("xvfb-run is not installed, so no window can be opened here")
    try:
        with HeadlessRenderer(SIZE) as hr:
            headless = hr.render(full_scene())
    except HeadlessUnavailable as exc:
        pytest.skip(f"headless OpenGL (EGL) is not available on this machine: {exc}")
    out = tmp_path / "window.png"
    script = WINDOW_SCRIPT.format(w=SIZE[0], h=SIZE[1])
    result = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 640x480x24", sys.executable, "-c", script, str(out)],
                            cwd=ROOT, capture_output=True, text=True, timeout=300)
    if result.returncode == 3:
        pytest.skip(f"glfw could not open an OpenGL 3.3 window on the virtual display: {result.stderr[-300:]}")
    assert result.returncode == 0, result.stderr[-2000:]
    window = np.asarray(Image.open(out).convert("RGB"))
    diff = np.abs(window.astype(int) - headless.astype(int))
    assert diff.mean() < 1.0 and (diff.max(axis=-1) > 48).mean() < 0.001, (diff.mean(), (diff.max(-1) > 48).mean())
