"""The desktop renderer's shaders, generated for what a scene needs.

Lighting (:data:`LIGHT`): a key, a fill and a sky light, a soft highlight and a cool rim, as a
diffuse multiplier ``mul``, an added ``add`` and MToon's toon ramp ``ramp`` (``linearstep(−1 +
toony, 1 − toony, N·L + shift)``, MToon 1.0's shading without shadows). The surface
(:data:`SURFACE`): the base colour (vertex colour × the material's factor × its texture sampled
through its KHR_texture_transform), cut out below the alpha cutoff; ``base·mul + add`` for a
glTF material, ``mix(shade, base, ramp)`` plus a little of the highlight and rim for an MToon
one (``toon`` = 1).

A plain scene (no texture, no MToon material) computes the whole colour per vertex on the
software path, as before textures came; the others interpolate the parts and finish per pixel.
"""
from __future__ import annotations

MAX_ACTIVE = 64
TEX_WIDTH = 4096

LIGHT = """
// powers as products (a software rasteriser runs this on the CPU)
uniform vec3 key; uniform vec3 fill; uniform float shift; uniform float toony;
void light(vec3 n, vec3 v, out float mul, out vec3 add, out float ramp) {
    vec3 l = normalize(key);
    float nl = dot(n, l);
    float f = max(dot(n, normalize(fill)), 0.0);
    float h = max(dot(n, normalize(l + v)), 0.0);
    h *= h; h *= h; h *= h; h *= h; h *= h;                    // h^32
    float r = 1.0 - max(dot(n, v), 0.0);
    mul = 0.26 + 0.2 * n.y + 0.8 * max(nl, 0.0) + 0.28 * f;
    add = 0.16 * h + (0.22 * r * r * r) * vec3(0.6, 0.7, 0.9);
    ramp = clamp((nl + shift + 1.0 - toony) / max(2.0 - 2.0 * toony, 1e-4), 0.0, 1.0);
}
"""
SURFACE = """
uniform vec4 factor; uniform float cutoff; uniform float toon; uniform vec3 shade_color; uniform float shade_tex;
#ifdef TEXTURED
uniform sampler2D base_tex; uniform mat3 uv_m; in vec2 v_uv;
#endif
vec4 surface(vec3 color, float mul, vec3 add, float ramp) {
    vec4 t = vec4(1.0);
#ifdef TEXTURED
    t = texture(base_tex, (uv_m * vec3(v_uv, 1.0)).xy);
#endif
    vec4 base = vec4(color, 1.0) * factor * t;
    if (base.a < cutoff) discard;
    vec3 lit = base.rgb * mul + add;
    vec3 shade = shade_color * color * mix(vec3(1.0), t.rgb, shade_tex);
    return vec4(mix(lit, mix(shade, base.rgb, ramp) + 0.4 * add, toon), base.a);
}
"""
MORPH = f"""
#define MAX_ACTIVE {MAX_ACTIVE}
uniform sampler2D pos_deltas; uniform sampler2D nrm_deltas;
uniform int n_vertices; uniform int n_active;
uniform int ids[MAX_ACTIVE]; uniform float ws[MAX_ACTIVE];
void morph(inout vec3 p, inout vec3 n) {{
    for (int k = 0; k < n_active; ++k) {{
        int i = ids[k] * n_vertices + gl_VertexID;
        ivec2 at = ivec2(i % {TEX_WIDTH}, i / {TEX_WIDTH});
        p += ws[k] * texelFetch(pos_deltas, at, 0).xyz;
        n += ws[k] * texelFetch(nrm_deltas, at, 0).xyz;
    }}
}}
"""


def shaders(blend: str, shading: str, bones: bool = False, textured: bool = False, toon: bool = False) -> tuple[str, str]:
    """Vertex and fragment shader sources: morphing in the shader (``blend="gpu"``) or not,
    lighting per pixel or per vertex (``shading="vertex"``: a software rasteriser's fragments
    cost CPU; on a mesh as dense as a production head the picture is the same), one model
    matrix or five blended per vertex by its weights (``bones``: body, neck, head, the eyes;
    :mod:`~ez3d.renderer.avatar.vrm_pose`), a base texture (``textured``) and MToon materials
    (``toon``)."""
    head = "#version 330\n" + ("#define TEXTURED\n" if textured else "")
    model = ("uniform mat4 models[5]; in vec4 in_bones;" if bones else "uniform mat4 model;")
    vs = [head, f"uniform mat4 viewproj; {model} uniform vec3 eye;",
          "in vec3 in_pos; in vec3 in_normal; in vec3 in_color;"]
    if textured:
        vs.append("in vec2 in_uv; out vec2 v_uv;")
    if blend == "gpu":
        vs.append(MORPH)
    plain = shading == "vertex" and not (textured or toon)
    if plain:
        vs += [LIGHT, "uniform vec4 factor; out vec3 v_shaded;"]
    elif shading == "vertex":
        vs += [LIGHT, "out vec3 v_color; out float v_mul; out vec3 v_add; out float v_ramp;"]
    else:
        vs.append("out vec3 v_normal; out vec3 v_color; out vec3 v_view;")
    vs.append("void main() {\n    vec3 p = in_pos; vec3 n = in_normal;")
    if textured:
        vs.append("    v_uv = in_uv;")
    if bones:
        vs.append("    vec4 b = in_bones; mat4 model = models[0] * (1.0 - b.x - b.y - b.z - b.w) + models[1] * b.x\n"
                  "        + models[2] * b.y + models[3] * b.z + models[4] * b.w;")
    if blend == "gpu":
        vs.append("    morph(p, n);")
    vs.append("    vec4 world = model * vec4(p, 1.0);\n    gl_Position = viewproj * world;")
    if shading == "vertex":
        vs.append("    vec3 nn = normalize(mat3(model) * n); vec3 v = normalize(eye - world.xyz);\n"
                  "    if (dot(nn, v) < 0.0) nn = -nn;\n    float mul; vec3 add; float ramp;\n"
                  "    light(nn, v, mul, add, ramp);")
        if plain:
            vs.append("    v_shaded = in_color * factor.rgb * mul + add;\n}")
            fs = head + "in vec3 v_shaded; out vec4 f_color;\nvoid main() { f_color = vec4(v_shaded, 1.0); }\n"
        else:
            vs.append("    v_color = in_color; v_mul = mul; v_add = add; v_ramp = ramp;\n}")
            fs = (head + "in vec3 v_color; in float v_mul; in vec3 v_add; in float v_ramp; out vec4 f_color;\n"
                  + SURFACE + "void main() { f_color = surface(v_color, v_mul, v_add, v_ramp); }\n")
    else:
        vs.append("    v_normal = mat3(model) * n; v_color = in_color; v_view = eye - world.xyz;\n}")
        fs = (head + "in vec3 v_normal; in vec3 v_color; in vec3 v_view; out vec4 f_color;\n" + LIGHT + SURFACE +
              "void main() {\n    vec3 n = normalize(v_normal);\n    if (!gl_FrontFacing) n = -n;\n"
              "    float mul; vec3 add; float ramp;\n    light(n, normalize(v_view), mul, add, ramp);\n"
              "    f_color = surface(v_color, mul, add, ramp);\n}\n")
    return "\n".join(vs) + "\n", fs
