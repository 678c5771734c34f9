"""The viewport renderer: numpy scene data in, pixels out. Imports no torch and nothing from dno/.

    scene = Scene(parents, camera=Camera(), pose=joints[f], handle_states=states, ...)
    with HeadlessRenderer((1280, 720)) as hr:
        save_png("shot.png", hr.render(scene))

In a window, `Renderer(ctx).render(scene, ctx.detect_framebuffer())` draws the same picture.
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

__all__ = [
    "RGBA", "Camera", "Figure", "HandleState", "HeadlessRenderer", "HeadlessUnavailable", "Obstacle",
    "OffscreenTarget", "Palette", "Polyline", "PoseLayer", "Ray", "Renderer", "Scene", "TargetMarker",
    "create_headless_context", "hex_rgba", "mannequin", "motion_path", "onion_skins", "pick_joint",
    "ray_camera_plane", "ray_ground", "ray_plane", "root_trajectory", "save_png", "target_path",
]
