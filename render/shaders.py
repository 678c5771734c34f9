"""GLSL 3.30 sources. Colours arrive in sRGB; lit surfaces are shaded in linear light."""

# Instanced capsules / spheres / cylinders (see render.meshes for the vertex layout).
MESH_VS = """
#version 330
uniform mat4 u_view_proj;
uniform vec3 u_eye;
in vec3 in_offset;
in float in_end;
in vec3 in_normal;
in vec3 i_a;
in vec3 i_b;
in vec2 i_radius;
in vec4 i_colour;
out vec3 v_pos;
out vec3 v_normal;
out vec4 v_colour;
flat out vec3 v_a;
flat out vec3 v_b;
invariant gl_Position;  // the depth pre-pass and the colour pass must agree exactly
void main() {
    vec3 axis = i_b - i_a;
    float len = length(axis);
    vec3 t = len > 1e-6 ? axis / len : vec3(0.0, 1.0, 0.0);
    vec3 helper = abs(t.y) < 0.99 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
    vec3 u = normalize(cross(helper, t));
    mat3 frame = mat3(u, cross(t, u), t);
    float r = mix(i_radius.x, i_radius.y, in_end);
    vec3 pos = mix(i_a, i_b, in_end) + frame * (in_offset * r);
    v_pos = pos;
    v_normal = frame * in_normal;
    v_colour = i_colour;
    v_a = i_a;
    v_b = i_b;
    gl_Position = u_view_proj * vec4(pos, 1.0);
}
"""

MESH_FS = """
#version 330
uniform vec3 u_eye;
uniform vec3 u_key_dir;
uniform vec3 u_fill_dir;
uniform vec3 u_key_colour;
uniform vec3 u_fill_colour;
uniform vec3 u_sky_ambient;
uniform vec3 u_ground_ambient;
uniform int u_analytic;        // 1: normals from the capsule's axis (smooth on a coarse mesh)
uniform float u_fresnel_alpha; // > 0: translucent layers get more opaque at grazing angles
in vec3 v_pos;
in vec3 v_normal;
in vec4 v_colour;
flat in vec3 v_a;
flat in vec3 v_b;
out vec4 f_colour;
void main() {
    vec3 n = v_normal;
    if (u_analytic != 0) {
        vec3 ab = v_b - v_a;
        float t = clamp(dot(v_pos - v_a, ab) / max(dot(ab, ab), 1e-10), 0.0, 1.0);
        n = v_pos - (v_a + t * ab);
    }
    n = normalize(n);
    vec3 v = normalize(u_eye - v_pos);
    float facing = clamp(dot(n, v), 0.0, 1.0);
    // Shading in linear light with gamma 2 (square / square root: cheap on a software rasteriser).
    vec3 albedo = v_colour.rgb * v_colour.rgb;
    vec3 ambient = mix(u_ground_ambient, u_sky_ambient, 0.5 + 0.5 * n.y);
    float occlusion = mix(0.55, 1.0, clamp(v_pos.y * 3.333, 0.0, 1.0));  // the floor blocks the sky
    float key = max(dot(n, u_key_dir), 0.0);
    float fill = max(dot(n, u_fill_dir), 0.0);
    float nh = max(dot(n, normalize(u_key_dir + v)), 0.0);
    float nh4 = nh * nh * nh * nh;
    float nh16 = nh4 * nh4 * nh4 * nh4;
    float spec = key > 0.0 ? nh16 * nh16 * 0.22 : 0.0;
    float grazing = 1.0 - facing;
    float rim = grazing * grazing * grazing * 0.18;
    vec3 lin = albedo * (ambient * occlusion + key * u_key_colour + fill * u_fill_colour)
             + spec * u_key_colour + rim * u_sky_ambient;
    lin = lin / (1.0 + 0.15 * lin);  // gentle shoulder instead of hard clipping
    float alpha = v_colour.a;
    if (u_fresnel_alpha > 0.0) {
        // Translucent layers are drawn without MSAA: denser towards the outline, then a soft
        // fade right at it instead of a stair-stepped edge.
        alpha *= (0.7 + u_fresnel_alpha * grazing * grazing) * clamp(facing * 5.0, 0.0, 1.0);
    }
    f_colour = vec4(sqrt(lin), alpha);
}
"""

# Handles and target markers: camera-facing discs with exact anti-aliasing. The depth is that of
# the centre pulled `u_pull` metres towards the eye, so a handle beats the bones around its joint
# but not a limb that passes in front of it.
DISC_VS = """
#version 330
uniform mat4 u_view_proj;
uniform vec3 u_eye;
uniform vec2 u_viewport;
uniform float u_pull;
in vec2 in_corner;
in vec3 i_centre;
in float i_radius;  // pixels: handles keep their size at any zoom
in vec4 i_colour;
in float i_style;
out vec2 v_px;
flat out vec2 v_centre_px;
flat out float v_radius_px;
flat out vec4 v_colour;
flat out float v_style;
void main() {
    vec4 c = u_view_proj * vec4(i_centre, 1.0);
    vec4 pulled = u_view_proj * vec4(i_centre + normalize(u_eye - i_centre) * u_pull, 1.0);
    if (c.w < 1e-3 || pulled.w < 1e-3) { gl_Position = vec4(2.0, 2.0, 2.0, 1.0); return; }
    vec2 centre = (c.xy / c.w * 0.5 + 0.5) * u_viewport;
    float r = i_radius;
    vec2 px = centre + (in_corner * 2.0 - 1.0) * (r + 1.5);
    v_px = px;
    v_centre_px = centre;
    v_radius_px = r;
    v_colour = i_colour;
    v_style = i_style;
    gl_Position = vec4(px / u_viewport * 2.0 - 1.0, pulled.z / pulled.w, 1.0);
}
"""

DISC_FS = """
#version 330
uniform float u_alpha_scale;  // < 1 for the faded pass where something hides the handle
in vec2 v_px;
flat in vec2 v_centre_px;
flat in float v_radius_px;
flat in vec4 v_colour;
flat in float v_style;
out vec4 f_colour;
void main() {
    float d = length(gl_FragCoord.xy - v_centre_px);
    float r = v_radius_px;
    float coverage = clamp(r - d + 0.5, 0.0, 1.0);
    if (coverage <= 0.0) discard;
    vec3 colour = v_colour.rgb;
    if (v_style < 0.5) {
        // A lit-looking bead: exact colour at the centre, darker towards a thin dark outline.
        float x = min(d / r, 1.0);
        colour *= 0.62 + 0.38 * sqrt(1.0 - x * x);
        colour *= mix(1.0, 0.3, clamp(d - (r - 1.6), 0.0, 1.0));
    } else {
        // A target ring with a dot in the middle.
        float ring = clamp(d - 0.55 * r + 0.5, 0.0, 1.0) + clamp(0.28 * r - d + 0.5, 0.0, 1.0);
        coverage *= clamp(ring, 0.0, 1.0);
        if (coverage <= 0.0) discard;
    }
    f_colour = vec4(colour, v_colour.a * coverage * u_alpha_scale);
}
"""

# Sky and ground in one full-screen pass at one sample per pixel: each pixel's view ray either
# meets the ground plane y = 0 (metre grid, axes, fog towards the horizon) or shows the sky.
BACKDROP_VS = """
#version 330
uniform mat4 u_inv_view_proj;
in vec2 in_ndc;
out vec3 v_world;
void main() {
    vec4 far = u_inv_view_proj * vec4(in_ndc, 1.0, 1.0);
    v_world = far.xyz / far.w;
    gl_Position = vec4(in_ndc, 0.0, 1.0);
}
"""

BACKDROP_FS = """
#version 330
uniform vec3 u_eye;
uniform vec2 u_focus;
uniform vec3 u_zenith;
uniform vec3 u_horizon;
uniform vec3 u_ground;
uniform vec3 u_grid;
uniform vec3 u_axis_x;
uniform vec3 u_axis_z;
uniform float u_fog_near;
uniform float u_fog_far;
uniform int u_show_ground;
in vec3 v_world;
out vec4 f_colour;
// Coverage of 1-pixel-wide lines at integer coordinates; inv_w is 1 / (metres per pixel).
float grid_line(vec2 p, vec2 inv_w, float half_px) {
    vec2 d = abs(fract(p - 0.5) - 0.5) * inv_w;
    return clamp(half_px + 0.5 - min(d.x, d.y), 0.0, 1.0);
}
void main() {
    vec3 dir = v_world - u_eye;  // not normalised: the plane hit p = eye + t dir does not need it
    float t = min(u_eye.y / max(-dir.y, 1e-6), 1e6);
    vec2 p = u_eye.xz + dir.xz * t;
    vec2 w = fwidth(p);
    vec2 inv_w = 1.0 / max(w, vec2(1e-6));  // one division, reused by every line below
    // Lines fade out before they turn to moire, where a pixel spans a good part of a metre.
    float fade = clamp((0.45 - max(w.x, w.y)) * 3.0, 0.0, 1.0);
    vec2 q = p - u_focus;
    vec3 ground = u_ground * (0.8 + 0.35 / (1.0 + dot(q, q) * 0.08));  // a soft pool of light
    ground = mix(ground, u_grid, 0.5 * fade * grid_line(p, inv_w, 0.7));
    vec2 axis = clamp(1.6 - abs(p) * inv_w, 0.0, 1.0);  // x axis where z = 0, z axis where x = 0
    ground = mix(ground, u_axis_x, 0.85 * axis.y);
    ground = mix(ground, u_axis_z, 0.85 * axis.x);
    ground = mix(ground, u_horizon, smoothstep(u_fog_near, u_fog_far, t * length(dir.xz)));
    float up = max(dir.y, 0.0) * inversesqrt(dot(dir, dir));
    vec3 sky = mix(u_horizon, u_zenith, sqrt(up));
    bool hits = u_show_ground != 0 && u_eye.y > 0.0 && dir.y < 0.0;
    f_colour = vec4(hits ? ground : sky, 1.0);
}
"""

# Resolve the foreground's MSAA samples and lay them over the backdrop (premultiplied alpha).
# Opaque foreground pixels also hand their depth on, so paths drawn later hide behind the body.
COMPOSITE_VS = """
#version 330
uniform vec4 u_rect;  // x0, y0, x1, y1 in NDC
in vec2 in_corner;
void main() {
    gl_Position = vec4(mix(u_rect.xy, u_rect.zw, in_corner), 0.0, 1.0);
}
"""

COMPOSITE_FS = """
#version 330
uniform sampler2DMS u_colour;
uniform sampler2DMS u_depth;
uniform int u_samples;
out vec4 f_colour;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 sum = vec4(0.0);
    for (int i = 0; i < u_samples; ++i) {
        sum += texelFetch(u_colour, p, i);
    }
    vec4 c = sum / float(u_samples);
    if (c.a < 0.002) discard;
    f_colour = c;
    // One depth sample is enough for what comes after (lines and handles hiding behind the body).
    gl_FragDepth = c.a > 0.9 ? texelFetch(u_depth, p, 0).r : 1.0;
}
"""

# Ghost and onion skins: faint, so lit more cheaply (no highlight, no fill).
LAYER_FS = """
#version 330
uniform vec3 u_eye;
uniform vec3 u_key_dir;
uniform vec3 u_key_colour;
uniform vec3 u_sky_ambient;
uniform float u_fresnel_alpha;
in vec3 v_pos;
in vec4 v_colour;
flat in vec3 v_a;
flat in vec3 v_b;
out vec4 f_colour;
void main() {
    vec3 ab = v_b - v_a;  // normal from the capsule's axis: smooth even on the coarse mesh
    float t = clamp(dot(v_pos - v_a, ab) / max(dot(ab, ab), 1e-10), 0.0, 1.0);
    vec3 n = normalize(v_pos - (v_a + t * ab));
    float facing = clamp(dot(n, normalize(u_eye - v_pos)), 0.0, 1.0);
    float grazing = 1.0 - facing;
    vec3 lin = v_colour.rgb * v_colour.rgb * (2.0 * u_sky_ambient + max(dot(n, u_key_dir), 0.0) * u_key_colour);
    // Denser towards the outline, then a soft fade right at it instead of a stair-stepped edge.
    float alpha = v_colour.a * (0.7 + u_fresnel_alpha * grazing * grazing) * clamp(facing * 5.0, 0.0, 1.0);
    f_colour = vec4(sqrt(lin), alpha);
}
"""

DEPTH_FS = """
#version 330
out vec4 f_colour;
void main() { f_colour = vec4(0.0); }
"""

# Soft contact shadows: one ground quad per bone, multiplied onto the ground.
SHADOW_VS = """
#version 330
uniform mat4 u_view_proj;
uniform float u_spread;     // metres of widening per metre of height
uniform float u_max_height; // no shadow from this height up
in vec2 in_corner;
in vec4 i_ab;       // a.xz, b.xz
in vec2 i_height;   // height of a and of b above the ground
in float i_radius;
in float i_strength;
out vec2 v_xz;
flat out vec4 v_ab;
flat out vec2 v_height;
flat out float v_radius;
flat out float v_strength;
void main() {
    float reach = 1.5 * (i_radius + u_spread * max(i_height.x, i_height.y));
    vec2 lo = min(i_ab.xy, i_ab.zw) - reach;
    vec2 hi = max(i_ab.xy, i_ab.zw) + reach;
    v_xz = mix(lo, hi, in_corner);
    v_ab = i_ab;
    v_height = i_height;
    v_radius = i_radius;
    v_strength = i_strength;
    gl_Position = u_view_proj * vec4(v_xz.x, 0.0, v_xz.y, 1.0);
}
"""

SHADOW_FS = """
#version 330
uniform float u_spread;
uniform float u_max_height;
in vec2 v_xz;
flat in vec4 v_ab;
flat in vec2 v_height;
flat in float v_radius;
flat in float v_strength;
out vec4 f_colour;
void main() {
    vec2 ab = v_ab.zw - v_ab.xy;
    float t = clamp(dot(v_xz - v_ab.xy, ab) / max(dot(ab, ab), 1e-8), 0.0, 1.0);
    vec2 d = v_xz - (v_ab.xy + t * ab);
    float h = max(mix(v_height.x, v_height.y, t), 0.0);
    float reach = 1.5 * (v_radius + u_spread * h);
    float x = clamp(dot(d, d) / (reach * reach), 0.0, 1.0);
    float falloff = (1.0 - x) * (1.0 - x);  // a smooth bump that reaches zero at `reach`
    float fade = 1.0 - clamp(h / u_max_height, 0.0, 1.0);  // higher bones cast fainter shadows
    float s = v_strength * falloff * fade * fade;
    if (s < 0.003) discard;
    f_colour = vec4(0.0, 0.0, 0.0, s);
}
"""

# Screen-space-width lines with round caps; a zero-length segment is a dot.
LINE_VS = """
#version 330
uniform mat4 u_view_proj;
uniform vec2 u_viewport;
in vec2 in_corner;   // x: 0 at p0, 1 at p1; y: 0 or 1 across
in vec3 i_p0;
in vec3 i_p1;
in vec4 i_c0;
in vec4 i_c1;
in float i_width;
in vec2 i_arc;
in float i_dash;
out vec4 v_colour;
out float v_arc;
flat out vec2 v_s0;
flat out vec2 v_s1;
flat out float v_half;
flat out float v_dash;
void main() {
    vec4 c0 = u_view_proj * vec4(i_p0, 1.0);
    vec4 c1 = u_view_proj * vec4(i_p1, 1.0);
    const float near_w = 1e-3;  // clip the segment at the eye plane before dividing by w
    if (c0.w < near_w && c1.w < near_w) { gl_Position = vec4(2.0, 2.0, 2.0, 1.0); return; }
    if (c0.w < near_w) c0 = mix(c0, c1, (near_w - c0.w) / (c1.w - c0.w));
    if (c1.w < near_w) c1 = mix(c1, c0, (near_w - c1.w) / (c0.w - c1.w));
    vec2 s0 = (c0.xy / c0.w * 0.5 + 0.5) * u_viewport;
    vec2 s1 = (c1.xy / c1.w * 0.5 + 0.5) * u_viewport;
    vec2 d = s1 - s0;
    float len = length(d);
    vec2 dir = len > 1e-4 ? d / len : vec2(1.0, 0.0);
    vec2 perp = vec2(-dir.y, dir.x);
    float half_w = 0.5 * i_width + 1.0;
    vec4 c = in_corner.x < 0.5 ? c0 : c1;
    vec2 s = (in_corner.x < 0.5 ? s0 : s1) + dir * (in_corner.x * 2.0 - 1.0) * half_w
           + perp * (in_corner.y * 2.0 - 1.0) * half_w;
    float z = c.z / c.w - 2e-4;  // nudge towards the eye so lines on surfaces stay visible
    gl_Position = vec4((s / u_viewport * 2.0 - 1.0) * c.w, z * c.w, c.w);
    v_colour = in_corner.x < 0.5 ? i_c0 : i_c1;
    v_arc = in_corner.x < 0.5 ? i_arc.x : i_arc.y;
    v_s0 = s0;
    v_s1 = s1;
    v_half = 0.5 * i_width;
    v_dash = i_dash;
}
"""

LINE_FS = """
#version 330
in vec4 v_colour;
in float v_arc;
flat in vec2 v_s0;
flat in vec2 v_s1;
flat in float v_half;
flat in float v_dash;
out vec4 f_colour;
void main() {
    vec2 p = gl_FragCoord.xy;
    vec2 ab = v_s1 - v_s0;
    float t = clamp(dot(p - v_s0, ab) / max(dot(ab, ab), 1e-6), 0.0, 1.0);
    float d = length(p - (v_s0 + t * ab));
    float coverage = clamp(v_half - d + 0.5, 0.0, 1.0);
    if (v_dash > 0.0 && fract(v_arc / v_dash) > 0.55) discard;
    if (coverage <= 0.0) discard;
    f_colour = vec4(v_colour.rgb, v_colour.a * coverage);
}
"""
