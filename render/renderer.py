"""Draw a Scene into any moderngl framebuffer: a window's default one or an offscreen one.

One render path for both surfaces. GL objects are created on the first `render` call (so a
Renderer can be built before its context is current) and freed by `release`.

A software rasteriser (Mesa llvmpipe) pays for every pixel of shading and every multisampled
pixel, so work goes only where it shows:
  1. backdrop: sky, ground, grid and fog at one sample per pixel (the grid is smoothed
     analytically), cached while the camera stands still; then soft contact shadows on top;
  2. ghost and onion skins: translucent, soft-edged, one sample per pixel; they are drawn
     behind the character, so they never veil the pose being edited;
  3. foreground: body and obstacles into an MSAA buffer, scissored to their screen rectangle,
     then resolved over the backdrop, handing on the opaque depth;
  4. lines (paths, target lines) and discs (handles, targets), analytically anti-aliased.
The target framebuffer needs a depth buffer and must not itself be multisampled (a window's
default framebuffer qualifies when it is created without MSAA).
"""

from __future__ import annotations

import math

import moderngl
import numpy as np

from render import instances as inst
from render import meshes, shaders
from render.camera import Camera
from render.gpu import BackdropCache, Foreground, InstancedMesh
from render.scene import Scene

_MESH_IN = ("3f 1f 3f", ["in_offset", "in_end", "in_normal"])
_MESH_INST = ("3f 3f 2f 4f/i", ["i_a", "i_b", "i_radius", "i_colour"])
_DISC_INST = ("3f 1f 4f 1f/i", ["i_centre", "i_radius", "i_colour", "i_style"])
_SHADOW_INST = ("4f 2f 1f 1f/i", ["i_ab", "i_height", "i_radius", "i_strength"])
_LINE_INST = ("3f 3f 4f 4f 1f 2f 1f/i", ["i_p0", "i_p1", "i_c0", "i_c1", "i_width", "i_arc", "i_dash"])
_CORNER_IN = ("2f", ["in_corner"])

HANDLE_PULL_M = 0.12      # more than the thickest bone radius at a joint, so handles beat their own bones
OCCLUDED_ALPHA = 0.35     # how strongly a handle hidden by something else still shows through
SHADOW_STRENGTH = 0.6
FOREGROUND_MARGIN_M = 0.15  # more than the thickest radius, for the scissor rectangle
_PREMULTIPLIED_OVER = (moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA, moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA)


class _GL:
    """All GL objects of a Renderer except the size-dependent foreground buffer."""

    def __init__(self, ctx: moderngl.Context) -> None:
        def program(vs: str, fs: str) -> moderngl.Program:
            return ctx.program(vertex_shader=vs, fragment_shader=fs)

        self.mesh_prog = program(shaders.MESH_VS, shaders.MESH_FS)
        self.depth_prog = program(shaders.MESH_VS, shaders.DEPTH_FS)
        self.layer_prog = program(shaders.MESH_VS, shaders.LAYER_FS)
        self.backdrop_prog = program(shaders.BACKDROP_VS, shaders.BACKDROP_FS)
        self.composite_prog = program(shaders.COMPOSITE_VS, shaders.COMPOSITE_FS)
        self.shadow_prog = program(shaders.SHADOW_VS, shaders.SHADOW_FS)
        self.line_prog = program(shaders.LINE_VS, shaders.LINE_FS)
        self.disc_prog = program(shaders.DISC_VS, shaders.DISC_FS)
        self.triangle = ctx.buffer(meshes.fullscreen_triangle().tobytes())
        self.quad = ctx.buffer(meshes.unit_quad().tobytes())
        self.backdrop = ctx.vertex_array(self.backdrop_prog, [(self.triangle, "2f", "in_ndc")])
        self.composite = ctx.vertex_array(self.composite_prog, [(self.quad, "2f", "in_corner")])
        both = {"colour": self.mesh_prog, "depth": self.depth_prog}
        # Triangle setup dominates on llvmpipe, so meshes are coarse and shaded with analytic normals;
        # only the big spheres (head, hands) need a finer outline.
        tessellation = {"bones": (16, 8), "balls": (24, 10), "ghost": (10, 6), "onion": (10, 6)}
        layered = {"colour": self.layer_prog, "depth": self.depth_prog}
        self.meshes = {name: InstancedMesh(ctx, layered if name in ("ghost", "onion") else both,
                                           meshes.capsule_mesh(*seg), _MESH_IN, _MESH_INST)
                       for name, seg in tessellation.items()}
        self.meshes["obstacles"] = InstancedMesh(ctx, both, meshes.cylinder_mesh(), _MESH_IN, _MESH_INST)
        self.shadows = InstancedMesh(ctx, {"colour": self.shadow_prog}, meshes.unit_quad(), _CORNER_IN, _SHADOW_INST)
        self.lines = InstancedMesh(ctx, {"colour": self.line_prog}, meshes.unit_quad(), _CORNER_IN, _LINE_INST)
        self.discs = InstancedMesh(ctx, {"colour": self.disc_prog}, meshes.unit_quad(), _CORNER_IN, _DISC_INST)

    def release(self) -> None:
        for m in (*self.meshes.values(), self.shadows, self.lines, self.discs):
            m.release()
        for obj in (self.backdrop, self.composite, self.triangle, self.quad, self.mesh_prog, self.depth_prog,
                    self.layer_prog, self.backdrop_prog, self.composite_prog, self.shadow_prog, self.line_prog,
                    self.disc_prog):
            obj.release()


def _set(program: moderngl.Program, name: str, value) -> None:
    """Set a uniform if the compiler kept it."""
    if name in program:
        if isinstance(value, np.ndarray):
            program[name].write(value.astype(np.float32).tobytes())
        else:
            program[name].value = value


def _rgb(colour) -> tuple[float, float, float]:
    return (float(colour[0]), float(colour[1]), float(colour[2]))


def _lights(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Key and fill directions (towards the lights). They turn with the camera's yaw but not its
    pitch, so the character is always lit from the viewer's upper left and the sky stays above."""
    back = np.array([math.sin(camera.yaw), 0.0, math.cos(camera.yaw)])
    right = np.array([math.cos(camera.yaw), 0.0, -math.sin(camera.yaw)])
    key = -0.55 * right + np.array([0.0, 1.1, 0.0]) + 0.75 * back
    fill = 0.9 * right + np.array([0.0, 0.25, 0.0]) + 0.45 * back
    return key / np.linalg.norm(key), fill / np.linalg.norm(fill)


class Renderer:
    """Draws Scenes with one moderngl context. Call `release()` before the context goes away.

    samples: MSAA samples for the foreground (clamped to what the context supports).
    """

    def __init__(self, ctx: moderngl.Context, samples: int = 4) -> None:
        self.ctx = ctx
        self.samples = max(1, min(samples, ctx.max_samples))
        self._gl: _GL | None = None
        self._fg: Foreground | None = None
        self._backdrop = BackdropCache()
        self._frame_key: tuple | None = None  # what the frame uniforms were last set for

    @property
    def gl(self) -> _GL:
        if self._gl is None:
            self._gl = _GL(self.ctx)
        return self._gl

    def release(self) -> None:
        for obj in (self._gl, self._fg, self._backdrop):
            if obj is not None:
                obj.release()
        self._gl = self._fg = self._frame_key = None

    def _foreground(self, size: tuple[int, int]) -> Foreground:
        if self._fg is None or self._fg.size != size:
            if self._fg is not None:
                self._fg.release()
            self._fg = Foreground(self.ctx, size, self.samples)
        return self._fg

    def render(self, scene: Scene, framebuffer: moderngl.Framebuffer, size: tuple[int, int] | None = None) -> None:
        """Draw `scene` over the full `size` of `framebuffer` (defaults to the framebuffer's size)."""
        size = (int((size or framebuffer.size)[0]), int((size or framebuffer.size)[1]))
        ctx = self.ctx
        self._set_frame_uniforms(scene, size)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        self._draw_backdrop(scene, framebuffer, size)
        if self._draw_layers(scene, framebuffer):
            self._use(framebuffer, colour=False)  # layers only hide each other: forget their depth
            framebuffer.clear(depth=1.0)
            self._use(framebuffer)
        rect = self._draw_foreground(scene, size)
        self._use(framebuffer, size)
        if rect is not None:
            self._composite(rect, size)
        self._draw_lines(scene, framebuffer)
        self._draw_handles(scene, framebuffer)
        ctx.depth_func = "<"
        ctx.disable(moderngl.BLEND | moderngl.CULL_FACE | moderngl.DEPTH_TEST)

    @staticmethod
    def _use(framebuffer: moderngl.Framebuffer, size: tuple[int, int] | None = None, colour: bool = True,
             depth: bool = True) -> None:
        """Bind with the given write masks; moderngl applies a framebuffer's masks (and its viewport
        and scissor) only when it is bound."""
        if size is not None:
            framebuffer.viewport = (0, 0, *size)
        framebuffer.color_mask, framebuffer.depth_mask = (colour, colour, colour, colour), depth
        framebuffer.use()

    # ---- per-frame state ------------------------------------------------------------------

    def _set_frame_uniforms(self, scene: Scene, size: tuple[int, int]) -> None:
        """The uniforms of the camera, lights, palette and size (the programs keep them: skipped when
        those are the last frame's, as while a drag or a run changes only the pose)."""
        key = (scene.camera, size, scene.palette, scene.show_ground)
        if key == self._frame_key and self._gl is not None:
            return
        self._frame_key = key
        gl, cam, pal = self.gl, scene.camera, scene.palette
        vp = cam.view_projection(size)
        eye = tuple(cam.eye)
        for prog in (gl.mesh_prog, gl.depth_prog, gl.layer_prog, gl.shadow_prog, gl.line_prog, gl.disc_prog):
            _set(prog, "u_view_proj", vp.T.copy())  # GL reads matrices column by column
            _set(prog, "u_eye", eye)
        key, fill = _lights(cam)
        _set(gl.layer_prog, "u_key_dir", tuple(key))
        _set(gl.layer_prog, "u_key_colour", (1.25, 1.12, 0.98))
        _set(gl.layer_prog, "u_sky_ambient", (0.16, 0.19, 0.25))
        m = gl.mesh_prog
        _set(m, "u_key_dir", tuple(key))
        _set(m, "u_fill_dir", tuple(fill))
        _set(m, "u_key_colour", (1.25, 1.12, 0.98))      # warm key from the viewer's upper left
        _set(m, "u_fill_colour", (0.2, 0.26, 0.38))      # cool fill from the right
        _set(m, "u_sky_ambient", (0.16, 0.19, 0.25))     # hemisphere ambient: sky above ...
        _set(m, "u_ground_ambient", (0.07, 0.06, 0.055))  # ... floor bounce below
        b = gl.backdrop_prog
        _set(b, "u_inv_view_proj", np.linalg.inv(vp).T.copy())
        _set(b, "u_eye", eye)
        _set(b, "u_focus", (float(cam.target[0]), float(cam.target[2])))
        _set(b, "u_zenith", _rgb(pal.sky_zenith))
        _set(b, "u_horizon", _rgb(pal.sky_horizon))
        for name in ("ground", "grid", "axis_x", "axis_z"):
            _set(b, f"u_{name}", _rgb(getattr(pal, name)))
        # Fog distances are along the view ray; they scale with the orbit so a close-up keeps its grid.
        _set(b, "u_fog_near", max(8.0, 2.0 * cam.distance))
        _set(b, "u_fog_far", max(40.0, 10.0 * cam.distance))
        _set(b, "u_show_ground", int(scene.show_ground))
        for prog in (gl.line_prog, gl.disc_prog):
            _set(prog, "u_viewport", (float(size[0]), float(size[1])))
        _set(gl.disc_prog, "u_pull", HANDLE_PULL_M)
        _set(gl.shadow_prog, "u_spread", inst.SHADOW_SPREAD)
        _set(gl.shadow_prog, "u_max_height", inst.SHADOW_MAX_HEIGHT)

    def _mesh_uniforms(self, fresnel: float = 0.0, analytic: bool = True) -> None:
        _set(self.gl.mesh_prog, "u_analytic", int(analytic))
        _set(self.gl.mesh_prog, "u_fresnel_alpha", fresnel)
        _set(self.gl.layer_prog, "u_fresnel_alpha", fresnel)

    # ---- 1. backdrop --------------------------------------------------------------------------

    def _backdrop_key(self, scene: Scene, size: tuple[int, int]) -> tuple:
        c = scene.camera
        return (size, tuple(float(x) for x in c.target), c.yaw, c.pitch, c.distance, c.fov_y, c.near, c.far,
                scene.palette, scene.show_ground)

    def _draw_backdrop(self, scene: Scene, framebuffer: moderngl.Framebuffer, size: tuple[int, int]) -> None:
        gl, ctx = self.gl, self.ctx
        key = self._backdrop_key(scene, size)
        cache = self._backdrop.target(ctx, size)
        if self._backdrop.key != key:
            self._use(cache, size)
            gl.backdrop.render(moderngl.TRIANGLES)
            self._backdrop.key = key
        ctx.copy_framebuffer(framebuffer, cache)
        self._use(framebuffer, size, colour=False)
        framebuffer.clear(depth=1.0)
        self._use(framebuffer)
        if not (scene.show_ground and scene.show_shadows):
            return
        figure = scene.resolved_figure
        rows = [inst.obstacle_shadow_instances(scene.obstacles, 0.5 * SHADOW_STRENGTH)]
        if scene.pose is not None:
            rows.append(inst.shadow_instances(scene.pose, scene.parents, figure, SHADOW_STRENGTH))
        if gl.shadows.upload(np.concatenate(rows)):
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = moderngl.ZERO, moderngl.ONE_MINUS_SRC_ALPHA  # multiply by (1 - shadow)
            gl.shadows.draw()
            ctx.disable(moderngl.BLEND)

    # ---- 3. foreground ------------------------------------------------------------------------

    def _upload_foreground(self, scene: Scene) -> np.ndarray:
        """Write the MSAA meshes' instances; returns the points (N, 3) whose screen rectangle they cover."""
        gl, pal, figure = self.gl, scene.palette, scene.resolved_figure
        points = [inst.cylinder_corners(scene.obstacles)]
        empty = np.zeros((0, inst.MESH_FLOATS), np.float32)
        bones, balls = empty, empty
        if scene.pose is not None:
            bones = inst.bone_instances(scene.pose, scene.parents, figure, pal.body)
            balls = inst.ball_instances(scene.pose, figure, pal.body)
            points.append(scene.pose)
        gl.meshes["bones"].upload(bones)
        gl.meshes["balls"].upload(balls)
        gl.meshes["obstacles"].upload(inst.obstacle_instances(scene.obstacles, pal.obstacle))
        return np.concatenate(points)

    def _draw_foreground(self, scene: Scene, size: tuple[int, int]) -> tuple[int, int, int, int] | None:
        points = self._upload_foreground(scene)
        rect = inst.screen_rect(points, scene.camera.view_projection(size), size, FOREGROUND_MARGIN_M)
        if rect is None or rect[2] == 0 or rect[3] == 0:
            return None
        ctx, fg = self.ctx, self._foreground(size)
        fbo = fg.framebuffer
        fbo.scissor = rect
        self._use(fbo, size)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0, viewport=rect)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.depth_func = "<"
        self._mesh_uniforms()
        self.gl.meshes["bones"].draw()
        self.gl.meshes["balls"].draw()
        self._mesh_uniforms(analytic=False)
        self.gl.meshes["obstacles"].draw()
        fbo.scissor = None
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        return rect

    # ---- 4. handles ---------------------------------------------------------------------------

    def _draw_handles(self, scene: Scene, framebuffer: moderngl.Framebuffer) -> None:
        """Faded where something else hides them, then at full strength where they are in front."""
        gl, ctx, pal = self.gl, self.ctx, scene.palette
        rows = [inst.target_instances(scene.targets, 1.4 * scene.handle_px, pal)]
        if scene.handle_states is not None:
            rows.append(inst.handle_instances(scene.pose, scene.handle_states, scene.handle_px, pal))
        if not gl.discs.upload(np.concatenate(rows)):
            return
        ctx.enable(moderngl.BLEND | moderngl.DEPTH_TEST)
        ctx.blend_func = _PREMULTIPLIED_OVER
        self._use(framebuffer, depth=False)
        ctx.depth_func = ">"
        _set(gl.disc_prog, "u_alpha_scale", OCCLUDED_ALPHA)
        gl.discs.draw()
        self._use(framebuffer)
        ctx.depth_func = "<"
        _set(gl.disc_prog, "u_alpha_scale", 1.0)
        gl.discs.draw()
        ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST)

    # ---- 2. translucent layers ----------------------------------------------------------------

    def _draw_layers(self, scene: Scene, framebuffer: moderngl.Framebuffer) -> bool:
        """Ghost, then onion skins; returns whether anything was drawn."""
        gl, figure = self.gl, scene.resolved_figure
        ghost = [scene.ghost] if scene.ghost is not None else []
        drawn = gl.meshes["ghost"].upload(inst.layers_instances(ghost, scene.parents, figure))
        drawn += gl.meshes["onion"].upload(inst.layers_instances(scene.onion_skins, scene.parents, figure))
        if not drawn:
            return False
        self.ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        self.ctx.blend_func = _PREMULTIPLIED_OVER
        self._draw_layer("ghost", framebuffer, prepass=True)
        self._draw_layer("onion", framebuffer, prepass=False)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        return True

    def _draw_layer(self, name: str, framebuffer: moderngl.Framebuffer, prepass: bool) -> None:
        """A translucent layer. With the depth pre-pass, colour lands only where that depth won, so
        overlapping capsules of one pose blend once instead of piling up. Without it (the faint onion
        skins, to halve their cost) each bone still writes depth and is drawn after its parent, so a
        child's start cap, nested inside the parent's end, is hidden; only true overlaps blend twice."""
        layer, ctx = self.gl.meshes[name], self.ctx
        if not layer.count:
            return
        self._mesh_uniforms(fresnel=1.2)
        ctx.depth_func = "<"
        if prepass:
            self._use(framebuffer, colour=False)
            layer.draw("depth")
            self._use(framebuffer, depth=False)
            ctx.depth_func = "<="
        layer.draw("colour")
        self._use(framebuffer)
        ctx.depth_func = "<"

    # ---- 3b. composite, 4. lines -------------------------------------------------------------

    def _composite(self, rect: tuple[int, int, int, int], size: tuple[int, int]) -> None:
        gl, ctx, fg = self.gl, self.ctx, self._fg
        x, y, w, h = rect
        ndc = (2.0 * x / size[0] - 1.0, 2.0 * y / size[1] - 1.0,
               2.0 * (x + w) / size[0] - 1.0, 2.0 * (y + h) / size[1] - 1.0)
        fg.colour.use(0)
        fg.depth.use(1)
        _set(gl.composite_prog, "u_colour", 0)
        _set(gl.composite_prog, "u_depth", 1)
        _set(gl.composite_prog, "u_samples", fg.samples)
        _set(gl.composite_prog, "u_rect", ndc)
        ctx.enable(moderngl.BLEND | moderngl.DEPTH_TEST)
        ctx.depth_func = "1"  # always: the composite only hands the foreground's depth on
        ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
        gl.composite.render(moderngl.TRIANGLES)
        ctx.depth_func = "<"
        ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST)

    def _draw_lines(self, scene: Scene, framebuffer: moderngl.Framebuffer) -> None:
        lines = list(scene.polylines) + inst.target_lines(scene.pose, scene.targets, scene.palette.target)
        if not self.gl.lines.upload(inst.line_instances(lines)):
            return
        ctx = self.ctx
        ctx.enable(moderngl.BLEND | moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        ctx.blend_func = _PREMULTIPLIED_OVER
        self._use(framebuffer, depth=False)
        self.gl.lines.draw()
        self._use(framebuffer)
        ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST)
