//! Rectification, the detector's first step on a real rig: raw (distorted, unrectified)
//! images and the calibration in, a rectified pair out — what block matching along rows
//! needs. The maps are built once per calibration ([`Rectifier::new`]), as
//! `cv::initUndistortRectifyMap` builds them; each frame is then a table lookup
//! ([`Rectifier::apply`]): colour bilinear, ground truth (depth, ids, classes) from the
//! nearest raw pixel, depth turned to the rectified camera's axis.

use parallax_types::{CameraImage, Intrinsics, Lens, Rectification, StereoFrame, luma};

/// Where one rectified pixel reads the raw image.
#[derive(Debug, Clone, Copy)]
struct Tap {
    /// The raw pixel above-left of the sample (`u32::MAX`: outside the raw image).
    at: u32,
    wx: f32,
    wy: f32,
    /// The nearest raw pixel.
    near: u32,
    /// Rectified depth per unit of raw depth along this ray.
    depth: f32,
}

/// A calibration's rectification maps, one per eye.
#[derive(Debug, Clone)]
pub struct Rectifier {
    /// The calibration it was built for.
    key: (Intrinsics, f32, Lens),
    rectification: Rectification,
    maps: [Vec<Tap>; 2],
    scratch: CameraImage,
}

impl Rectifier {
    /// The maps for raw images of a rig with intrinsics `k`, baseline `baseline` and `lens`.
    pub fn new(k: &Intrinsics, baseline: f32, lens: &Lens) -> Rectifier {
        let rectification = Rectification::new(k, baseline as f64, lens);
        let (w, h) = (k.width as usize, k.height as usize);
        let maps = [0, 1].map(|eye| {
            (0..w * h)
                .map(|i| {
                    let (x, y) = rectification.raw_ray(eye, (i % w) as f64, (i / w) as f64);
                    let (xd, yd) = lens.distortion.distort(x, y);
                    let (u, v) = (k.fx as f64 * xd + k.cx as f64, k.fy as f64 * yd + k.cy as f64);
                    let inside = u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64;
                    if !inside || !u.is_finite() || !v.is_finite() {
                        return Tap { at: u32::MAX, wx: 0.0, wy: 0.0, near: 0, depth: 0.0 };
                    }
                    // The last column and row sample with zero weight beyond them.
                    let (u0, v0) = ((u.floor() as usize).min(w - 2), (v.floor() as usize).min(h - 2));
                    Tap {
                        at: (v0 * w + u0) as u32,
                        wx: (u - u0 as f64) as f32,
                        wy: (v - v0 as f64) as f32,
                        near: (v.round() as usize * w + u.round() as usize) as u32,
                        depth: rectification.depth_factor(eye, x, y) as f32,
                    }
                })
                .collect()
        });
        Rectifier { key: (*k, baseline, *lens), rectification, maps, scratch: CameraImage::default() }
    }

    /// Whether it rectifies frames of this calibration.
    pub fn fits(&self, frame: &StereoFrame) -> bool {
        self.key == (frame.intrinsics, frame.baseline, frame.lens)
    }

    /// Rectifies `frame` in place (it must [`fit`](Rectifier::fits)): its images, its ground
    /// truth, and its numbers — the rectified camera's intrinsics and baseline, an ideal lens,
    /// the rectified left camera's pose.
    pub fn apply(&mut self, frame: &mut StereoFrame) {
        debug_assert!(self.fits(frame), "a rectifier for another calibration");
        let w = frame.intrinsics.width as usize;
        for (eye, image) in [&mut frame.left, &mut frame.right].into_iter().enumerate() {
            let out = &mut self.scratch;
            let n = self.maps[eye].len();
            out.rgb.resize(3 * n, 0);
            out.grey.resize(n, 0);
            let truth = image.depth.len() == n;
            if truth {
                out.depth.resize(n, 0.0);
                out.instance.resize(n, 0);
                out.class.resize(n, 0);
            }
            for (i, t) in self.maps[eye].iter().enumerate() {
                if t.at == u32::MAX {
                    out.rgb[3 * i..3 * i + 3].fill(0);
                    out.grey[i] = 0;
                    if truth {
                        (out.depth[i], out.instance[i], out.class[i]) = (f32::INFINITY, 0, parallax_scene::class::NONE);
                    }
                    continue;
                }
                let a = t.at as usize;
                let weights = [(1.0 - t.wx) * (1.0 - t.wy), t.wx * (1.0 - t.wy), (1.0 - t.wx) * t.wy, t.wx * t.wy];
                let taps = [a, a + 1, a + w, a + w + 1];
                for c in 0..3 {
                    let v: f32 = taps.iter().zip(weights).map(|(&j, wt)| image.rgb[3 * j + c] as f32 * wt).sum();
                    out.rgb[3 * i + c] = v.round().clamp(0.0, 255.0) as u8;
                }
                out.grey[i] = luma(&out.rgb[3 * i..3 * i + 3]);
                if truth {
                    let j = t.near as usize;
                    out.depth[i] = image.depth[j] * t.depth;
                    (out.instance[i], out.class[i]) = (image.instance[j], image.class[j]);
                }
            }
            std::mem::swap(&mut image.rgb, &mut out.rgb);
            std::mem::swap(&mut image.grey, &mut out.grey);
            if truth {
                std::mem::swap(&mut image.depth, &mut out.depth);
                std::mem::swap(&mut image.instance, &mut out.instance);
                std::mem::swap(&mut image.class, &mut out.class);
            }
        }
        let r = &self.rectification;
        frame.intrinsics =
            Intrinsics { fx: r.f as f32, fy: r.f as f32, cx: r.cx as f32, cy: r.cy as f32, ..frame.intrinsics };
        frame.baseline = r.baseline() as f32;
        frame.lens = Lens::IDEAL;
        frame.left_pose *= glam::Affine3A::from_mat3(r.r1.transpose().as_mat3());
    }
}

/// Rectifies frames of any calibration: passes a rectified pair through untouched and keeps
/// the maps of the last calibration it saw.
#[derive(Debug, Clone, Default)]
pub struct Rectify(Option<Rectifier>);

impl Rectify {
    /// `frame` rectified in place (untouched if it already is).
    pub fn apply(&mut self, frame: &mut StereoFrame) {
        if frame.lens.is_ideal() {
            return;
        }
        let r = match self.0.take() {
            Some(r) if r.fits(frame) => self.0.insert(r),
            _ => self.0.insert(Rectifier::new(&frame.intrinsics, frame.baseline, &frame.lens)),
        };
        r.apply(frame);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parallax_types::{Distortion, Rig};

    /// A raw frame of a synthetic scene: a plane at depth 4 m with a grid of bright dots,
    /// drawn through `lens` by the forward model; the rectified frame must show the same dots
    /// where an ideal pinhole would.
    #[test]
    fn rectifying_a_distorted_frame_gives_back_the_pinhole_image() {
        let k = Intrinsics { width: 160, height: 120, fx: 140.0, fy: 140.0, cx: 79.5, cy: 59.5, doffs: 0.0 };
        let lens = Lens {
            distortion: Distortion::BrownConrady([-0.25, 0.05, 0.0, 0.0, 0.0]),
            right_rotation: Default::default(),
        };
        let (w, h) = (160usize, 120usize);
        // The pinhole image: a smooth pattern of the normalised ray.
        let pattern = |x: f64, y: f64| (128.0 + 100.0 * (9.0 * x).sin() * (7.0 * y).cos()) as u8;
        let mut frame =
            StereoFrame::new(&Rig { intrinsics: k, baseline: 0.1, mount: Default::default(), right_pitch: 0.0, lens });
        frame.lens = lens;
        for eye in [&mut frame.left, &mut frame.right] {
            for i in 0..w * h {
                let (xd, yd) = (((i % w) as f64 - 79.5) / 140.0, ((i / w) as f64 - 59.5) / 140.0);
                let Some((x, y)) = lens.distortion.undistort(xd, yd) else { continue };
                let g = pattern(x, y);
                eye.rgb[3 * i..3 * i + 3].fill(g);
                eye.grey[i] = g;
                eye.depth[i] = 4.0;
            }
        }
        Rectify::default().apply(&mut frame);
        assert!(frame.lens.is_ideal() && frame.baseline == 0.1 && frame.intrinsics == k);
        let mut worst = 0i32;
        for i in 0..w * h {
            let (x, y) = (((i % w) as f64 - 79.5) / 140.0, ((i / w) as f64 - 59.5) / 140.0);
            worst = worst.max((frame.left.grey[i] as i32 - pattern(x, y) as i32).abs());
            assert_eq!(frame.left.depth[i], 4.0, "depth through the map at pixel {i}");
        }
        assert!(worst <= 6, "largest grey difference {worst}");
    }
}
