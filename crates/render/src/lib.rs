//! # parallax-render — the sensor: offscreen wgpu rendering of the stereo rig
//!
//! Owns the stereo rig's imaging (a [`RigModel`]: the rig as it physically is, which it
//! images through, and as calibrated, whose intrinsics and baseline it stamps on the frame)
//! and a headless wgpu renderer that draws both eyes and reads back, per eye, an RGB8 image and
//! exact ground truth: linear depth along the optical axis, instance id and semantic class
//! per pixel. Output: [`StereoFrame`].
//!
//! Must not: know about physics, detection or control; it draws what it is given
//! ([`DrawItem`]s and a robot pose) and nothing else. No randomness: procedural textures
//! are hashed from the object's own seed.
//!
//! Conventions: camera (optical) frame is OpenCV's — x right, y down, z forward; pixel
//! `(u, v)` has its centre at integer coordinates, so a point projects to
//! `u = fx·X/Z + cx`. The ideal rig's cameras are parallel and identical, so the pair is
//! rectified by construction: a point at depth Z has disparity `u_left − u_right = fx·B/Z`.
//! A real rig's (`[sensor]`) are not: a lens with distortion is imaged through a wide pinhole
//! of the same focal length remapped to the lens (ground truth through the same map, labels
//! and depth from the nearest pixel), eyes rotated against each other are rendered so, and
//! [`exposure`] composes a frame that takes time (rolling shutter, exposure, eye skew) from
//! renders at sub-frame instants. The frame is raw then: the detector rectifies it.
//!
//! Light: a directional sun (direction, intensity, colour) with Lambert shading over an
//! ambient term, under a flat or gradient sky; with `[light] shadows` the sun's depth map is
//! rendered first each frame (an orthographic view along the sunlight fitted to both eyes'
//! views out to `shadow_distance_m`, the ground left out as it shadows nothing) and each
//! pixel looks itself up in it, 2 × 2 texels filtered. A scene without shadows or a coloured
//! sun is drawn by pipelines compiled without them (the shader's `full_sun` constant).
//!
//! Materials: procedural (flat, value noise, checker, a calibration target: computed per
//! fragment, hashed from each object's seed) or baked ([`materials`]: asphalt, grass, gravel,
//! lane markings — one mipmapped texture array sampled with trilinear, anisotropic filtering);
//! pipelines for scenes without baked materials are compiled without their lookup.
//!
//! Backends: Vulkan when a Vulkan driver is present, else OpenGL (EGL; Mesa llvmpipe works
//! with nothing installed). `PARALLAX_BACKEND=gl|vulkan` or [`Backend`] forces one.

pub mod exposure;
pub mod materials;

use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Quat, Vec3};
use parallax_scene::surface::{Form, MeshData, Unit, Vertex};
use parallax_scene::{Light, Scene, Sensor, Texture, class};
use parallax_types::{Intrinsics, Remap, Rig, RigModel, StereoFrame, luma};
use rayon::prelude::*;
use std::fmt;
use std::ops::Range;

/// The `[sensor]` image effects on both images of `frame`: exposure gain, then Gaussian
/// pixel noise drawn from `rng` (the run's sensor stream), grey levels recomputed from the
/// noisy colour. Ground truth (depth, ids) stays exact. A no-op for a perfect sensor.
pub fn expose(frame: &mut StereoFrame, sensor: &Sensor, rng: &mut impl rand::Rng) {
    if sensor.noise_sd == 0.0 && sensor.exposure == 1.0 {
        return;
    }
    let gain = sensor.exposure as f32;
    let noise = rand_distr::Normal::new(0.0f32, sensor.noise_sd as f32).expect("validated: sd >= 0");
    for image in [&mut frame.left, &mut frame.right] {
        for (px, grey) in image.rgb.chunks_exact_mut(3).zip(image.grey.iter_mut()) {
            for c in px.iter_mut() {
                *c = (*c as f32 * gain + rng.sample(noise)).round().clamp(0.0, 255.0) as u8;
            }
            *grey = luma(px);
        }
    }
}

/// Which mesh a [`DrawItem`] draws: a unit mesh of [`parallax_scene::surface`] stretched to
/// `scale` (a capsule's `scale.z` is its total height, `scale.x` its diameter), or a scene's
/// own triangles (already in metres; `scale` is 1), flat-shaded.
#[derive(Debug, Clone, PartialEq)]
pub enum Mesh {
    Unit(Unit),
    Triangles(std::sync::Arc<parallax_scene::TriMesh>),
}

/// One object to draw: a scaled mesh with a material and ids.
#[derive(Debug, Clone, PartialEq)]
pub struct DrawItem {
    pub mesh: Mesh,
    pub position: Vec3,
    pub rotation: Quat,
    /// Size of the object (m) along its own axes.
    pub scale: Vec3,
    pub material: parallax_scene::Material,
    /// Texture hash seed.
    pub seed: u32,
    pub instance: u16,
    pub class: u8,
}

impl DrawItem {
    /// The ground of `scene`: a 2 km square around the origin, a plane or, with terrain, its
    /// grid's triangles in a flat surround ([`parallax_scene::terrain::Terrain::mesh`]).
    pub fn ground(scene: &Scene) -> DrawItem {
        let side = 2.0 * parallax_scene::terrain::GROUND_HALF_SIZE;
        let (mesh, scale) = match &scene.ground.terrain {
            None => (Mesh::Unit(Unit::Plane), Vec3::new(side, side, 1.0)),
            Some(t) => (Mesh::Triangles(t.mesh()), Vec3::ONE),
        };
        DrawItem {
            mesh,
            position: Vec3::ZERO,
            rotation: Quat::IDENTITY,
            scale,
            material: scene.ground.material,
            seed: (scene.seed as u32).wrapping_mul(2654435761),
            instance: 0,
            class: class::GROUND,
        }
    }

    /// Obstacle `index` of `scene`, centred at `position` with `rotation`.
    pub fn obstacle(scene: &Scene, index: usize, position: Vec3, rotation: Quat) -> DrawItem {
        let o = &scene.obstacles[index];
        let (mesh, scale) = match o.form() {
            Form::Unit { unit, size } => (Mesh::Unit(unit), size),
            Form::Triangles(m) => (Mesh::Triangles(m), [1.0; 3]),
        };
        DrawItem {
            mesh,
            position,
            rotation,
            scale: Vec3::new(scale[0] as f32, scale[1] as f32, scale[2] as f32),
            material: o.material,
            seed: (scene.seed as u32).wrapping_mul(2654435761) ^ (index as u32 + 1).wrapping_mul(40503),
            instance: index as u16 + 1,
            class: o.class(),
        }
    }
}

impl DrawItem {
    /// A vertex of the item's mesh in its own frame (m), and its (unnormalised) normal.
    fn local(&self, v: &Vertex) -> (Vec3, Vec3) {
        match self.mesh {
            Mesh::Unit(unit) => {
                let (p, n) = unit.place(self.scale.to_array(), v);
                (Vec3::from(p), Vec3::from(n))
            }
            Mesh::Triangles(_) => (Vec3::from(v.position), Vec3::from(v.normal)),
        }
    }

    /// Whether the item is drawn with both faces: a scene mesh (it may be open), or a closed
    /// solid within `reach` of one of the `eyes`, whose near plane may cut it (its inside
    /// faces then show, and report the solid at the near plane). Every other solid is drawn
    /// with its back faces culled, so no sliver of its far side shows past its silhouette.
    fn two_sided(&self, eyes: &[Vec3], reach: f32) -> bool {
        match self.mesh {
            Mesh::Triangles(_) => true,
            Mesh::Unit(unit) => {
                unit.closed()
                    && eyes.iter().any(|&e| {
                        let local = self.rotation.inverse() * (e - self.position);
                        (local.abs() - self.scale / 2.0).max_element() <= reach
                    })
            }
        }
    }

    /// The item's surface as drawn: its triangles in the world frame (m).
    pub fn triangles(&self) -> Vec<[Vec3; 3]> {
        let m = match &self.mesh {
            Mesh::Unit(unit) => unit.mesh(),
            Mesh::Triangles(t) => MeshData::flat_shaded(t),
        };
        let world = |i: &u32| self.rotation * self.local(&m.vertices[*i as usize]).0 + self.position;
        m.indices.chunks_exact(3).map(|t| [world(&t[0]), world(&t[1]), world(&t[2])]).collect()
    }
}

/// Graphics backend choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// `PARALLAX_BACKEND` if set, else Vulkan if a driver is present, else GL.
    #[default]
    Auto,
    Gl,
    Vulkan,
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(Backend::Auto),
            "gl" | "gles" | "opengl" => Ok(Backend::Gl),
            "vulkan" | "vk" => Ok(Backend::Vulkan),
            _ => Err(format!("unknown backend `{s}`: use auto, gl or vulkan")),
        }
    }
}

/// The renderer could not start.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderError(pub String);
impl fmt::Display for RenderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for RenderError {}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct EyeUniform {
    view_proj: [[f32; 4]; 4],
    position: [f32; 4],
    forward: [f32; 4],
    sun: [f32; 4],
    light: [f32; 4],
    sun_color: [f32; 4],
    shadow: [[f32; 4]; 4],
    inverse_view_proj: [[f32; 4]; 4],
    sky_horizon: [f32; 4],
    sky_zenith: [f32; 4],
}

/// A vertex in the world frame with its object's material: every object goes into one
/// vertex buffer and one draw per eye (on llvmpipe each extra draw costs ~0.4 ms).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct WorldVertex {
    position: [f32; 3],
    normal: [f32; 3],
    tex: [f32; 3],
    feature: f32,
    color: [f32; 4],
    info: [u32; 4],
}

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const ID_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const NEAR: f32 = 0.05;
const FAR: f32 = 1000.0;
/// Texels across the sun's square shadow map.
const SHADOW_TEXELS: u32 = 1024;
/// How far toward the sun, beyond what the cameras see, the shadow map still takes in
/// objects that cast shadows into the view (m).
const SHADOW_CASTERS_M: f32 = 200.0;

struct EyeTargets {
    color: wgpu::Texture,
    depth: wgpu::Texture,
    id: wgpu::Texture,
    zbuffer: wgpu::TextureView,
    uniform: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
}

/// A headless stereo renderer for one rig size. Reuse it across frames: it keeps its
/// targets and readback buffer.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    /// Colour, depth and ids (`fs_main`), and colour alone (`fs_color`) for an eye whose
    /// truth is not read back, `[back faces culled, two-sided][all targets, colour alone]`,
    /// per set of the shader's constants `[full_sun + 2·baked]`: without either built with the
    /// renderer, the others when a scene first asks for the sun's colour and shadows or for
    /// baked materials.
    pipelines: [Option<[[wgpu::RenderPipeline; 2]; 2]>; 4],
    shader: wgpu::ShaderModule,
    layout: wgpu::PipelineLayout,
    /// The sky gradient where nothing was drawn: `[all targets, colour alone]`.
    sky: [wgpu::RenderPipeline; 2],
    /// The sun's depth map for shadows (depth only, from [`sun_view`]).
    shadow_pipeline: wgpu::RenderPipeline,
    shadow_map: wgpu::TextureView,
    /// The shadow map and its comparison sampler, as the colour passes read them.
    shadow_group: wgpu::BindGroup,
    /// The unit meshes, in [`Unit::ALL`]'s order.
    meshes: Vec<MeshData>,
    /// Flat-shaded scene meshes, built once per mesh (the Arc keeps the key alive).
    scene_meshes: Vec<(std::sync::Arc<parallax_scene::TriMesh>, MeshData)>,
    eyes: [EyeTargets; 2],
    bind_layout: wgpu::BindGroupLayout,
    /// The wide pinhole a distorted rig is rendered through, and the remap to its lens.
    wide: Option<Wide>,
    /// What a frame over time ([`exposure`]) is composed in, reused.
    composition: exposure::Composition,
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    vertex_data: Vec<WorldVertex>,
    index_data: Vec<u32>,
    /// Indices of the items drawn with back faces culled (the first ones in `index_data`).
    culled_indices: u32,
    /// The ground's indices (the plane: the last culled ones; terrain: the last of all): the sun's pass
    /// leaves it out, as it shadows nothing.
    ground_indices: Range<u32>,
    readback: wgpu::Buffer,
    /// Read back the right eye's depth and ids too ([`Renderer::read_right_truth`]).
    right_truth: bool,
    padded_row: u32,
    /// The size of the images it gives.
    width: u32,
    height: u32,
    /// The size of its render targets: the images', or a distorted rig's wide pinhole.
    target: (u32, u32),
    adapter_info: String,
}

/// A distorted rig's imaging: a pinhole with the rig's focal length, wide enough to hold
/// every ray the lens takes in, rendered and then remapped pixel by pixel to the lens.
struct Wide {
    /// The rig it was built for.
    rig: Rig,
    /// The wide pinhole (the rig with these intrinsics and no distortion).
    pinhole: Rig,
    /// Per image pixel, where its ray lands in the wide image as read back (rows
    /// [`padded_row`] apart; none where no ray of the lens reaches it, e.g. beyond the fold of
    /// a k1 < 0 lens).
    map: Remap,
    /// Per image row, the wide rows its pixels are resampled from (none: no ray reaches it).
    sources: Vec<Option<Range<usize>>>,
}

impl Wide {
    /// Most pixels a wide image may have across, against the rig's.
    const MAX_SCALE: f64 = 3.0;

    fn new(rig: &Rig) -> Wide {
        let k = rig.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let rays: Vec<Option<(f64, f64)>> = (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as f64, (i / w) as f64);
                rig.lens.distortion.undistort((u - k.cx as f64) / k.fx as f64, (v - k.cy as f64) / k.fy as f64)
            })
            .collect();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for &(x, y) in rays.iter().flatten() {
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x), hi[1].max(y)];
        }
        // Symmetric limits where the lens takes in more than a wide image may hold.
        let fs = [k.fx as f64, k.fy as f64];
        let limit = [w, h].map(|n| Wide::MAX_SCALE * n as f64);
        for a in 0..2 {
            let half = (limit[a] - 4.0) / 2.0 / fs[a];
            lo[a] = lo[a].max(-half);
            hi[a] = hi[a].min(half);
        }
        let size = [0, 1].map(|a| ((hi[a] - lo[a]) * fs[a]).ceil() as u32 + 3);
        let centre = [0, 1].map(|a| (1.0 - lo[a] * fs[a]) as f32);
        let mut pinhole = *rig;
        pinhole.lens.distortion = parallax_types::Distortion::None;
        pinhole.intrinsics = Intrinsics { width: size[0], height: size[1], cx: centre[0], cy: centre[1], ..k };
        let pitch = padded_row(size[0]) as usize / 4;
        let map = Remap::new(w * h, (size[0] as usize, size[1] as usize), pitch, |i| match rays[i] {
            Some((x, y)) if (lo[0]..=hi[0]).contains(&x) && (lo[1]..=hi[1]).contains(&y) => {
                Some((fs[0] * x + centre[0] as f64, fs[1] * y + centre[1] as f64))
            }
            _ => None,
        });
        let sources = (0..h).map(|r| map.source_rows(r * w..(r + 1) * w)).collect();
        Wide { rig: *rig, pinhole, map, sources }
    }

    /// The wide rows that image rows `rows` are resampled from (a row at least).
    fn source_rows(&self, rows: Range<usize>) -> Range<usize> {
        let spans = self.sources[rows].iter().flatten();
        spans.cloned().reduce(|a, b| a.start.min(b.start)..a.end.max(b.end)).unwrap_or(0..1)
    }

    /// The wide render, as read back, remapped into `frame`'s images (the right's truth only
    /// if the planes hold it): colour bilinear, depth, ids and classes from the nearest wide
    /// pixel.
    fn remap(&self, planes: &Planes, rows: Range<usize>, frame: &mut StereoFrame) {
        let w = self.rig.intrinsics.width as usize;
        let px = rows.start * w..rows.end * w;
        let images = [&mut frame.left, &mut frame.right].into_iter().enumerate();
        for (e, dst) in images.filter(|&(e, _)| planes.eyes[e]) {
            // In bands of rows, over the cores.
            let band = 32 * w;
            let (map, colour) = (&self.map, planes.plane(e, 0));
            dst.rgb[3 * px.start..3 * px.end]
                .par_chunks_mut(3 * band)
                .zip(dst.grey[px.clone()].par_chunks_mut(band))
                .enumerate()
                .for_each(|(k, (rgb, grey))| map.rgb::<4>(colour, px.start + k * band, rgb, grey));
            if !planes.truth(e) {
                continue;
            }
            let (depth, ids) = (planes.depth(e), planes.ids(e));
            let truth = |j: usize| (depth[j], (ids[j] & 0xffff) as u16, (ids[j] >> 16) as u8);
            let bands = dst.depth[px.clone()]
                .par_chunks_mut(band)
                .zip(dst.instance[px.clone()].par_chunks_mut(band))
                .zip(dst.class[px.clone()].par_chunks_mut(band));
            bands.enumerate().for_each(|(k, ((depth, instance), class))| {
                map.truth(truth, px.start + k * band, None, depth, instance, class)
            });
        }
    }
}

/// The colour passes' targets: colour, depth and ids (the first alone: colour only).
const ALL_TARGETS: [Option<wgpu::ColorTargetState>; 3] =
    [target(COLOR_FORMAT), target(DEPTH_FORMAT), target(ID_FORMAT)];

const fn target(format: wgpu::TextureFormat) -> Option<wgpu::ColorTargetState> {
    Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL })
}

const VERTEX_ATTRIBUTES: [wgpu::VertexAttribute; 6] = wgpu::vertex_attr_array![
    0 => Float32x3, 1 => Float32x3, 2 => Float32x3, 3 => Float32, 4 => Float32x4, 5 => Uint32x4
];

/// How [`WorldVertex`]es lie in the vertex buffer.
fn vertex_layout() -> wgpu::VertexBufferLayout<'static> {
    wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<WorldVertex>() as u64,
        step_mode: wgpu::VertexStepMode::Vertex,
        attributes: &VERTEX_ATTRIBUTES,
    }
}

/// The colour passes' pipelines, `[back faces culled, two-sided][all targets, colour alone]`,
/// with the sun's colour and shadows (`full_sun`) or without, with baked materials
/// ([`materials`]) or without.
fn colour_pipelines(
    device: &wgpu::Device,
    shader: &wgpu::ShaderModule,
    layout: &wgpu::PipelineLayout,
    full_sun: bool,
    baked: bool,
) -> [[wgpu::RenderPipeline; 2]; 2] {
    let constants = [("full_sun", full_sun as u32 as f64), ("baked", baked as u32 as f64)];
    let options = wgpu::PipelineCompilationOptions { constants: &constants, ..Default::default() };
    let pipeline = |entry_point: &str, targets: &[Option<wgpu::ColorTargetState>], cull_mode| {
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(entry_point),
            layout: Some(layout),
            vertex: wgpu::VertexState {
                module: shader,
                entry_point: Some("vs_main"),
                compilation_options: options.clone(),
                buffers: &[Some(vertex_layout())],
            },
            primitive: wgpu::PrimitiveState { cull_mode, ..Default::default() },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: wgpu::TextureFormat::Depth32Float,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: shader,
                entry_point: Some(entry_point),
                compilation_options: options.clone(),
                targets,
            }),
            multiview_mask: None,
            cache: None,
        })
    };
    [Some(wgpu::Face::Back), None]
        .map(|cull| [pipeline("fs_main", &ALL_TARGETS, cull), pipeline("fs_color", &ALL_TARGETS[..1], cull)])
}

/// A target row's bytes in the readback buffer: 4 a pixel, padded to 256.
fn padded_row(width: u32) -> u32 {
    (width * 4).div_ceil(256) * 256
}

/// A draw's planes as read back: per eye colour (RGBA8), depth (f32) and ids
/// (instance | class << 16), rows [`padded_row`] bytes apart; the right eye's truth only if
/// it was drawn.
struct Planes<'a> {
    data: &'a [u8],
    /// The eyes drawn.
    eyes: [bool; 2],
    /// Bytes a row.
    row: usize,
    width: usize,
    height: usize,
}

impl Planes<'_> {
    /// Eye `eye`'s plane `k` (0 colour, 1 depth, 2 ids).
    fn plane(&self, eye: usize, k: usize) -> &[u8] {
        let n = self.row * self.height;
        &self.data[(eye * 3 + k) * n..(eye * 3 + k + 1) * n]
    }

    /// Whether eye `eye`'s depth and ids were read back.
    fn truth(&self, eye: usize) -> bool {
        self.eyes[eye] && self.data.len() >= (eye * 3 + 3) * self.row * self.height
    }

    fn depth(&self, eye: usize) -> &[f32] {
        bytemuck::cast_slice(self.plane(eye, 1))
    }

    fn ids(&self, eye: usize) -> &[u32] {
        bytemuck::cast_slice(self.plane(eye, 2))
    }

    /// Rows `rows` of the planes as those of `frame`'s images (of the planes' size).
    fn copy_to(&self, rows: Range<usize>, frame: &mut StereoFrame) {
        let (w, row) = (self.width, self.row);
        let (bytes, px) = (rows.start * row..rows.end * row, rows.start * w..rows.end * w);
        let images = [&mut frame.left, &mut frame.right].into_iter().enumerate();
        for (e, image) in images.filter(|&(e, _)| self.eyes[e]) {
            for ((src, rgb), grey) in self.plane(e, 0)[bytes.clone()]
                .chunks_exact(row)
                .zip(image.rgb[3 * px.start..3 * px.end].chunks_exact_mut(w * 3))
                .zip(image.grey[px.clone()].chunks_exact_mut(w))
            {
                for ((dst, g), px) in rgb.chunks_exact_mut(3).zip(grey).zip(src[..w * 4].chunks_exact(4)) {
                    dst.copy_from_slice(&px[..3]);
                    *g = luma(dst);
                }
            }
            if !self.truth(e) {
                continue;
            }
            // The depth target holds each f32's bits: a plain copy.
            for (src, depth) in
                self.plane(e, 1)[bytes.clone()].chunks_exact(row).zip(image.depth[px.clone()].chunks_exact_mut(w))
            {
                bytemuck::cast_slice_mut::<f32, u8>(depth).copy_from_slice(&src[..w * 4]);
            }
            let ids_rows =
                image.instance[px.clone()].chunks_exact_mut(w).zip(image.class[px.clone()].chunks_exact_mut(w));
            for (src, (instance, class)) in self.plane(e, 2)[bytes.clone()].chunks_exact(row).zip(ids_rows) {
                let ids: &[u32] = bytemuck::cast_slice(&src[..w * 4]);
                for ((i, c), id) in instance.iter_mut().zip(class.iter_mut()).zip(ids) {
                    *i = (id & 0xffff) as u16;
                    *c = (id >> 16) as u8;
                }
            }
        }
    }
}

const HELP: &str = "no usable graphics adapter: install Mesa's EGL/GL drivers \
(`apt-get install libegl1 libgl1-mesa-dri`) or a Vulkan driver (`apt-get install mesa-vulkan-drivers libvulkan1`), \
or pick another with PARALLAX_BACKEND=gl|vulkan";

impl Renderer {
    /// Starts a renderer for `width × height` images on the chosen backend.
    pub fn new(width: u32, height: u32, backend: Backend) -> Result<Renderer, RenderError> {
        let backend = match (backend, std::env::var("PARALLAX_BACKEND")) {
            (Backend::Auto, Ok(v)) => v.parse().map_err(|e| RenderError(format!("PARALLAX_BACKEND: {e}")))?,
            (b, _) => b,
        };
        let tries: &[wgpu::Backends] = match backend {
            Backend::Auto => &[wgpu::Backends::VULKAN, wgpu::Backends::GL],
            Backend::Gl => &[wgpu::Backends::GL],
            Backend::Vulkan => &[wgpu::Backends::VULKAN],
        };
        let mut failures = Vec::new();
        for &backends in tries {
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = backends;
            let instance = wgpu::Instance::new(desc);
            let options = wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: None,
                apply_limit_buckets: false,
            };
            match pollster::block_on(instance.request_adapter(&options)) {
                Ok(adapter) => return Renderer::with_adapter(adapter, width, height),
                Err(e) => failures.push(format!("{backends:?}: {e}")),
            }
        }
        Err(RenderError(format!("{HELP} (tried {})", failures.join("; "))))
    }

    fn with_adapter(adapter: wgpu::Adapter, width: u32, height: u32) -> Result<Renderer, RenderError> {
        let info = adapter.get_info();
        let adapter_info = format!("{} ({:?})", info.name, info.backend);
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("parallax"),
            required_features: wgpu::Features::empty(),
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| RenderError(format!("{HELP}: cannot open device on {adapter_info}: {e}")))?;

        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("parallax shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("eye"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let shadow_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("shadow map"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Depth,
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Comparison),
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2Array,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 3,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("parallax"),
            bind_group_layouts: &[Some(&bind_layout), Some(&shadow_layout)],
            immediate_size: 0,
        });
        let sun_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("sun"),
            bind_group_layouts: &[Some(&bind_layout)],
            immediate_size: 0,
        });
        let pipelines = [Some(colour_pipelines(&device, &shader, &layout, false, false)), None, None, None];
        let all = ALL_TARGETS;
        let vertex_buffers = [Some(vertex_layout())];
        // Drawn last, at the far plane: only where the depth buffer is still clear.
        let sky = [("fs_sky", &all[..]), ("fs_sky_color", &all[..1])].map(|(entry_point, targets)| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(entry_point),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some("vs_sky"),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: Default::default(),
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: wgpu::TextureFormat::Depth32Float,
                    depth_write_enabled: Some(false),
                    depth_compare: Some(wgpu::CompareFunction::LessEqual),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(entry_point),
                    compilation_options: Default::default(),
                    targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        });
        let shadow_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("sun"),
            layout: Some(&sun_layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs_shadow"),
                compilation_options: Default::default(),
                buffers: &vertex_buffers,
            },
            primitive: Default::default(),
            depth_stencil: Some(wgpu::DepthStencilState {
                format: wgpu::TextureFormat::Depth32Float,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                // Surfaces at a grazing angle to the sun need more: the normal offset (shader).
                bias: wgpu::DepthBiasState { constant: 2, slope_scale: 2.0, clamp: 0.0 },
            }),
            multisample: Default::default(),
            fragment: None,
            multiview_mask: None,
            cache: None,
        });
        let shadow_map = device
            .create_texture(&wgpu::TextureDescriptor {
                label: Some("shadow map"),
                size: wgpu::Extent3d { width: SHADOW_TEXELS, height: SHADOW_TEXELS, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Depth32Float,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            })
            .create_view(&Default::default());
        // 2 × 2 texels compared and filtered: shadow edges without stair steps.
        let shadow_sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("shadow map"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            compare: Some(wgpu::CompareFunction::LessEqual),
            ..Default::default()
        });
        // Anisotropic filtering on a GPU; a software rasterizer runs it per sample (measured on
        // llvmpipe: 4× or 16× took a frame with baked ground from 1.1× to 14× the noise's).
        let anisotropic = info.device_type != wgpu::DeviceType::Cpu;
        let (baked, baked_sampler) = materials::upload(&device, &queue, anisotropic);
        let shadow_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("shadow map, baked materials"),
            layout: &shadow_layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&shadow_map) },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&shadow_sampler) },
                wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::TextureView(&baked) },
                wgpu::BindGroupEntry { binding: 3, resource: wgpu::BindingResource::Sampler(&baked_sampler) },
            ],
        });

        let meshes = Unit::ALL.map(Unit::mesh).to_vec();

        let (eyes, readback, padded_row) = Self::targets(&device, &bind_layout, width, height);
        let vertices = Self::buffer(&device, wgpu::BufferUsages::VERTEX, 1 << 20);
        let indices = Self::buffer(&device, wgpu::BufferUsages::INDEX, 1 << 18);
        Ok(Renderer {
            device,
            queue,
            pipelines,
            shader,
            layout,
            sky,
            shadow_pipeline,
            shadow_map,
            shadow_group,
            meshes,
            scene_meshes: Vec::new(),
            eyes,
            bind_layout,
            wide: None,
            composition: Default::default(),
            vertices,
            indices,
            vertex_data: Vec::new(),
            index_data: Vec::new(),
            culled_indices: 0,
            ground_indices: 0..0,
            readback,
            right_truth: true,
            padded_row,
            width,
            height,
            target: (width, height),
            adapter_info,
        })
    }

    /// Both eyes' render targets for `width × height` images, and the readback buffer for
    /// their six planes (rows padded to 256 bytes).
    fn targets(
        device: &wgpu::Device,
        bind_layout: &wgpu::BindGroupLayout,
        width: u32,
        height: u32,
    ) -> ([EyeTargets; 2], wgpu::Buffer, u32) {
        let size = wgpu::Extent3d { width, height, depth_or_array_layers: 1 };
        let texture = |format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let out_usage = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let eyes = [0, 1].map(|_| {
            let uniform = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("eye"),
                size: std::mem::size_of::<EyeUniform>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("eye"),
                layout: bind_layout,
                entries: &[wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }],
            });
            EyeTargets {
                color: texture(COLOR_FORMAT, out_usage),
                depth: texture(DEPTH_FORMAT, out_usage),
                id: texture(ID_FORMAT, out_usage),
                zbuffer: texture(wgpu::TextureFormat::Depth32Float, wgpu::TextureUsages::RENDER_ATTACHMENT)
                    .create_view(&Default::default()),
                uniform,
                bind_group,
            }
        });
        let padded_row = padded_row(width);
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded_row as u64 * height as u64 * 6,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        (eyes, readback, padded_row)
    }

    /// Makes the render targets `width × height` if they are not.
    fn ensure_targets(&mut self, width: u32, height: u32) {
        if self.target != (width, height) {
            (self.eyes, self.readback, self.padded_row) = Self::targets(&self.device, &self.bind_layout, width, height);
            self.target = (width, height);
        }
    }

    fn buffer(device: &wgpu::Device, usage: wgpu::BufferUsages, size: u64) -> wgpu::Buffer {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size,
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// Merges every item into the world-frame vertex and index buffers; the first `culled`
    /// items are the ones drawn with back faces culled.
    fn upload(&mut self, items: &[&DrawItem], culled: usize) {
        self.vertex_data.clear();
        self.index_data.clear();
        // Meshes no item holds any more (an earlier scene's) are forgotten.
        self.scene_meshes.retain(|(k, _)| std::sync::Arc::strong_count(k) > 1);
        self.culled_indices = 0;
        self.ground_indices = 0..0;
        for (k, item) in items.iter().enumerate() {
            if k == culled {
                self.culled_indices = self.index_data.len() as u32;
            }
            if let Mesh::Triangles(t) = &item.mesh
                && !self.scene_meshes.iter().any(|(k, _)| std::sync::Arc::ptr_eq(k, t))
            {
                self.scene_meshes.push((t.clone(), MeshData::flat_shaded(t)));
            }
            let m = match &item.mesh {
                Mesh::Triangles(t) => {
                    &self.scene_meshes.iter().find(|(k, _)| std::sync::Arc::ptr_eq(k, t)).expect("just built").1
                }
                Mesh::Unit(unit) => {
                    &self.meshes[Unit::ALL.iter().position(|k| k == unit).expect("every unit mesh is built")]
                }
            };
            let base = self.vertex_data.len() as u32;
            let mat = &item.material;
            let kind = match mat.texture {
                Texture::None => 0,
                Texture::Noise => 1,
                Texture::Checker => 2,
                Texture::Target => 3,
                baked => 4 + materials::layer(baked).expect("every other texture is baked"),
            };
            let color = [mat.color[0] as f32, mat.color[1] as f32, mat.color[2] as f32, mat.contrast as f32];
            // Closed solids are drawn from outside unless the near plane cuts them (shader).
            let closed = matches!(item.mesh, Mesh::Unit(unit) if unit.closed()) as u32;
            let info = [kind, item.seed, ((item.class as u32) << 16) | item.instance as u32, closed];
            // A mesh file's own colours, per triangle (its flat-shaded vertices come in threes).
            let own = match &item.mesh {
                Mesh::Triangles(t) if !t.colors.is_empty() => &t.colors[..],
                _ => &[],
            };
            self.vertex_data.extend(m.vertices.iter().enumerate().map(|(k, v)| {
                let (local, normal) = item.local(v);
                WorldVertex {
                    position: (item.rotation * local + item.position).to_array(),
                    normal: (item.rotation * normal).to_array(),
                    tex: local.to_array(),
                    feature: mat.scale as f32,
                    color: own.get(k / 3).map_or(color, |c| [c[0], c[1], c[2], color[3]]),
                    info,
                }
            }));
            let start = self.index_data.len() as u32;
            self.index_data.extend(m.indices.iter().map(|i| i + base));
            if item.class == class::GROUND {
                self.ground_indices = start..self.index_data.len() as u32;
            }
        }
        if culled >= items.len() {
            self.culled_indices = self.index_data.len() as u32;
        }
        let (vbytes, ibytes): (&[u8], &[u8]) =
            (bytemuck::cast_slice(&self.vertex_data), bytemuck::cast_slice(&self.index_data));
        if vbytes.len() as u64 > self.vertices.size() {
            self.vertices =
                Self::buffer(&self.device, wgpu::BufferUsages::VERTEX, (vbytes.len() as u64).next_power_of_two());
        }
        if ibytes.len() as u64 > self.indices.size() {
            self.indices =
                Self::buffer(&self.device, wgpu::BufferUsages::INDEX, (ibytes.len() as u64).next_power_of_two());
        }
        self.queue.write_buffer(&self.vertices, 0, vbytes);
        self.queue.write_buffer(&self.indices, 0, ibytes);
    }

    /// Whether [`Renderer::render`] reads back the right eye's ground truth (depth, ids,
    /// classes) as well as its image; on by default. The closed loop needs only the left
    /// eye's truth, and leaves the right's out: its pass draws the image alone and two of
    /// the six planes are not read back. Off, `render` leaves the right image's truth
    /// buffers as they are: all zero in a frame from [`StereoFrame::new`].
    pub fn read_right_truth(&mut self, on: bool) {
        self.right_truth = on;
    }

    /// Adapter name and backend, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Gl)`.
    pub fn adapter(&self) -> &str {
        &self.adapter_info
    }

    /// Draws `items` under `light` from both eyes of the physical rig on a robot at
    /// `position`/`rotation` and reads everything back into `frame` (whose buffers are
    /// reused), stamped with the calibrated rig's intrinsics, baseline and lens: the images are
    /// what the real cameras see, the numbers what the detector believes about them. A rig
    /// with distortion is rendered through a wide pinhole and remapped to its lens (ground
    /// truth through the same remap).
    pub fn render(
        &mut self,
        rigs: &RigModel,
        light: &Light,
        position: Vec3,
        rotation: Quat,
        items: &[DrawItem],
        frame: &mut StereoFrame,
    ) {
        self.render_rows(rigs, light, (position, rotation), items, 0..self.height as usize, [true; 2], frame);
    }

    /// [`Renderer::render`] of image rows `rows` alone, of the eyes `eyes` holds (the rest of
    /// `frame`'s images kept): only what they show is drawn and read back, the same pixels as a
    /// whole render's.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn render_rows(
        &mut self,
        rigs: &RigModel,
        light: &Light,
        (position, rotation): (Vec3, Quat),
        items: &[DrawItem],
        rows: Range<usize>,
        eyes: [bool; 2],
        frame: &mut StereoFrame,
    ) {
        let rig = &rigs.physical;
        assert_eq!(
            (rig.intrinsics.width, rig.intrinsics.height),
            (self.width, self.height),
            "rig size != renderer size"
        );
        let poses = rig.eye_poses(position, rotation);
        if rig.lens.distortion.is_none() {
            self.draw(rig, light, &poses, items, rows.clone(), eyes, |planes| planes.copy_to(rows, frame));
        } else {
            let wide = match self.wide.take() {
                Some(w) if w.rig == *rig => w,
                _ => Wide::new(rig),
            };
            let source = wide.source_rows(rows.clone());
            self.draw(&wide.pinhole, light, &poses, items, source, eyes, |planes| wide.remap(planes, rows, frame));
            self.wide = Some(wide);
        }
        // The images are the physical rig's; the numbers on them are the calibration's.
        frame.intrinsics = rigs.calibrated.intrinsics;
        frame.baseline = rigs.calibrated.baseline;
        frame.lens = rigs.calibrated.lens;
        frame.left_pose = poses[0];
    }

    /// Draws `items` from the eyes at `poses` (those `drawn` holds) through the pinhole `rig`,
    /// rows `rows` of its targets alone, and hands what it reads back to `read` (those rows of
    /// those eyes fresh).
    #[allow(clippy::too_many_arguments)]
    fn draw(
        &mut self,
        rig: &Rig,
        light: &Light,
        poses: &[glam::Affine3A; 2],
        items: &[DrawItem],
        rows: Range<usize>,
        drawn: [bool; 2],
        read: impl FnOnce(&Planes),
    ) {
        self.ensure_targets(rig.intrinsics.width, rig.intrinsics.height);
        let (width, height) = self.target;
        let [sx, sy, sz] = light.sun_direction();
        let sun = Vec3::new(sx as f32, sy as f32, sz as f32);
        let (shadow, texel) =
            if light.shadows { sun_view(sun, rig, poses, light.shadow_distance_m as f32) } else { (Mat4::ZERO, 0.0) };
        let rgb = |c: [f64; 3]| [c[0] as f32, c[1] as f32, c[2] as f32, 0.0];
        let sun_color = rgb(light.sun_color);
        for (eye, pose) in self.eyes.iter().zip(poses) {
            let view_proj = projection(&rig.intrinsics) * Mat4::from(pose.inverse());
            let u = EyeUniform {
                view_proj: view_proj.to_cols_array_2d(),
                position: Vec3::from(pose.translation).extend(1.0).to_array(),
                forward: Vec3::from(pose.matrix3.z_axis).normalize().extend(0.0).to_array(),
                sun: sun.extend(0.0).to_array(),
                light: [light.ambient as f32, light.sun as f32, NEAR, light.shadows as u32 as f32],
                sun_color: [sun_color[0], sun_color[1], sun_color[2], texel],
                shadow: shadow.to_cols_array_2d(),
                inverse_view_proj: view_proj.inverse().to_cols_array_2d(),
                sky_horizon: rgb(light.sky_horizon),
                sky_zenith: rgb(light.sky_zenith),
            };
            self.queue.write_buffer(&eye.uniform, 0, bytemuck::bytes_of(&u));
        }

        // Culled first, then two-sided; each front to back, ground last: llvmpipe's early
        // depth test then skips hidden fragments. An eye's near plane reaches out to the
        // corners of its view.
        let eyes = poses.map(|p| Vec3::from(p.translation));
        let k = &rig.intrinsics;
        let corner = Vec3::new(k.cx.max(k.width as f32 - k.cx) / k.fx, k.cy.max(k.height as f32 - k.cy) / k.fy, 1.0);
        let reach = NEAR * corner.length();
        let mut order: Vec<(bool, &DrawItem)> = items.iter().map(|i| (i.two_sided(&eyes, reach), i)).collect();
        order.sort_by(|(a2, a), (b2, b)| {
            let key =
                |two: bool, i: &DrawItem| (two, i.class == class::GROUND, (i.position - eyes[0]).length_squared());
            key(*a2, a).partial_cmp(&key(*b2, b)).expect("finite positions")
        });
        let culled = order.iter().filter(|(two, _)| !two).count();
        self.upload(&order.iter().map(|&(_, i)| i).collect::<Vec<_>>(), culled);
        let index_count = self.index_data.len() as u32;

        let mut encoder = self.device.create_command_encoder(&Default::default());
        if light.shadows {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("sun"),
                color_attachments: &[],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.shadow_map,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.shadow_pipeline);
            pass.set_bind_group(0, &self.eyes[0].bind_group, &[]);
            pass.set_vertex_buffer(0, self.vertices.slice(..));
            pass.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
            for range in [0..self.ground_indices.start, self.ground_indices.end..index_count] {
                pass.draw_indexed(range, 0, 0..1);
            }
        }
        let gradient = light.sky_horizon != light.sky_zenith;
        let full_sun = light.shadows || light.sun_color != [1.0; 3];
        let baked = items.iter().any(|i| materials::layer(i.material.texture).is_some());
        let variant = full_sun as usize + 2 * baked as usize;
        if self.pipelines[variant].is_none() {
            self.pipelines[variant] = Some(colour_pipelines(&self.device, &self.shader, &self.layout, full_sun, baked));
        }
        let plane = self.padded_row as u64 * height as u64;
        let planes = |e: usize| match (drawn[e], e == 0 || self.right_truth) {
            (false, _) => 0,
            (true, truth) => 1 + 2 * truth as usize,
        };
        for (e, eye) in self.eyes.iter().enumerate().filter(|&(e, _)| drawn[e]) {
            let views = [&eye.color, &eye.depth, &eye.id].map(|t| t.create_view(&Default::default()));
            let [r, g, b] = light.sky_horizon;
            let clears = [
                wgpu::Color { r, g, b, a: 1.0 },
                wgpu::Color { r: f32::INFINITY.to_bits() as f64, g: 0.0, b: 0.0, a: 0.0 },
                wgpu::Color::TRANSPARENT,
            ];
            // Only the targets that are read back are drawn.
            let attachments: Vec<_> = views
                .iter()
                .zip(clears)
                .take(planes(e))
                .map(|(view, clear)| {
                    Some(wgpu::RenderPassColorAttachment {
                        view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations { load: wgpu::LoadOp::Clear(clear), store: wgpu::StoreOp::Store },
                    })
                })
                .collect();
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("eye"),
                color_attachments: &attachments,
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &eye.zbuffer,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_scissor_rect(0, rows.start as u32, width, rows.len() as u32);
            pass.set_bind_group(0, &eye.bind_group, &[]);
            pass.set_bind_group(1, &self.shadow_group, &[]);
            pass.set_vertex_buffer(0, self.vertices.slice(..));
            pass.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
            let targets = (planes(e) == 1) as usize;
            let pipelines = self.pipelines[variant].as_ref().expect("built above");
            for (pipelines, range) in pipelines.iter().zip([0..self.culled_indices, self.culled_indices..index_count]) {
                if !range.is_empty() {
                    pass.set_pipeline(&pipelines[targets]);
                    pass.draw_indexed(range, 0, 0..1);
                }
            }
            if gradient {
                pass.set_pipeline(&self.sky[targets]);
                pass.draw(0..3, 0..1);
            }
        }
        for (e, eye) in self.eyes.iter().enumerate() {
            for (k, tex) in [&eye.color, &eye.depth, &eye.id].into_iter().enumerate().take(planes(e)) {
                encoder.copy_texture_to_buffer(
                    wgpu::TexelCopyTextureInfo {
                        texture: tex,
                        mip_level: 0,
                        origin: wgpu::Origin3d { x: 0, y: rows.start as u32, z: 0 },
                        aspect: wgpu::TextureAspect::All,
                    },
                    // Where the rows lie in a whole plane.
                    wgpu::TexelCopyBufferInfo {
                        buffer: &self.readback,
                        layout: wgpu::TexelCopyBufferLayout {
                            offset: plane * (e * 3 + k) as u64 + rows.start as u64 * self.padded_row as u64,
                            bytes_per_row: Some(self.padded_row),
                            rows_per_image: Some(rows.len() as u32),
                        },
                    },
                    wgpu::Extent3d { width, height: rows.len() as u32, depth_or_array_layers: 1 },
                );
            }
        }
        self.queue.submit([encoder.finish()]);
        // Only the copied planes are mapped: the right eye's colour ends the range without its truth.
        let mapped = plane * if self.right_truth { 6 } else { 4 };
        let slice = self.readback.slice(..mapped);
        slice.map_async(wgpu::MapMode::Read, |r| r.expect("map readback buffer"));
        self.device.poll(wgpu::PollType::wait_indefinitely()).expect("GPU device lost while rendering");
        {
            let data = slice.get_mapped_range().expect("mapped readback buffer");
            let row = self.padded_row as usize;
            read(&Planes { data: &data, row, width: width as usize, height: height as usize, eyes: drawn });
        }
        self.readback.unmap();
    }
}

/// The sun's view for the shadow map, and its texel size (m): an orthographic projection
/// along the sunlight (toward `-sun`) that holds both eyes' views (at `poses`, through `rig`)
/// out to `distance` metres, and everything up to [`SHADOW_CASTERS_M`] beyond them toward the
/// sun. Its square is snapped to whole texels in the sun's frame, so that a shadow edge does
/// not crawl from frame to frame as the robot moves.
fn sun_view(sun: Vec3, rig: &Rig, poses: &[glam::Affine3A; 2], distance: f32) -> (Mat4, f32) {
    let up = if sun.z.abs() < 0.99 { Vec3::Z } else { Vec3::X };
    let view = glam::camera::rh::view::look_to_mat4(Vec3::ZERO, -sun, up);
    let k = &rig.intrinsics;
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for pose in poses {
        for z in [NEAR, distance] {
            for (u, v) in [(0.0, 0.0), (k.width as f32, 0.0), (0.0, k.height as f32), (k.width as f32, k.height as f32)]
            {
                let camera = Vec3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
                let p = view.transform_point3(pose.transform_point3(camera));
                (lo, hi) = (lo.min(p), hi.max(p));
            }
        }
    }
    // Looking along -z: the sun side is +z.
    hi.z += SHADOW_CASTERS_M;
    let texel = (hi.x - lo.x).max(hi.y - lo.y) / (SHADOW_TEXELS - 2) as f32;
    let x0 = (lo.x / texel).floor() * texel;
    let y0 = (lo.y / texel).floor() * texel;
    let side = texel * SHADOW_TEXELS as f32;
    (glam::camera::rh::proj::directx::orthographic(x0, x0 + side, y0, y0 + side, -hi.z, -lo.z) * view, texel)
}

/// clip ← optical frame for OpenCV intrinsics (pixel centres at integers, y down).
fn projection(k: &Intrinsics) -> Mat4 {
    let (w, h) = (k.width as f32, k.height as f32);
    // Continuous image coordinate of pixel centre u is u + 0.5.
    let (cx, cy) = (k.cx + 0.5, k.cy + 0.5);
    let a = FAR / (FAR - NEAR);
    Mat4::from_cols_array_2d(&[
        [2.0 * k.fx / w, 0.0, 0.0, 0.0],
        [0.0, -2.0 * k.fy / h, 0.0, 0.0],
        [2.0 * cx / w - 1.0, 1.0 - 2.0 * cy / h, a, 1.0],
        [0.0, 0.0, -a * NEAR, 0.0],
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Affine3A;
    use parallax_types::CameraImage;
    use rand::SeedableRng;

    /// A `w × h` pair filled with one grey level.
    fn flat_frame(level: u8) -> StereoFrame {
        let (w, h) = (200usize, 100usize);
        let image = || CameraImage { rgb: vec![level; w * h * 3], grey: vec![level; w * h], ..Default::default() };
        StereoFrame {
            time: 0.0,
            intrinsics: Intrinsics {
                width: w as u32,
                height: h as u32,
                fx: 100.0,
                fy: 100.0,
                cx: 99.5,
                cy: 49.5,
                doffs: 0.0,
            },
            baseline: 0.12,
            left_pose: Affine3A::IDENTITY,
            lens: Default::default(),
            left: image(),
            right: image(),
        }
    }

    /// Mean and standard deviation of the RGB samples of both eyes.
    fn stats(f: &StereoFrame) -> (f64, f64) {
        let v: Vec<f64> = f.left.rgb.iter().chain(&f.right.rgb).map(|&c| c as f64).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        (mean, var.sqrt())
    }

    #[test]
    fn noise_has_the_configured_sd_and_exposure_scales_the_mean() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        // 120 000 samples: the sample sd is within ±1 % of σ; rounding adds 1/12 to the variance.
        let mut f = flat_frame(100);
        expose(&mut f, &Sensor { noise_sd: 6.0, ..Default::default() }, &mut rng);
        let (mean, sd) = stats(&f);
        assert!((mean - 100.0).abs() < 0.1, "mean {mean}");
        assert!((sd - (36.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.1, "sd {sd} for noise_sd 6");
        // Grey follows the noisy RGB, so that replay from the recording sees the same input.
        assert!(f.left.rgb.chunks_exact(3).zip(&f.left.grey).all(|(px, &g)| g == luma(px)));

        let mut f = flat_frame(100);
        expose(&mut f, &Sensor { exposure: 0.6, ..Default::default() }, &mut rng);
        assert_eq!(stats(&f), (60.0, 0.0), "a gain without noise scales every pixel");
        assert!(f.right.grey.iter().all(|&g| g == 60));

        let mut f = flat_frame(100);
        expose(&mut f, &Sensor { exposure: 1.5, noise_sd: 3.0, ..Default::default() }, &mut rng);
        let (mean, sd) = stats(&f);
        assert!((mean - 150.0).abs() < 0.1 && (sd - 3.0).abs() < 0.1, "mean {mean}, sd {sd}");

        // Nominal sensor: untouched.
        let mut f = flat_frame(100);
        expose(&mut f, &Sensor::default(), &mut rng);
        assert_eq!(f, flat_frame(100));
    }
}
