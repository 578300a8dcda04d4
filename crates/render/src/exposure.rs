//! A sensor that takes time to see: a rolling shutter (`readout_s`: row `r` of `h` captured at
//! `t + r·readout_s/h`), an exposure time (`shutter_s`: each pixel the mean of the scene over
//! it) and eye skew (`eye_skew_s`: the right eye fires later). The frame is composed of
//! renders of the world at sub-frame instants: bands of rows, each at its own instant, and
//! within an exposure an odd number of instants evenly spread, whose middle one gives the
//! ground truth (depth, ids, classes at mid-exposure). Each render goes through the rig's lens
//! ([`Renderer::render`]), so rows are the raw image's rows, as a real sensor reads them out;
//! a band's renders draw and read back its rows alone (`Renderer::render_rows`).

use crate::{DrawItem, Renderer};
use glam::{Quat, Vec3};
use parallax_scene::{Light, Sensor};
use parallax_types::{RigModel, StereoFrame, luma};

/// Bands of rows a rolling shutter is rendered in (at most one per row): at 480 rows, 10 rows
/// each, a staircase of 1/48 of the readout.
pub const BANDS: u32 = 48;

/// Instants an exposure is rendered at (odd, so one is at mid-exposure).
pub const SAMPLES: u32 = 9;

/// The world at one instant, as the renderer draws it: the robot's pose and what is there.
pub struct View {
    pub position: Vec3,
    pub rotation: Quat,
    pub items: Vec<DrawItem>,
}

/// The bands of rows and the instants per exposure a frame of `sensor` with `height` rows is
/// rendered in.
fn instants(sensor: &Sensor, height: u32) -> (usize, usize) {
    let bands = if sensor.readout_s > 0.0 { BANDS.min(height) } else { 1 };
    let samples = if sensor.shutter_s > 0.0 { SAMPLES } else { 1 };
    (bands as usize, samples as usize)
}

/// How many renders a frame of `sensor` takes.
pub fn renders(sensor: &Sensor, height: u32) -> u32 {
    let (bands, samples) = instants(sensor, height);
    let eyes = if sensor.eye_skew_s > 0.0 { 2 } else { 1 };
    (bands * samples) as u32 * eyes
}

/// What a frame over time is composed in, kept from frame to frame: the sub-frame render and
/// the colour sums of both eyes.
#[derive(Default)]
pub(crate) struct Composition {
    render: Option<StereoFrame>,
    sums: Vec<u32>,
}

impl Renderer {
    /// The frame the sensor of `sensor` takes starting now: `view_at(dt)` is the world `dt`
    /// seconds from now. A sensor of one instant (none of the three effects) is a single
    /// [`Renderer::render`] of `view_at(0)`, bit for bit.
    pub fn render_over_time(
        &mut self,
        rigs: &RigModel,
        light: &Light,
        sensor: &Sensor,
        mut view_at: impl FnMut(f64) -> View,
        frame: &mut StereoFrame,
    ) {
        if !sensor.spans_time() {
            let v = view_at(0.0);
            self.render(rigs, light, v.position, v.rotation, &v.items, frame);
            return;
        }
        let (w, h) = (self.width as usize, self.height as usize);
        let (bands, samples) = instants(sensor, self.height);
        let mut composition = std::mem::take(&mut self.composition);
        let mut scratch = composition.render.take().unwrap_or_else(|| StereoFrame::new(&rigs.calibrated));
        let sums = &mut composition.sums;
        sums.clear();
        sums.resize(2 * w * h * 3, 0);
        let right_truth = self.right_truth;
        for band in 0..bands {
            let rows = band * h / bands..(band + 1) * h / bands;
            // The band's middle row's readout instant.
            let start = sensor.readout_s * (rows.start + rows.end - 1) as f64 / 2.0 / h as f64;
            for s in 0..samples {
                let t = start + sensor.shutter_s * (s as f64 + 0.5) / samples as f64;
                let mid = s == samples / 2;
                // One render for both eyes at once, or the right's at its own, later, instant.
                let shots: &[(f64, &[usize])] =
                    if sensor.eye_skew_s > 0.0 { &[(t, &[0]), (t + sensor.eye_skew_s, &[1])] } else { &[(t, &[0, 1])] };
                for &(at, eyes) in shots {
                    let v = view_at(at);
                    // The band's rows of the eyes that fire now alone: a real sensor reads no
                    // others at that instant.
                    let drawn = [eyes.contains(&0), eyes.contains(&1)];
                    self.render_rows(
                        rigs,
                        light,
                        (v.position, v.rotation),
                        &v.items,
                        rows.clone(),
                        drawn,
                        &mut scratch,
                    );
                    for &e in eyes {
                        let (src, dst) =
                            if e == 0 { (&scratch.left, &mut frame.left) } else { (&scratch.right, &mut frame.right) };
                        let px = rows.start * w..rows.end * w;
                        let acc = &mut sums[e * w * h * 3..(e + 1) * w * h * 3];
                        for (a, &c) in acc[px.start * 3..px.end * 3].iter_mut().zip(&src.rgb[px.start * 3..px.end * 3])
                        {
                            *a += c as u32;
                        }
                        if mid && (e == 0 || right_truth) {
                            dst.depth[px.clone()].copy_from_slice(&src.depth[px.clone()]);
                            dst.instance[px.clone()].copy_from_slice(&src.instance[px.clone()]);
                            dst.class[px.clone()].copy_from_slice(&src.class[px.clone()]);
                        }
                    }
                    if mid && band == 0 && eyes.contains(&0) {
                        (frame.intrinsics, frame.baseline, frame.lens, frame.left_pose) =
                            (scratch.intrinsics, scratch.baseline, scratch.lens, scratch.left_pose);
                    }
                }
            }
        }
        let n = samples as u32;
        for (e, image) in [&mut frame.left, &mut frame.right].into_iter().enumerate() {
            let acc = &sums[e * w * h * 3..(e + 1) * w * h * 3];
            for (c, &a) in image.rgb.iter_mut().zip(acc) {
                *c = ((a + n / 2) / n) as u8;
            }
            for (g, px) in image.grey.iter_mut().zip(image.rgb.chunks_exact(3)) {
                *g = luma(px);
            }
        }
        composition.render = Some(scratch);
        self.composition = composition;
    }
}
