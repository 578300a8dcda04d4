//! The camera as a real lens makes it: OpenCV's distortion models and the stereo
//! rectification that undoes them — the one place their formulas live. The renderer bends
//! its images through [`Distortion::distort`]; the detector's rectification maps back with
//! [`Rectification`]; `parallax snapshot` writes both as OpenCV's calibration file.
//!
//! Conventions are OpenCV's: normalised coordinates `(x, y) = (X/Z, Y/Z)` in the optical
//! frame; Brown–Conrady `(k1, k2, p1, p2, k3)` as `cv::projectPoints`, Kannala–Brandt
//! `(k1, k2, k3, k4)` as `cv::fisheye::projectPoints`; `R`, `T` map left-camera points into the
//! right camera (`X_r = R·X_l + T`); `R1`, `R2`, `P1`, `P2`, `Q` as `cv::stereoRectify` gives them.

use crate::Intrinsics;
use glam::{DMat3, DQuat, DVec3};
use parallax_scene::{DistortionModel, Sensor};
use std::ops::Range;

/// A lens's distortion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Distortion {
    /// An ideal pinhole.
    #[default]
    None,
    /// `[k1, k2, p1, p2, k3]`.
    BrownConrady([f64; 5]),
    /// `[k1, k2, k3, k4]`.
    Fisheye([f64; 4]),
}

impl Distortion {
    /// The distortion of `coefficients` (validated counts) in `model`; none for no coefficients
    /// or all zero.
    pub fn of(model: DistortionModel, coefficients: &[f64]) -> Distortion {
        if coefficients.iter().all(|&c| c == 0.0) {
            return Distortion::None;
        }
        let mut c = [0.0; 5];
        c[..coefficients.len().min(5)].copy_from_slice(&coefficients[..coefficients.len().min(5)]);
        match model {
            DistortionModel::BrownConrady => Distortion::BrownConrady(c),
            DistortionModel::Fisheye => Distortion::Fisheye([c[0], c[1], c[2], c[3]]),
        }
    }

    /// The lens of `[sensor]` (`calibrated`: the coefficients the calibration believes).
    pub fn of_sensor(sensor: &Sensor, calibrated: bool) -> Distortion {
        let c = match (&sensor.calibrated_distortion, calibrated) {
            (Some(c), true) => c,
            _ => &sensor.distortion,
        };
        Distortion::of(sensor.distortion_model, c)
    }

    pub fn is_none(&self) -> bool {
        matches!(self, Distortion::None)
    }

    /// OpenCV's model name and coefficients, as its calibration files hold them.
    pub fn opencv(&self) -> (&'static str, Vec<f64>) {
        match self {
            Distortion::None => ("plumb_bob", vec![0.0; 5]),
            Distortion::BrownConrady(c) => ("plumb_bob", c.to_vec()),
            Distortion::Fisheye(c) => ("equidistant", c.to_vec()),
        }
    }

    /// Where the ray through normalised `(x, y)` lands, distorted (normalised). None for a
    /// fisheye ray at or beyond 90° (it has no pinhole coordinates).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        match *self {
            Distortion::None => (x, y),
            Distortion::BrownConrady([k1, k2, p1, p2, k3]) => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                (
                    x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
                )
            }
            Distortion::Fisheye([k1, k2, k3, k4]) => {
                let r = x.hypot(y);
                if r < 1e-12 {
                    return (x, y);
                }
                let theta = r.atan();
                let t2 = theta * theta;
                let td = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
                (x * td / r, y * td / r)
            }
        }
    }

    /// The undistorted normalised point whose ray [`Distortion::distort`] takes to `(xd, yd)`:
    /// Newton's method from `(xd, yd)`, kept only where it converges on the part of the lens
    /// that maps outward (a positive Jacobian), so a lens that folds back beyond its valid
    /// radius (k1 < 0 alone, far out) gives None there: no ray reaches that pixel.
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        if self.is_none() {
            return Some((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        let h = 1e-7;
        for _ in 0..50 {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-12 && ey.abs() < 1e-12 {
                break;
            }
            let (ax, ay) = self.distort(x + h, y);
            let (bx, by) = self.distort(x, y + h);
            let (j11, j21, j12, j22) = ((ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h);
            let det = j11 * j22 - j12 * j21;
            if det.abs() < 1e-12 {
                return None;
            }
            let (dx, dy) = ((j22 * ex - j12 * ey) / det, (j11 * ey - j21 * ex) / det);
            // Damped: a step never more than doubles the radius.
            let s = ((x.hypot(y) + 0.1) / dx.hypot(dy).max(1e-300)).min(1.0);
            x -= dx * s;
            y -= dy * s;
            if !(x.is_finite() && y.is_finite()) || x.hypot(y) > 1e3 {
                return None;
            }
        }
        let (fx, fy) = self.distort(x, y);
        let converged = (fx - xd).hypot(fy - yd) < 1e-9;
        // The radial map must still grow outward there.
        let r = x.hypot(y);
        let outward = {
            let e = 1e-6 * r.max(1e-3);
            let (ux, uy) = (x / r.max(1e-12), y / r.max(1e-12));
            let (gx, gy) = self.distort(x + ux * e, y + uy * e);
            (gx - fx) * ux + (gy - fy) * uy > 0.0
        };
        (converged && (r < 1e-9 || outward)).then_some((x, y))
    }
}

/// The lens and mounting of a rig beyond its pinhole intrinsics and baseline.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Lens {
    /// Both eyes' distortion.
    pub distortion: Distortion,
    /// The right eye's rotation against the left: a rotation vector in the left optical frame
    /// (rad), Rodrigues' form.
    pub right_rotation: DVec3,
}

impl Lens {
    /// An ideal, parallel rig: images rectified by construction.
    pub const IDEAL: Lens = Lens { distortion: Distortion::None, right_rotation: DVec3::ZERO };

    /// The lens of `[sensor]`: the true one, or (`calibrated`) as the calibration believes it.
    pub fn of_sensor(sensor: &Sensor, calibrated: bool) -> Lens {
        let r = sensor.eye_rotation_deg.map(f64::to_radians);
        Lens { distortion: Distortion::of_sensor(sensor, calibrated), right_rotation: DVec3::from(r) }
    }

    /// Whether images through it need rectifying.
    pub fn is_ideal(&self) -> bool {
        self.distortion.is_none() && self.right_rotation == DVec3::ZERO
    }

    /// The right eye's orientation in the left's optical frame (right ← left axes as columns).
    pub fn right_orientation(&self) -> DMat3 {
        rodrigues(self.right_rotation)
    }
}

/// The rotation of a rotation vector (Rodrigues).
pub fn rodrigues(v: DVec3) -> DMat3 {
    let angle = v.length();
    if angle < 1e-15 { DMat3::IDENTITY } else { DMat3::from_axis_angle(v / angle, angle) }
}

/// The rotation vector of a rotation.
pub fn rotation_vector(m: DMat3) -> DVec3 {
    let (axis, angle) = DQuat::from_mat3(&m).to_axis_angle();
    axis * angle
}

/// A stereo pair's calibration and its rectification, as `cv::stereoRectify` (Bouguet's
/// method, with the calibrated camera matrix kept as the rectified one) gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rectification {
    /// Each eye's camera matrix (both the same for Parallax's rig).
    pub k: DMat3,
    /// Left → right: `X_r = R·X_l + T` (m).
    pub r: DMat3,
    pub t: DVec3,
    /// Rectified ← raw camera frame, per eye.
    pub r1: DMat3,
    pub r2: DMat3,
    /// The rectified camera's intrinsics (both eyes; fx = fy).
    pub f: f64,
    pub cx: f64,
    pub cy: f64,
    /// The rectified right camera's `P2[0][3] = f·Tx` with `Tx` the rectified baseline (−B).
    pub tx: f64,
}

impl Rectification {
    /// The rectification of a rig with intrinsics `k`, baseline `baseline` (m) and `lens`.
    pub fn new(k: &Intrinsics, baseline: f64, lens: &Lens) -> Rectification {
        let km = DMat3::from_cols_array(&[k.fx as f64, 0.0, 0.0, 0.0, k.fy as f64, 0.0, k.cx as f64, k.cy as f64, 1.0]);
        // The right eye sits at +B along the left's x, rotated by `orientation`: a point X_r in
        // its frame is X_l = O·X_r + (B, 0, 0) in the left's.
        let o = lens.right_orientation();
        let r = o.transpose();
        let t = -(r * DVec3::new(baseline, 0.0, 0.0));
        // Bouguet: half the rotation to each eye, then both turned so the baseline is their x.
        let half = rodrigues(rotation_vector(r) * -0.5);
        let tt = half * t;
        let uu = DVec3::new(if tt.x > 0.0 { 1.0 } else { -1.0 }, 0.0, 0.0);
        let ww = tt.cross(uu);
        let nw = ww.length();
        let w = if nw > 0.0 { ww * ((tt.x.abs() / tt.length()).clamp(-1.0, 1.0).acos() / nw) } else { ww };
        let wr = rodrigues(w);
        let r1 = wr * half.transpose();
        let r2 = wr * half;
        let t2 = r2 * t;
        Rectification { k: km, r, t, r1, r2, f: k.fx as f64, cx: k.cx as f64, cy: k.cy as f64, tx: t2.x * k.fx as f64 }
    }

    /// The rectified camera matrices `P1`, `P2` (3×4, row-major).
    pub fn projections(&self) -> [[f64; 12]; 2] {
        let p = |tx: f64| [self.f, 0.0, self.cx, tx, 0.0, self.f, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0];
        [p(0.0), p(self.tx)]
    }

    /// The disparity-to-depth matrix `Q` (4×4, row-major).
    pub fn q(&self) -> [f64; 16] {
        let tx = self.tx / self.f;
        [1.0, 0.0, 0.0, -self.cx, 0.0, 1.0, 0.0, -self.cy, 0.0, 0.0, 0.0, self.f, 0.0, 0.0, -1.0 / tx, 0.0]
    }

    /// The rectified baseline (m).
    pub fn baseline(&self) -> f64 {
        -self.tx / self.f
    }

    /// For rectified pixel `(u, v)` of eye `eye` (0 left, 1 right): the raw camera's
    /// undistorted normalised ray `(x, y)` (z = 1) it looks along, as `cv::initUndistortRectifyMap`.
    pub fn raw_ray(&self, eye: usize, u: f64, v: f64) -> (f64, f64) {
        let rect = DVec3::new((u - self.cx) / self.f, (v - self.cy) / self.f, 1.0);
        let raw = [self.r1, self.r2][eye].transpose() * rect;
        (raw.x / raw.z, raw.y / raw.z)
    }

    /// A raw normalised ray `(x, y, 1)` of eye `eye`: its depth factor, the rectified z of the
    /// point at raw depth 1.
    pub fn depth_factor(&self, eye: usize, x: f64, y: f64) -> f64 {
        ([self.r1, self.r2][eye] * DVec3::new(x, y, 1.0)).z
    }
}

/// An image resampled through a lens map, the one place both sides do it (the renderer
/// bending its wide pinhole image to the lens, the detector rectifying): per output pixel,
/// built once, the source pixel above-left of its sample point with bilinear weights in
/// 256ths of a pixel (integer arithmetic: the same bytes on every machine), and the nearest
/// source pixel, for labels and depth.
#[derive(Debug, Clone, PartialEq)]
pub struct Remap {
    /// Per output pixel, the source pixel above-left of its sample point (`NONE`: outside
    /// the source).
    at: Vec<u32>,
    /// The source pixel nearest the sample point.
    near: Vec<u32>,
    /// The sample point's offsets from `at` in [`Remap::STEPS`]ths of a pixel (0..=STEPS),
    /// x and y.
    offset: Vec<[u16; 2]>,
    /// The source's row pitch in pixels.
    pitch: usize,
}

impl Remap {
    /// Sub-pixel steps a sample point is placed to (8 times OpenCV's `INTER_TAB_SIZE`: its
    /// 32nds cost measurable fidelity here — a suite scene through a lens lost its recall).
    const STEPS: u32 = 256;
    /// `at` of an output pixel with no source.
    const NONE: u32 = u32::MAX;

    /// The map of `n` output pixels into a `width × height` source whose rows are `pitch`
    /// pixels apart (`width` for a packed image): `sample(i)` is output pixel `i`'s source
    /// point (pixel centres at integers), None where it has none.
    pub fn new(
        n: usize,
        (width, height): (usize, usize),
        pitch: usize,
        sample: impl Fn(usize) -> Option<(f64, f64)>,
    ) -> Remap {
        debug_assert!(pitch >= width && pitch * height < Remap::NONE as usize / 4);
        let mut map = Remap { at: vec![Remap::NONE; n], near: vec![0; n], offset: vec![[0; 2]; n], pitch };
        for i in 0..n {
            match sample(i) {
                Some((u, v))
                    if u.is_finite()
                        && v.is_finite()
                        && u >= 0.0
                        && v >= 0.0
                        && u <= (width - 1) as f64
                        && v <= (height - 1) as f64 =>
                {
                    // The last column and row sample with zero weight beyond them.
                    let (u0, v0) = ((u.floor() as usize).min(width - 2), (v.floor() as usize).min(height - 2));
                    let step = |d: f64| (d * Remap::STEPS as f64).round() as u16;
                    map.at[i] = (v0 * pitch + u0) as u32;
                    map.near[i] = (v.round() as usize * pitch + u.round() as usize) as u32;
                    map.offset[i] = [step(u - u0 as f64), step(v - v0 as f64)];
                }
                _ => {}
            }
        }
        map
    }

    /// Output pixel `i`'s nearest source pixel (its index, rows `pitch` apart), if it has a
    /// source point.
    pub fn nearest(&self, i: usize) -> Option<usize> {
        (self.at[i] != Remap::NONE).then_some(self.near[i] as usize)
    }

    /// The source rows that output pixels `outputs` read (bilinear and nearest), if any has
    /// a source point.
    pub fn source_rows(&self, outputs: Range<usize>) -> Option<Range<usize>> {
        let rows = outputs.filter(|&i| self.at[i] != Remap::NONE).map(|i| {
            let (at, near) = (self.at[i] as usize / self.pitch, self.near[i] as usize / self.pitch);
            (at.min(near), (at + 1).max(near))
        });
        rows.reduce(|(a, b), (c, d)| (a.min(c), b.max(d))).map(|(first, last)| first..last + 1)
    }

    /// Resamples ground truth from the nearest source pixel into output pixels `first..` (as
    /// many as `depth` holds): `truth(j)` is source pixel `j`'s depth, id and class; each depth
    /// times its `scale` where one is given; where there is no source, nothing was seen: ∞,
    /// id 0, class none.
    pub fn truth(
        &self,
        truth: impl Fn(usize) -> (f32, u16, u8),
        first: usize,
        scale: Option<&[f32]>,
        depth: &mut [f32],
        instance: &mut [u16],
        class: &mut [u8],
    ) {
        let outputs = depth.iter_mut().zip(instance.iter_mut()).zip(class.iter_mut());
        for (o, ((d, id), c)) in outputs.enumerate() {
            let i = first + o;
            (*d, *id, *c) = match self.nearest(i) {
                Some(j) => {
                    let (depth, id, class) = truth(j);
                    (depth * scale.map_or(1.0, |s| s[i]), id, class)
                }
                None => (f32::INFINITY, 0, parallax_scene::class::NONE),
            };
        }
    }

    /// Resamples the 8-bit colour image `src` (`BPP` bytes a pixel, RGB first: RGB8 or
    /// RGBA8) into the RGB8 `rgb` (black where there is no source) and sets `grey` to its
    /// [`crate::luma`]: output pixels from `first` on, as many as `grey` holds (so that
    /// callers may split the image between threads).
    pub fn rgb<const BPP: usize>(&self, src: &[u8], first: usize, rgb: &mut [u8], grey: &mut [u8]) {
        const { assert!(BPP == 3 || BPP == 4) };
        let row = BPP * self.pitch;
        let n = grey.len();
        let taps = self.at[first..first + n].iter().zip(&self.offset[first..first + n]);
        for ((&at, &offset), (out, grey)) in taps.zip(rgb.chunks_exact_mut(3).zip(grey.iter_mut())) {
            if at == Remap::NONE {
                out.fill(0);
                *grey = 0;
                continue;
            }
            // Red and blue side by side in 32-bit lanes of one u64, green alone: a weighted
            // sum of four pixels, at most 255 · STEPS² < 2³², never spills into the next lane.
            let a = BPP * at as usize;
            let (top, bottom) = (&src[a..a + 2 * BPP], &src[a + row..a + row + 2 * BPP]);
            let pixels = [top, &top[BPP..], bottom, &bottom[BPP..]];
            let [ax, ay] = offset.map(u64::from);
            let n = Remap::STEPS as u64;
            let weights = [(n - ax) * (n - ay), ax * (n - ay), (n - ax) * ay, ax * ay];
            let half = n * n / 2;
            let (mut rb, mut g) = (half | half << 32, half);
            for (p, w) in pixels.iter().zip(weights) {
                rb += (p[0] as u64 | (p[2] as u64) << 32) * w;
                g += p[1] as u64 * w;
            }
            // Rounded, divided by STEPS² (2¹⁶).
            out.copy_from_slice(&[(rb >> 16) as u8, (g >> 16) as u8, (rb >> 48) as u8]);
            *grey = crate::luma(out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort_where_the_lens_maps_outward() {
        for d in [
            Distortion::BrownConrady([-0.3, 0.1, 0.001, -0.002, 0.0]),
            Distortion::BrownConrady([0.2, 0.0, 0.0, 0.0, 0.0]),
            Distortion::Fisheye([0.05, -0.01, 0.002, 0.0]),
        ] {
            for (x, y) in [(0.0, 0.0), (0.3, -0.2), (-0.6, 0.4), (0.05, 0.7)] {
                let (xd, yd) = d.distort(x, y);
                let (ux, uy) = d.undistort(xd, yd).unwrap_or_else(|| panic!("{d:?} at {x},{y}"));
                assert!((ux - x).abs() < 1e-8 && (uy - y).abs() < 1e-8, "{d:?}: {x},{y} -> {ux},{uy}");
            }
        }
        // k1 = −0.3 alone folds back beyond r = 1/√0.9: the largest distorted radius is 0.703.
        let d = Distortion::BrownConrady([-0.3, 0.0, 0.0, 0.0, 0.0]);
        assert!(d.undistort(0.70, 0.0).is_some());
        assert!(d.undistort(0.71, 0.0).is_none(), "no ray reaches beyond the fold");
        // OpenCV's own numbers (cv2.projectPoints, k = [-0.3, 0.1, 0.001, -0.002, 0.01]) for (0.4, -0.25).
        let (xd, yd) = Distortion::BrownConrady([-0.3, 0.1, 0.001, -0.002, 0.01]).distort(0.4, -0.25);
        let r2: f64 = 0.4 * 0.4 + 0.25 * 0.25;
        let radial = 1.0 - 0.3 * r2 + 0.1 * r2 * r2 + 0.01 * r2 * r2 * r2;
        assert!((xd - (0.4 * radial + 2.0 * 0.001 * 0.4 * -0.25 - 0.002 * (r2 + 0.32))).abs() < 1e-15);
        assert!((yd - (-0.25 * radial + 0.001 * (r2 + 0.125) + 2.0 * -0.002 * 0.4 * -0.25)).abs() < 1e-15);
    }

    #[test]
    fn a_parallel_rig_rectifies_to_itself_and_a_rotated_one_to_a_common_plane() {
        let k = Intrinsics { width: 640, height: 480, fx: 554.0, fy: 554.0, cx: 319.5, cy: 239.5, doffs: 0.0 };
        let r = Rectification::new(&k, 0.12, &Lens::IDEAL);
        assert!(r.r1.abs_diff_eq(DMat3::IDENTITY, 1e-12) && r.r2.abs_diff_eq(DMat3::IDENTITY, 1e-12));
        assert!((r.tx + 554.0 * 0.12).abs() < 1e-9 && (r.baseline() - 0.12).abs() < 1e-12);
        let lens = Lens { distortion: Distortion::None, right_rotation: DVec3::new(0.01, -0.02, 0.005) };
        let r = Rectification::new(&k, 0.12, &lens);
        // A world point seen by both eyes lands on one row of both rectified images, and its
        // disparity gives its rectified depth.
        let p_left = DVec3::new(0.4, -0.3, 6.0);
        let p_right = r.r * p_left + r.t;
        let (a, b) = (r.r1 * p_left, r.r2 * p_right);
        let (ua, va) = (r.f * a.x / a.z + r.cx, r.f * a.y / a.z + r.cy);
        let (ub, vb) = (r.f * b.x / b.z + r.cx, r.f * b.y / b.z + r.cy);
        assert!((va - vb).abs() < 1e-9, "rows {va} {vb}");
        assert!((r.f * r.baseline() / (ua - ub) - a.z).abs() < 1e-9);
        assert!((r.baseline() - 0.12).abs() < 1e-12);
    }

    /// A map of a 64 × 48 image into a 70 × 50 source (pitch `pitch` pixels), sample points
    /// everywhere in it and beyond (no source), down to the last row and column.
    fn map(pitch: usize) -> Remap {
        Remap::new(64 * 48, (70, 50), pitch, |i| {
            let (u, v) = ((i % 64) as f64, (i / 64) as f64);
            (i % 97 != 0).then(|| (u * 1.093 - 0.6 + 0.37 * (v * 0.3).sin(), v * 1.05 - 0.4 + 0.21 * (u * 0.2).cos()))
        })
    }

    /// A source image of random bytes, `bpp` a pixel, rows `pitch` pixels apart.
    fn source(bpp: usize, pitch: usize) -> Vec<u8> {
        let mut state = 12345u32;
        (0..bpp * pitch * 50)
            .map(|_| {
                state = state.wrapping_mul(1664525).wrapping_add(1013904223);
                (state >> 24) as u8
            })
            .collect()
    }

    /// Every output byte from `Remap::rgb` is the bilinear interpolation at the quantised
    /// sample point, rounded (RGB8 and padded RGBA8 sources, resampled in parts), black where
    /// there is no source, its grey level the luma.
    #[test]
    fn remap_resamples_bilinearly_to_the_nearest_level() {
        fn run<const BPP: usize>(pitch: usize) {
            let (map, src) = (map(pitch), source(BPP, pitch));
            let n = 64 * 48;
            let (mut rgb, mut grey) = (vec![1u8; 3 * n], vec![1u8; n]);
            // In parts, as callers split an image between threads.
            for first in (0..n).step_by(29) {
                let end = (first + 29).min(n);
                map.rgb::<BPP>(&src, first, &mut rgb[3 * first..3 * end], &mut grey[first..end]);
            }
            let (mut whole, mut whole_grey) = (vec![2u8; 3 * n], vec![2u8; n]);
            map.rgb::<BPP>(&src, 0, &mut whole, &mut whole_grey);
            assert!(rgb == whole && grey == whole_grey, "{BPP} bytes a pixel: parts differ from the whole");
            let mut black = 0;
            for i in 0..n {
                let px = &rgb[3 * i..3 * i + 3];
                assert_eq!(grey[i], crate::luma(px));
                let Some(near) = map.nearest(i) else {
                    assert_eq!(px, [0, 0, 0]);
                    black += 1;
                    continue;
                };
                // The bilinear interpolation at the (quantised) point, rounded.
                let (at, [ox, oy]) = (map.at[i] as usize, map.offset[i]);
                let (fx, fy) = (ox as f64 / 256.0, oy as f64 / 256.0);
                for c in 0..3 {
                    let p = |j: usize| src[BPP * j + c] as f64;
                    let top = p(at) * (1.0 - fx) + p(at + 1) * fx;
                    let bottom = p(at + pitch) * (1.0 - fx) + p(at + pitch + 1) * fx;
                    let want = top * (1.0 - fy) + bottom * fy;
                    assert!((px[c] as f64 - want).abs() <= 0.5 + 1e-9, "pixel {i}, channel {c}: {} != {want}", px[c]);
                }
                let (nu, nv) = (near % pitch, near / pitch);
                assert!(nu < 70 && nv < 50);
            }
            assert!(black >= n / 97 && black < n / 4, "{black} pixels with no source");
        }
        run::<3>(70);
        run::<4>(80);
    }
}
