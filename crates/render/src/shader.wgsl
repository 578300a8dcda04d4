// Parallax stereo renderer: colour, linear depth and ids in one pass per eye.
//
// Outputs (per pixel; `fs_color` writes only the first):
//   0: Rgba8Unorm  lit, procedurally textured colour (rgb; the CPU derives grey from the 8-bit rgb)
//   1: R32Uint     bitcast<u32>(depth along the optical axis, metres)
//   2: R32Uint     (class << 16) | instance

struct Eye {
    // clip <- world
    view_proj: mat4x4<f32>,
    // optical centre (xyz), unused w
    position: vec4<f32>,
    // optical axis (unit, xyz)
    forward: vec4<f32>,
    // unit vector toward the sun (xyz)
    sun: vec4<f32>,
    // ambient (x) and sun (y) light, near plane (z, metres), shadows on (w = 1) or off (0)
    light: vec4<f32>,
    // the sunlight's colour (rgb); the shadow map's texel size in the world (w, metres)
    sun_color: vec4<f32>,
    // shadow-map clip <- world (an orthographic view along the sunlight)
    shadow: mat4x4<f32>,
    // world <- clip, for the sky's view rays
    inverse_view_proj: mat4x4<f32>,
    // the sky's colour at the horizon and straight up (rgb)
    sky_horizon: vec4<f32>,
    sky_zenith: vec4<f32>,
};
@group(0) @binding(0) var<uniform> eye: Eye;
// Whether the pipeline shades with the sun's colour and shadows: a pipeline constant, so that
// a pipeline for a white sun without shadows compiles to the shading it had before them (on
// llvmpipe the shadow lookup's code costs ~2 ms a frame even where it is branched around).
override full_sun: bool = false;
// The sun's depth map (what it sees first along each of its rays), for shadows.
@group(1) @binding(0) var shadow_map: texture_depth_2d;
@group(1) @binding(1) var shadow_sampler: sampler_comparison;
// Baked materials (crates/render/src/materials.rs): one layer a texture, every mip level;
// kind 4 + layer. Pipelines for scenes without them are compiled without the lookup.
override baked: bool = false;
@group(1) @binding(2) var materials: texture_2d_array<f32>;
@group(1) @binding(3) var material_sampler: sampler;

// Vertices arrive already in the world frame (the CPU merges every object into one draw).
struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    // object-fixed metric texture coordinate
    @location(2) tex: vec3<f32>,
    // texture feature size (metres)
    @location(3) feature: f32,
    // albedo (rgb), contrast (a)
    @location(4) color: vec4<f32>,
    // texture kind, seed, packed id, closed solid (1) or not (0)
    @location(5) info: vec4<u32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    // depth along the optical axis: affine in the world position, so interpolation is exact
    @location(0) depth: f32,
    // Lambert lighting of the (flat or smooth) surface: ambient + sun (x), the sun's part (y)
    @location(1) light: vec2<f32>,
    @location(2) tex: vec3<f32>,
    @location(3) @interpolate(flat) feature: f32,
    @location(4) @interpolate(flat) color: vec4<f32>,
    @location(5) @interpolate(flat) info: vec4<u32>,
    // where the surface is looked up in the shadow map: its world position moved off the
    // surface along its normal by 3/4 of a texel, so that it does not shadow itself
    @location(6) shadow_at: vec3<f32>,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = eye.view_proj * vec4<f32>(v.position, 1.0);
    out.depth = dot(v.position - eye.position.xyz, eye.forward.xyz);
    let n = normalize(v.normal);
    let sun = eye.light.y * max(dot(n, eye.sun.xyz), 0.0);
    out.light = vec2<f32>(eye.light.x + sun, sun);
    out.tex = v.tex;
    out.feature = v.feature;
    out.color = v.color;
    out.info = v.info;
    out.shadow_at = v.position + n * (0.75 * eye.sun_color.w);
    return out;
}

// The sun's view for the shadow map: depth only.
@vertex
fn vs_shadow(v: VertexIn) -> @builtin(position) vec4<f32> {
    return eye.shadow * vec4<f32>(v.position, 1.0);
}

// How much of the sun reaches world point `p` (0 in shadow, 1 lit; 2 x 2 texels filtered).
fn sunlit(p: vec3<f32>) -> f32 {
    if (eye.light.w == 0.0) {
        return 1.0;
    }
    let s = eye.shadow * vec4<f32>(p, 1.0);
    let uv = vec2<f32>(0.5 + 0.5 * s.x, 0.5 - 0.5 * s.y);
    if (any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0)) || s.z > 1.0) {
        return 1.0;
    }
    return textureSampleCompareLevel(shadow_map, shadow_sampler, uv, s.z);
}

// A cheap integer hash of a lattice cell: good enough for texture, 6 integer operations.
fn hash(p: vec3<i32>, seed: u32) -> f32 {
    var h = (bitcast<u32>(p.x) * 73856093u) ^ (bitcast<u32>(p.y) * 19349663u) ^ (bitcast<u32>(p.z) * 83492791u) ^ seed;
    h = h * 0x27d4eb2du;
    h = h ^ (h >> 15u);
    return f32(h & 0xffffu) / 65535.0;
}

fn value_noise(q: vec3<f32>, seed: u32) -> f32 {
    let i = vec3<i32>(floor(q));
    let f = fract(q);
    let u = f * f * (3.0 - 2.0 * f);
    let a = mix(hash(i, seed), hash(i + vec3<i32>(1, 0, 0), seed), u.x);
    let b = mix(hash(i + vec3<i32>(0, 1, 0), seed), hash(i + vec3<i32>(1, 1, 0), seed), u.x);
    let c = mix(hash(i + vec3<i32>(0, 0, 1), seed), hash(i + vec3<i32>(1, 0, 1), seed), u.x);
    let d = mix(hash(i + vec3<i32>(0, 1, 1), seed), hash(i + vec3<i32>(1, 1, 1), seed), u.x);
    return mix(mix(a, b, u.y), mix(c, d, u.y), u.z);
}

// Four octaves of value noise from the material's feature size down to 1/11 of it, each
// faded out once its cells shrink below ~2 pixels (band-limited, so both eyes see the same
// pattern instead of aliasing). Contrast is kept at every distance: close up the fine
// octaves carry the texture that block matching needs.
fn texture_noise(q: vec3<f32>, footprint: f32, seed: u32) -> f32 {
    var sum = 0.0;
    var weight = 0.0;
    var freq = 1.0;
    var amp = 1.0;
    for (var o = 0u; o < 4u; o = o + 1u) {
        let cells_per_px = footprint * freq;
        let fade = clamp(2.0 - 3.0 * cells_per_px, 0.0, 1.0);
        if (fade > 0.0) {
            sum = sum + amp * fade * (value_noise(q * freq, seed + o * 7919u) - 0.5);
        }
        weight = weight + amp;
        freq = freq * 2.2;
        amp = amp * 0.75;
    }
    return clamp(0.5 + 2.5 * sum / weight, 0.0, 1.0);
}

struct FragOut {
    @location(0) color: vec4<f32>,
    @location(1) depth: u32,
    @location(2) id: u32,
};

// Colour, depth and ids of one fragment.
fn shade(in: VertexOut, front: bool) -> FragOut {
    let q = in.tex / in.feature;
    let footprint = length(fwidth(q));
    var pattern = 0.5;
    if (in.info.x == 1u) {
        pattern = texture_noise(q, footprint, in.info.y);
    } else if (in.info.x == 2u) {
        let c = vec3<i32>(floor(q));
        pattern = f32((c.x + c.y + c.z) & 1);
    }
    var albedo = clamp(in.color.rgb * (1.0 + in.color.a * 1.6 * (pattern - 0.5)), vec3<f32>(0.0), vec3<f32>(1.0));
    if (in.info.x == 3u) {
        // The calibration target (parallax_scene::TARGET_SQUARES): 10 x 7 squares on the y-z
        // face, the first (top left, seen from the front) black; the material's colour around.
        let c = vec2<i32>(floor(vec2<f32>(q.y, -q.z) + vec2<f32>(5.0, 3.5)));
        let inside = c.x >= 0 && c.x < 10 && c.y >= 0 && c.y < 7;
        albedo = in.color.rgb * select(1.0, f32((c.x + c.y + 1) & 1), inside);
    }
    if (baked) {
        // The object-fixed coordinate on the face's own plane (the axis it does not change
        // along across the pixel is the face's normal), in tiles of `feature` metres, sampled in
        // uniform control flow (`baked` is a constant) so that its gradients choose the mip
        // level; a fragment of a procedural material ignores what it fetched.
        let d = abs(dpdx(in.tex)) + abs(dpdy(in.tex));
        let uv = select(select(in.tex.xy, in.tex.xz, d.y < d.z), in.tex.yz, d.x < d.y && d.x < d.z) / in.feature;
        let t = textureSample(materials, material_sampler, uv, i32(max(in.info.x, 4u) - 4u)).rgb;
        if (in.info.x >= 4u) {
            albedo = clamp(t * in.color.rgb * 2.0, vec3<f32>(0.0), vec3<f32>(1.0));
        }
    }
    // Ambient + sun, less the sun where it is shadowed, in its colour: exactly `in.light.x`
    // for a white sun without shadows.
    var rgb = albedo * in.light.x;
    if (full_sun) {
        rgb = albedo * (in.light.x - in.light.y * (vec3<f32>(1.0) - eye.sun_color.rgb * sunlit(in.shadow_at)));
    }
    var out: FragOut;
    out.color = vec4<f32>(rgb, 1.0);
    out.depth = bitcast<u32>(in.depth);
    out.id = in.info.z;
    // A closed solid (info.w = 1) seen from inside: the near plane has cut away the face in
    // front of the eye, so the solid is nearer than the near plane. Report it so (depth at
    // the near plane, the solid's ids) in a dark unlit colour, not as its far side. (Only
    // solids the near plane may cut are drawn two-sided; the others never show a back face.)
    if (in.info.w == 1u && !front) {
        out.color = vec4<f32>(albedo * 0.05, 1.0);
        out.depth = bitcast<u32>(eye.light.z);
    }
    return out;
}

@fragment
fn fs_main(in: VertexOut, @builtin(front_facing) front: bool) -> FragOut {
    return shade(in, front);
}

// The right eye when its ground truth is not read back: the image alone, one target.
struct ColorOut {
    @location(0) color: vec4<f32>,
};

@fragment
fn fs_color(in: VertexOut, @builtin(front_facing) front: bool) -> ColorOut {
    return ColorOut(shade(in, front).color);
}

// The sky, where nothing was drawn (depth test at the far plane): a gradient from the
// horizon's colour to the zenith's by the view ray's elevation. One triangle covers the view.
struct SkyOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) ndc: vec2<f32>,
};

@vertex
fn vs_sky(@builtin(vertex_index) i: u32) -> SkyOut {
    let xy = vec2<f32>(f32(i32(i & 1u) * 4 - 1), f32(i32(i >> 1u) * 4 - 1));
    return SkyOut(vec4<f32>(xy, 1.0, 1.0), xy);
}

fn sky(ndc: vec2<f32>) -> vec4<f32> {
    let far = eye.inverse_view_proj * vec4<f32>(ndc, 1.0, 1.0);
    let ray = normalize(far.xyz / far.w - eye.position.xyz);
    return vec4<f32>(mix(eye.sky_horizon.rgb, eye.sky_zenith.rgb, clamp(ray.z, 0.0, 1.0)), 1.0);
}

@fragment
fn fs_sky(in: SkyOut) -> FragOut {
    // What the cleared targets hold: no depth (infinity), no ids.
    return FragOut(sky(in.ndc), 0x7f800000u, 0u);
}

@fragment
fn fs_sky_color(in: SkyOut) -> ColorOut {
    return ColorOut(sky(in.ndc));
}
