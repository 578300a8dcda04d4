//! Real stereo data in and out, in the Middlebury formats the paper evaluated on:
//! `calib.txt` (camera matrices, `doffs`, `baseline` in mm, `ndisp`) and PFM disparity maps.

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
    Ok(Calib {
        focal_px,
        baseline_m: num("baseline")? / 1000.0,
        doffs: if get.contains_key("doffs") { num("doffs")? } else { 0.0 },
        ndisp: get.contains_key("ndisp").then(|| num("ndisp")).transpose()?.map(|n| n as usize),
    })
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
pub fn read_pfm(path: &Path) -> Result<(usize, usize, Vec<f32>), String> {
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
    let body = bytes.get(at..at + w * h * 4).ok_or_else(bad)?;
    let mut data = vec![0.0; w * h];
    for (i, b) in body.chunks_exact(4).enumerate() {
        let b = [b[0], b[1], b[2], b[3]];
        let (y, x) = (h - 1 - i / w, i % w);
        data[y * w + x] = if little { f32::from_le_bytes(b) } else { f32::from_be_bytes(b) };
    }
    Ok((w, h, data))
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
}
