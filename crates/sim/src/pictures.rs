//! The pictures a run keeps as evidence, so that a report can show them without running
//! anything again: every processed frame's left image with the detector's verdict drawn on it
//! (the obstacle mask tinted red, each keypoint a cross — green with a depth, yellow without),
//! at most [`PICTURE_WIDTH`] pixels wide; at the end the run gives back its first frame and
//! its decisive one (the cause's frame: for a frame the sensor dropped, the next one it did
//! not).
//!
//! Pure pixels: no encoding, no files (whoever keeps them writes them).

use parallax_types::{Detections, StereoFrame};

/// Pictures are at most this wide (px): a frame wider than this is shrunk by the smallest
/// whole factor that fits, averaging each block of pixels. 320 × 240 RGB is 230 KB a frame.
pub const PICTURE_WIDTH: u32 = 320;

/// One processed frame as the detector saw it and what the controller decided.
#[derive(Debug, Clone, PartialEq)]
pub struct Picture {
    /// The frame's capture time (s).
    pub time: f64,
    /// The controller's decision on this frame.
    pub brake: bool,
    pub width: u32,
    pub height: u32,
    /// RGB8, 3 bytes per pixel.
    pub rgb: Vec<u8>,
}

/// What a run gives back of its pictures.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Pictures {
    /// The first processed frame.
    pub first: Option<Picture>,
    /// The decisive frame of the run's cause, when it has one.
    pub decisive: Option<Picture>,
}

/// `frame`'s left image, shrunk to at most [`PICTURE_WIDTH`] wide, with `detections` drawn.
pub fn picture(frame: &StereoFrame, detections: &Detections, brake: bool) -> Picture {
    let (w, h) = (frame.intrinsics.width as usize, frame.intrinsics.height as usize);
    let k = w.div_ceil(PICTURE_WIDTH as usize).max(1);
    let (pw, ph) = (w / k, h / k);
    let mut rgb = vec![0u8; pw * ph * 3];
    let (src, mask) = (&frame.left.rgb, &detections.mask.data);
    for y in 0..ph {
        for x in 0..pw {
            let (mut sum, mut masked) = ([0u32; 3], 0usize);
            for v in y * k..(y + 1) * k {
                for u in x * k..(x + 1) * k {
                    let i = v * w + u;
                    for (s, &c) in sum.iter_mut().zip(&src[3 * i..3 * i + 3]) {
                        *s += c as u32;
                    }
                    masked += (mask[i] > 0) as usize;
                }
            }
            let n = (k * k) as u32;
            let mut px = sum.map(|s| ((s + n / 2) / n) as u8);
            // Tinted where at least half the block is in the mask.
            if 2 * masked >= k * k {
                px = [px[0] / 2 + 127, px[1] / 2, px[2] / 2];
            }
            rgb[3 * (y * pw + x)..3 * (y * pw + x) + 3].copy_from_slice(&px);
        }
    }
    for p in detections.objects.iter().flat_map(|o| &o.keypoints) {
        let colour = if p.depth.is_some() { [40, 230, 40] } else { [250, 220, 0] };
        let (x, y) = ((p.x / k as f32).round() as i64, (p.y / k as f32).round() as i64);
        for d in -3i64..=3 {
            for (px, py) in [(x + d, y), (x, y + d)] {
                if (0..pw as i64).contains(&px) && (0..ph as i64).contains(&py) {
                    let i = (py as usize * pw + px as usize) * 3;
                    rgb[i..i + 3].copy_from_slice(&colour);
                }
            }
        }
    }
    Picture { time: frame.time, brake, width: pw as u32, height: ph as u32, rgb }
}

/// Every processed frame's picture, kept while the run runs.
#[derive(Default)]
pub(crate) struct Album(Vec<Picture>);

impl Album {
    pub fn keep(&mut self, picture: Picture) {
        self.0.push(picture);
    }

    /// The first picture and, for a cause decided at `decisive` (s), the first picture taken
    /// at or after it (within half a frame of `frame_period`).
    pub fn pictures(self, decisive: Option<f64>, frame_period: f64) -> Pictures {
        let first = self.0.first().cloned();
        let decisive = decisive.and_then(|t| self.0.into_iter().find(|p| p.time > t - frame_period / 2.0));
        Pictures { first, decisive }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parallax_types::{Keypoint, ObjectDetection, ObstacleMask, Rig};

    fn frame(width: u32, height: u32) -> StereoFrame {
        let scene = parallax_scene::Scene::from_str_named(
            &format!("[rig]\nwidth = {width}\nheight = {height}\n"),
            std::path::Path::new("p.toml"),
        )
        .unwrap();
        let mut f = StereoFrame::new(&Rig::from_scene(&scene));
        for (i, px) in f.left.rgb.chunks_exact_mut(3).enumerate() {
            let (x, y) = (i % width as usize, i / width as usize);
            px.copy_from_slice(&[(x % 256) as u8, (y % 256) as u8, 100]);
        }
        f
    }

    #[test]
    fn a_wide_frame_is_shrunk_by_a_whole_factor_with_its_mask_and_keypoints() {
        let f = frame(640, 480);
        let mut mask = ObstacleMask { width: 640, height: 480, data: vec![0; 640 * 480] };
        // The left half of the rows 100..200 is an obstacle.
        for y in 100..200 {
            mask.data[y * 640..y * 640 + 320].fill(1);
        }
        let point = |x, y, depth: Option<f32>| Keypoint {
            kind: parallax_types::KeypointKind::Centroid,
            x,
            y,
            disparity: Err(parallax_types::MatchFailure::Unreported),
            depth,
            nearer_than: None,
            ray: [0.0, 0.0, 1.0],
            camera: None,
        };
        let (with, without) = (point(100.0, 150.0, Some(3.0)), point(400.0, 300.0, None));
        let object = ObjectDetection {
            label: 1,
            class: 1,
            area: 1,
            keypoints: [with, without, without, without, without],
            depth: Some(3.0),
            unmeasured: false,
            obstacle: true,
            closing_speed: None,
            keypoints_placed: false,
        };
        let p = picture(&f, &Detections { objects: vec![object], mask }, true);
        assert_eq!((p.width, p.height, p.rgb.len()), (320, 240, 320 * 240 * 3));
        let at = |x: usize, y: usize| &p.rgb[3 * (y * 320 + x)..3 * (y * 320 + x) + 3];
        // Pixel (10, 10) averages source x 20–21 (20.5 → 21 rounded), y 20–21: untinted.
        assert_eq!(at(10, 10), [21, 21, 100]);
        // Inside the mask: tinted red.
        assert_eq!(at(10, 60), [21 / 2 + 127, 121 / 2, 50]);
        // The keypoints, halved: green with a depth, yellow without.
        assert_eq!(at(50, 75), [40, 230, 40]);
        assert_eq!(at(203, 150), [250, 220, 0]);
        assert!(p.brake);
    }

    #[test]
    fn a_narrow_frame_is_kept_as_it_is() {
        let f = frame(320, 240);
        let mask = ObstacleMask { width: 320, height: 240, data: vec![0; 320 * 240] };
        let p = picture(&f, &Detections { objects: vec![], mask }, false);
        assert_eq!(p.rgb, f.left.rgb);
    }

    #[test]
    fn the_decisive_picture_is_the_first_taken_at_or_after_the_cause() {
        let mut album = Album::default();
        for (k, time) in [0.0, 0.05, 0.15, 0.2].into_iter().enumerate() {
            album.keep(Picture { time, brake: k == 3, width: 1, height: 1, rgb: vec![k as u8; 3] });
        }
        let at = |t: Option<f64>| Album(album.0.clone()).pictures(t, 0.05);
        assert_eq!(at(None).first.unwrap().time, 0.0);
        assert!(at(None).decisive.is_none());
        assert_eq!(at(Some(0.05)).decisive.unwrap().time, 0.05);
        // 0.1 was dropped: the next frame taken.
        assert_eq!(at(Some(0.1)).decisive.unwrap().time, 0.15);
        assert!(at(Some(0.3)).decisive.is_none());
    }
}
