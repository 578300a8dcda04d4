//! Animated meshes: a glTF file's first animation moves its nodes (rigid parts — a person's
//! legs and arms swing about hip and shoulder, the body bobs), and an obstacle that moves is
//! drawn and collides in the pose its motion has reached: the cycle advances with the
//! distance it has travelled (`stride_m` a cycle, from the animation's `extras`) or, for a
//! file that does not say, with the time it has moved. Standing, it keeps its rest pose.
//!
//! Supported: translation, rotation and scale channels, `LINEAR` and `STEP` interpolation,
//! node hierarchies of any depth. Not: skins, morph targets, `CUBICSPLINE` (refused when the
//! file is loaded, with a line naming it).

use glam::{Affine3A, Mat3, Quat, Vec3};
use std::ops::Range;

/// Keyframes of one channel.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Track<T> {
    pub times: Vec<f32>,
    pub values: Vec<T>,
    /// `STEP` (hold each value) instead of `LINEAR`.
    pub step: bool,
}

impl<T: Copy> Track<T> {
    fn at(&self, t: f32, mix: impl Fn(T, T, f32) -> T) -> T {
        let k = self.times.partition_point(|&x| x <= t);
        if k == 0 {
            return self.values[0];
        }
        if k == self.times.len() {
            return self.values[k - 1];
        }
        let (t0, t1) = (self.times[k - 1], self.times[k]);
        if self.step || t1 <= t0 {
            return self.values[k - 1];
        }
        mix(self.values[k - 1], self.values[k], (t - t0) / (t1 - t0))
    }
}

/// One node of the file's scene tree: its rest transform, its channels, and the mesh
/// vertices it carries itself.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Node {
    /// Parent in [`Animation::nodes`], which lists parents before children.
    pub parent: Option<usize>,
    pub translation: Vec3,
    pub rotation: Quat,
    pub scale: Vec3,
    pub translations: Option<Track<Vec3>>,
    pub rotations: Option<Track<Quat>>,
    pub scales: Option<Track<Vec3>>,
    /// Its mesh's vertices in [`crate::TriMesh::vertices`].
    pub vertices: Range<usize>,
}

impl Node {
    fn local(&self, t: Option<f32>) -> Affine3A {
        let (mut tr, mut r, mut s) = (self.translation, self.rotation, self.scale);
        if let Some(t) = t {
            if let Some(k) = &self.translations {
                tr = k.at(t, Vec3::lerp);
            }
            if let Some(k) = &self.rotations {
                r = k.at(t, Quat::slerp);
            }
            if let Some(k) = &self.scales {
                s = k.at(t, Vec3::lerp);
            }
        }
        Affine3A::from_scale_rotation_translation(s, r, tr)
    }
}

/// A mesh's animation (its file's first).
#[derive(Debug, Clone, PartialEq)]
pub struct Animation {
    /// One cycle (s): the last keyframe's time.
    pub duration_s: f32,
    /// Distance one cycle covers (m), when the file says (`"extras": {"stride_m": …}` on the
    /// animation): then the pose follows the distance travelled, else the time moved.
    pub stride_m: Option<f32>,
    pub(crate) nodes: Vec<Node>,
    /// The mesh's frame ← the file's: glTF's +Y up turned to +Z up, scaled, centred.
    pub(crate) frame: Affine3A,
}

/// glTF's frame (+Y up) → the world's (+Z up): `(x, y, z)` → `(x, −z, y)`.
pub(crate) fn z_up() -> Affine3A {
    Affine3A::from_mat3(Mat3::from_cols(Vec3::X, Vec3::Z, -Vec3::Y))
}

impl Animation {
    /// Each node's world transform (the file's frame), at cycle time `t` or at rest.
    fn world(&self, t: Option<f32>) -> Vec<Affine3A> {
        let mut out: Vec<Affine3A> = Vec::with_capacity(self.nodes.len());
        for n in &self.nodes {
            let parent = n.parent.map_or(Affine3A::IDENTITY, |p| out[p]);
            out.push(parent * n.local(t));
        }
        out
    }

    /// Cycle time for a motion that has gone `travelled_m` in `moving_s` seconds.
    pub fn cycle_time(&self, travelled_m: f64, moving_s: f64) -> f32 {
        let cycles = match self.stride_m {
            Some(stride) => travelled_m / stride as f64,
            None => moving_s / self.duration_s as f64,
        };
        (cycles.rem_euclid(1.0) * self.duration_s as f64) as f32
    }

    /// `rest` (the mesh's vertices at rest) posed at cycle time `t`.
    pub fn pose(&self, rest: &[[f32; 3]], t: f32) -> Vec<[f32; 3]> {
        let (now, then) = (self.world(Some(t)), self.world(None));
        let inverse = self.frame.inverse();
        let mut out = rest.to_vec();
        for (n, (w, w0)) in self.nodes.iter().zip(now.iter().zip(&then)) {
            let m = self.frame * *w * w0.inverse() * inverse;
            for v in &mut out[n.vertices.clone()] {
                *v = m.transform_point3(Vec3::from(*v)).to_array();
            }
        }
        out
    }
}
