"""The viewport renderer: numpy scene data in, pixels out. Imports no torch and nothing from dno/.

Headless (EGL, no display needed):

    scene = Scene(parents, camera=Camera(), pose=joints[f], figure=mannequin(names, parents),
                  handle_states=states, ghost=PoseLayer(before[f], Palette().ghost), ...)
    with HeadlessRenderer((1280, 720)) as hr:
        save_png("shot.png", hr.render(scene))

In a window (an OpenGL 3.3 core context with a depth buffer and no MSAA of its own; the renderer
keeps its own multisampled buffer), once per frame with the window's context current:

    renderer = Renderer(ctx)                       # GL objects are created on the first render
    renderer.render(scene, ctx.detect_framebuffer(), (width, height))
    ...
    renderer.release()                             # before the context goes away

A drag needs only numpy: `camera.pixel_ray(u, v, size)`, `pick_joint(camera, size, joints, u, v)`,
`ray_camera_plane(camera, ray, joint)` and `ray_ground(ray)`; the camera's `orbit_pixels`,
`pan_pixels`, `zoom`, `follow` and `framing` return new cameras. `render.playback` builds the
Scenes of a played motion.
"""

from render.camera import Camera, Ray
from render.offscreen import HeadlessRenderer, HeadlessUnavailable, OffscreenTarget, create_headless_context, save_png
from render.picking import pick_joint, ray_camera_plane, ray_ground, ray_plane
from render.presets import mannequin
from render.renderer import Renderer
from render.scene import (
    RGBA,
    Figure,
    HandleState,
    Obstacle,
    Palette,
    Polyline,
    PoseLayer,
    Scene,
    TargetMarker,
    hex_rgba,
    motion_path,
    onion_skins,
    root_trajectory,
    target_path,
)
from render.video import Mp4Writer

__all__ = [
    "RGBA", "Camera", "Figure", "HandleState", "HeadlessRenderer", "HeadlessUnavailable", "Mp4Writer", "Obstacle",
    "OffscreenTarget", "Palette", "Polyline", "PoseLayer", "Ray", "Renderer", "Scene", "TargetMarker",
    "create_headless_context", "hex_rgba", "mannequin", "motion_path", "onion_skins", "pick_joint",
    "ray_camera_plane", "ray_ground", "ray_plane", "root_trajectory", "save_png", "target_path",
]
