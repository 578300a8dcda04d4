//! Real stereo data in and out, in the Middlebury formats the paper evaluated on:
//! `calib.txt` (camera matrices, `doffs`, `baseline` in mm, `ndisp`) and PFM disparity maps,
//! and Middlebury's bad-pixel score of a disparity map against the ground truth.

use crate::EvalError;
use parallax_types::{CameraImage, Intrinsics, StereoFrame};
use std::io::Write;
use std::path::Path;

/// What a Middlebury `calib.txt` says about a rectified pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calib {
    /// Focal length (pixels), from `cam0`.
    pub focal_px: f64,
    /// Baseline (m; the file gives mm).
    pub baseline_m: f64,
    /// x-difference of the principal points (pixels): `Z = f·B / (d + doffs)`.
    pub doffs: f64,
    /// A bound on the disparities (`ndisp`).
    pub ndisp: Option<usize>,
}

/// Parses `calib.txt` text; `file` names it in errors.
pub fn parse_calib(text: &str, file: &Path) -> Result<Calib, String> {
    let mut get = std::collections::BTreeMap::new();
    for (n, line) in text.lines().enumerate() {
        if let Some((k, v)) = line.split_once('=') {
            get.insert(k.trim(), (n + 1, v.trim()));
        }
    }
    let num = |k: &str| -> Result<f64, String> {
        let (line, v) =
            get.get(k).ok_or_else(|| format!("{}: no `{k}=` line (a Middlebury calib.txt?)", file.display()))?;
        v.parse().map_err(|_| format!("{}:{line}: `{k}` is not a number: {v}", file.display()))
    };
    let (line, cam0) =
        get.get("cam0").ok_or_else(|| format!("{}: no `cam0=[f 0 cx; 0 f cy; 0 0 1]` line", file.display()))?;
    let focal_px = cam0
        .trim_start_matches('[')
        .split_whitespace()
        .next()
        .and_then(|f| f.parse().ok())
        .ok_or_else(|| format!("{}:{line}: cannot read the focal length from cam0 = {cam0}", file.display()))?;
    let at = |k: &str| format!("{}:{}", file.display(), get.get(k).map_or(0, |(line, _)| *line));
    let positive = |k: &str, v: f64| -> Result<f64, String> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(format!("{}: `{k}` must be a finite number > 0, got {v}", at(k)))
        }
    };
    if !(focal_px > 0.0 && f64::is_finite(focal_px)) {
        return Err(format!("{}:{line}: the focal length in cam0 must be > 0, got {focal_px}", file.display()));
    }
    let doffs = if get.contains_key("doffs") { num("doffs")? } else { 0.0 };
    if !doffs.is_finite() {
        return Err(format!("{}: `doffs` must be finite, got {doffs}", at("doffs")));
    }
    let ndisp = match get.contains_key("ndisp").then(|| num("ndisp")).transpose()? {
        Some(n) if n >= 1.0 && n.fract() == 0.0 && n <= 65_536.0 => Some(n as usize),
        Some(n) => return Err(format!("{}: `ndisp` must be a whole number from 1 to 65536, got {n}", at("ndisp"))),
        None => None,
    };
    Ok(Calib { focal_px, baseline_m: positive("baseline", num("baseline")?)? / 1000.0, doffs, ndisp })
}

/// A rectified pair read from image files, with its calibration.
pub struct Pair {
    pub left: CameraImage,
    pub right: CameraImage,
    pub width: u32,
    pub height: u32,
    pub calib: Calib,
}

/// Reads a rectified pair (any format the `image` crate reads; colour or grey) and its
/// Middlebury `calib.txt`. Errors are one line naming the file.
pub fn read_pair(left: &Path, right: &Path, calib: &Path) -> Result<Pair, EvalError> {
    pair(left, right, calib).map_err(EvalError::Input)
}

fn pair(left: &Path, right: &Path, calib: &Path) -> Result<Pair, String> {
    let text = std::fs::read_to_string(calib).map_err(|e| format!("{}: cannot read: {e}", calib.display()))?;
    let calib = parse_calib(&text, calib)?;
    let camera = |p: &Path| -> Result<(CameraImage, u32, u32), String> {
        let img = image::open(p).map_err(|e| format!("{}: cannot read the image: {e}", p.display()))?.to_rgb8();
        let (w, h) = img.dimensions();
        let rgb = img.into_raw();
        let grey = rgb.chunks_exact(3).map(parallax_types::luma).collect();
        Ok((CameraImage { rgb, grey, ..Default::default() }, w, h))
    };
    let ((l, w, h), (r, w2, h2)) = (camera(left)?, camera(right)?);
    if (w, h) != (w2, h2) {
        return Err(format!("{} is {w}×{h} but {} is {w2}×{h2}", left.display(), right.display()));
    }
    Ok(Pair { left: l, right: r, width: w, height: h, calib })
}

impl Pair {
    /// The pair as the detector's input: principal point at the image centre, the left
    /// eye at the origin, time 0.
    pub fn into_frame(self) -> StereoFrame {
        let (w, h, c) = (self.width, self.height, self.calib);
        let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
        let (fx, doffs) = (c.focal_px as f32, c.doffs as f32);
        StereoFrame {
            time: 0.0,
            intrinsics: Intrinsics { width: w, height: h, fx, fy: fx, cx, cy, doffs },
            baseline: c.baseline_m as f32,
            left_pose: glam::Affine3A::IDENTITY,
            lens: Default::default(),
            left: self.left,
            right: self.right,
        }
    }
}

/// Reads a segmentation of a `width` × `height` image from a label image: each distinct RGB
/// colour (`r | g << 8 | b << 16`) one segment, 0 (black) none; every segment an obstacle-class
/// object. Errors are one line naming the file.
pub fn read_labels(path: &Path, width: u32, height: u32) -> Result<parallax_types::Segmentation, EvalError> {
    let img = image::open(path)
        .map_err(|e| EvalError::Input(format!("{}: cannot read the image: {e}", path.display())))?
        .to_rgb8();
    if img.dimensions() != (width, height) {
        return Err(EvalError::Input(format!("{} is not {width}×{height}", path.display())));
    }
    let values: Vec<u32> =
        img.as_raw().chunks_exact(3).map(|c| c[0] as u32 | (c[1] as u32) << 8 | (c[2] as u32) << 16).collect();
    Ok(parallax_types::Segmentation::from_label_image(&values, width, height, parallax_scene::class::BOX))
}

/// Writes a single-channel PFM (`Pf`, little-endian, rows bottom to top); `inf` marks
/// invalid pixels, as in the Middlebury ground truth.
pub fn write_pfm(path: &Path, width: usize, height: usize, data: &[f32]) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    write!(out, "Pf\n{width} {height}\n-1.0\n")?;
    for y in (0..height).rev() {
        for &v in &data[y * width..(y + 1) * width] {
            out.write_all(&(if v.is_nan() { f32::INFINITY } else { v }).to_le_bytes())?;
        }
    }
    out.flush()
}

/// Reads a single-channel PFM written by [`write_pfm`] or Middlebury (either byte order).
pub fn read_pfm(path: &Path) -> Result<(usize, usize, Vec<f32>), EvalError> {
    pfm(path).map_err(EvalError::Input)
}

fn pfm(path: &Path) -> Result<(usize, usize, Vec<f32>), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let bad = || format!("{}: not a single-channel PFM file", path.display());
    let mut fields = vec![];
    let mut at = 0;
    while fields.len() < 4 && at < bytes.len() {
        while at < bytes.len() && bytes[at].is_ascii_whitespace() {
            at += 1;
        }
        let start = at;
        while at < bytes.len() && !bytes[at].is_ascii_whitespace() {
            at += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[start..at]).into_owned());
    }
    at += 1; // the single whitespace byte after the scale
    if fields.len() < 4 || fields[0] != "Pf" {
        return Err(bad());
    }
    let (w, h): (usize, usize) = (fields[1].parse().map_err(|_| bad())?, fields[2].parse().map_err(|_| bad())?);
    let little = fields[3].parse::<f32>().map_err(|_| bad())? < 0.0;
    let end = w.checked_mul(h).and_then(|n| n.checked_mul(4)).and_then(|n| n.checked_add(at)).ok_or_else(bad)?;
    let body = bytes.get(at..end).ok_or_else(bad)?;
    let mut data = vec![0.0; w * h];
    for (i, b) in body.chunks_exact(4).enumerate() {
        let b = [b[0], b[1], b[2], b[3]];
        let (y, x) = (h - 1 - i / w, i % w);
        data[y * w + x] = if little { f32::from_le_bytes(b) } else { f32::from_be_bytes(b) };
    }
    Ok((w, h, data))
}

/// Middlebury's bad-pixel score: over the pixels with a finite ground truth, those whose
/// estimate is missing (NaN or infinite) or off by more than the threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadPixels {
    /// Pixels with a finite ground truth.
    pub scored: usize,
    /// Of those, the ones with an estimate.
    pub estimated: usize,
    /// Of those, missing or off by more than the threshold.
    pub bad: usize,
}

impl BadPixels {
    /// Bad pixels in % of the scored ones (missing counted as bad), `None` with nothing to score.
    pub fn bad_percent(&self) -> Option<f64> {
        (self.scored > 0).then(|| 100.0 * self.bad as f64 / self.scored as f64)
    }

    /// Estimated pixels in % of the scored ones.
    pub fn density_percent(&self) -> Option<f64> {
        (self.scored > 0).then(|| 100.0 * self.estimated as f64 / self.scored as f64)
    }
}

/// Scores `estimate` against `truth` (same size, row-major): bad-`threshold` in Middlebury's
/// sense, e.g. bad-2.0 for `threshold` = 2 px.
///
/// # Panics
/// If the maps' lengths differ.
pub fn bad_pixels(estimate: &[f32], truth: &[f32], threshold: f32) -> BadPixels {
    assert_eq!(estimate.len(), truth.len(), "disparity maps of different sizes");
    let mut score = BadPixels { scored: 0, estimated: 0, bad: 0 };
    for (&e, &t) in estimate.iter().zip(truth).filter(|(_, t)| t.is_finite()) {
        score.scored += 1;
        score.estimated += e.is_finite() as usize;
        score.bad += !(e.is_finite() && (e - t).abs() <= threshold) as usize;
    }
    score
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_middlebury_calib() {
        let text = "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\ncam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\ndoffs=131.111\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=280\n";
        let c = parse_calib(text, Path::new("calib.txt")).unwrap();
        assert_eq!(c, Calib { focal_px: 3997.684, baseline_m: 0.193001, doffs: 131.111, ndisp: Some(280) });
        let e = parse_calib("cam0=[1 0 0; 0 1 0; 0 0 1]\nbaseline=abc\n", Path::new("c.txt")).unwrap_err();
        assert_eq!(e, "c.txt:2: `baseline` is not a number: abc");
        let cam0 = "cam0=[100 0 0; 0 100 0; 0 0 1]\n";
        for (rest, why) in [
            ("baseline=0\n", "c.txt:2: `baseline` must be a finite number > 0, got 0"),
            ("baseline=-5\n", "c.txt:2: `baseline` must be a finite number > 0, got -5"),
            ("baseline=5\nndisp=0\n", "c.txt:3: `ndisp` must be a whole number from 1 to 65536, got 0"),
            ("baseline=5\nndisp=2.5\n", "c.txt:3: `ndisp` must be a whole number from 1 to 65536, got 2.5"),
            ("baseline=5\ndoffs=inf\n", "c.txt:3: `doffs` must be finite, got inf"),
        ] {
            assert_eq!(parse_calib(&format!("{cam0}{rest}"), Path::new("c.txt")).unwrap_err(), why, "{rest}");
        }
        let e = parse_calib("cam0=[0 0 0; 0 0 0; 0 0 1]\nbaseline=5\n", Path::new("c.txt")).unwrap_err();
        assert_eq!(e, "c.txt:1: the focal length in cam0 must be > 0, got 0");
    }

    #[test]
    fn pfm_round_trips_with_invalid_pixels() {
        let p = std::env::temp_dir().join(format!("parallax-pfm-{}.pfm", std::process::id()));
        write_pfm(&p, 3, 2, &[1.0, 2.5, f32::NAN, 4.0, 5.0, 6.0]).unwrap();
        let (w, h, d) = read_pfm(&p).unwrap();
        assert_eq!((w, h), (3, 2));
        assert_eq!(&d[..2], &[1.0, 2.5]);
        assert!(d[2].is_infinite());
        assert_eq!(&d[3..], &[4.0, 5.0, 6.0]);
        let _ = std::fs::remove_file(p);
    }

    #[test]
    fn bad_pixels_count_missing_as_bad_and_skip_pixels_without_truth() {
        let inf = f32::INFINITY;
        // Truth: 4 scored pixels (one has none). Estimates: exact, 2.0 off (not bad: "more
        // than"), 2.5 off, missing (NaN), and one where the truth has none.
        let truth = [10.0, 10.0, 10.0, 10.0, inf];
        let estimate = [10.0, 12.0, 7.5, f32::NAN, 3.0];
        let s = bad_pixels(&estimate, &truth, 2.0);
        assert_eq!(s, BadPixels { scored: 4, estimated: 3, bad: 2 });
        assert_eq!(s.bad_percent(), Some(50.0));
        assert_eq!(s.density_percent(), Some(75.0));
        // An infinite estimate is missing too; a tighter threshold makes the 2 px one bad.
        assert_eq!(bad_pixels(&[inf, 12.0], &[10.0, 10.0], 1.0), BadPixels { scored: 2, estimated: 1, bad: 2 });
        let none = bad_pixels(&[1.0], &[inf], 2.0);
        assert_eq!((none.bad_percent(), none.density_percent()), (None, None));
    }
}
