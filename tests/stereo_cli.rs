//! `parallax stereo`, the dense pixel-level baseline, on a rendered pair written as files in
//! the Middlebury layout: its disparities against the analytic ones.

use std::process::Command;

fn parallax() -> Command {
    Command::new(env!("CARGO_BIN_EXE_parallax"))
}

#[test]
fn dense_disparity_of_a_rendered_wall_is_analytic() {
    let dir = std::env::temp_dir().join(format!("parallax-stereo-{}", std::process::id()));
    let snap = parallax().args(["snapshot", "scenes/wall_ahead_2ms.toml", "--out"]).arg(&dir).output().unwrap();
    assert!(snap.status.success(), "{}", String::from_utf8_lossy(&snap.stderr));
    // Parallax's rig in Middlebury's calib.txt: f = 554 px, B = 120 mm, doffs = 0.
    std::fs::write(
        dir.join("calib.txt"),
        "cam0=[554 0 319.5; 0 554 239.5; 0 0 1]\ncam1=[554 0 319.5; 0 554 239.5; 0 0 1]\ndoffs=0\nbaseline=120\nwidth=640\nheight=480\nndisp=64\n",
    )
    .unwrap();
    let out = parallax()
        .args(["stereo", "--window", "15"])
        .arg("--left")
        .arg(dir.join("left.png"))
        .arg("--right")
        .arg(dir.join("right.png"))
        .arg("--calib")
        .arg(dir.join("calib.txt"))
        .arg("--out")
        .arg(dir.join("disp.pfm"))
        .arg("--mask")
        .arg(dir.join("mask.png"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (w, h, disp) = parallax_eval::middlebury::read_pfm(&dir.join("disp.pfm")).unwrap();
    assert_eq!((w, h), (640, 480));
    // The wall's face is 8 − 0.1 − 0.3 = 7.6 m from the optical centres: d = f·B/Z.
    let expect = 554.0 * 0.12 / 7.6;
    let class = image::open(dir.join("class_gt.png")).unwrap().to_luma8();
    let wall: Vec<f32> = class
        .as_raw()
        .iter()
        .zip(&disp)
        .filter(|(c, d)| **c == 2 * 40 && d.is_finite())
        .map(|(_, d)| *d)
        .collect();
    assert!(wall.len() > 20_000, "{} valid wall pixels", wall.len());
    let good = wall.iter().filter(|d| (*d - expect).abs() <= 0.5).count();
    assert!(good as f64 > 0.95 * wall.len() as f64, "{good} of {} within 0.5 px of {expect}", wall.len());
    let _ = std::fs::remove_dir_all(dir);
}
