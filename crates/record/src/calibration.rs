//! The rig's calibration as OpenCV's `cv::FileStorage` YAML (`calibration.yaml`): what
//! `cv2.FileStorage(path, cv2.FILE_STORAGE_READ).getNode(name).mat()` reads, so that OpenCV can
//! undistort and rectify the raw images of `parallax snapshot` (`cv2.initUndistortRectifyMap`)
//! exactly as the detector does.

use parallax_types::{Rectification, Rig};
use std::fmt::Write;

/// The calibration of `rig` (its intrinsics, baseline, lens, and the eyes' relative
/// orientation — a right-eye pitch error too), as OpenCV's YAML: per eye `camera_matrix_{left,right}` and `distortion_coefficients_{left,right}`
/// (the left eye's also as plain `camera_matrix` / `distortion_coefficients`, the names of a
/// one-camera calibration file), `distortion_model` (`plumb_bob`, or `equidistant` for
/// `cv2.fisheye`), `R`, `T` (left → right, m) and the rectification `R1`, `R2`, `P1`, `P2`, `Q`
/// as `cv2.stereoRectify` defines them, with the camera matrix kept as the rectified one.
pub fn opencv_yaml(rig: &Rig) -> String {
    let (k, lens) = (&rig.intrinsics, rig.stereo_lens());
    let r = Rectification::new(k, rig.baseline as f64, &lens);
    let camera = [k.fx as f64, 0.0, k.cx as f64, 0.0, k.fy as f64, k.cy as f64, 0.0, 0.0, 1.0];
    let (model, coefficients) = lens.distortion.opencv();
    let row_major = |m: glam::DMat3| m.transpose().to_cols_array();
    let [p1, p2] = r.projections();
    let mut out = String::from("%YAML:1.0\n---\n");
    writeln!(out, "image_width: {}\nimage_height: {}", k.width, k.height).expect("a string");
    writeln!(out, "distortion_model: \"{model}\"").expect("a string");
    let mut matrix = |name: &str, rows: usize, cols: usize, data: &[f64]| {
        let values: Vec<String> = data.iter().map(|v| format!("{v:.17e}")).collect();
        writeln!(
            out,
            "{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]",
            values.join(", ")
        )
        .expect("a string");
    };
    matrix("camera_matrix", 3, 3, &camera);
    matrix("distortion_coefficients", 1, coefficients.len(), &coefficients);
    for eye in ["left", "right"] {
        matrix(&format!("camera_matrix_{eye}"), 3, 3, &camera);
        matrix(&format!("distortion_coefficients_{eye}"), 1, coefficients.len(), &coefficients);
    }
    matrix("R", 3, 3, &row_major(r.r));
    matrix("T", 3, 1, &r.t.to_array());
    matrix("R1", 3, 3, &row_major(r.r1));
    matrix("R2", 3, 3, &row_major(r.r2));
    matrix("P1", 3, 4, &p1);
    matrix("P2", 3, 4, &p2);
    matrix("Q", 4, 4, &r.q());
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use parallax_types::{Distortion, Intrinsics, Lens};

    #[test]
    fn the_file_holds_every_matrix_in_opencv_s_layout() {
        let k = Intrinsics { width: 640, height: 480, fx: 554.0, fy: 554.0, cx: 319.5, cy: 239.5, doffs: 0.0 };
        let lens = Lens { distortion: Distortion::BrownConrady([-0.3, 0.1, 0.0, 0.0, 0.0]), ..Lens::IDEAL };
        let y = opencv_yaml(&Rig { intrinsics: k, baseline: 0.12, mount: Default::default(), right_pitch: 0.0, lens });
        assert!(y.starts_with("%YAML:1.0\n---\n"));
        for name in ["camera_matrix", "distortion_coefficients_right", "R", "T", "R1", "R2", "P1", "P2", "Q"] {
            assert!(y.contains(&format!("\n{name}: !!opencv-matrix\n")), "{name} missing");
        }
        assert!(y.contains("   rows: 3\n   cols: 4\n   dt: d\n   data: [ 5.54"), "P1 row-major");
        // P2's Tx is −f·B.
        assert!(y.contains(&format!("{:.17e}", -554.0 * 0.12f32 as f64)), "{y}");
    }
}
