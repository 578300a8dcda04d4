//! `parallax stereo`, the dense pixel-level baseline, on a rendered pair written as files in
//! the Middlebury layout: its disparities against the analytic ones.

use std::process::Command;

fn parallax() -> Command {
    Command::new(env!("CARGO_BIN_EXE_parallax"))
}

/// `--left … --right … --calib …` of a snapshot folder with a calib.txt.
fn pair(dir: &std::path::Path) -> Vec<std::ffi::OsString> {
    let mut a = vec![];
    for (flag, file) in [("--left", "left.png"), ("--right", "right.png"), ("--calib", "calib.txt")] {
        a.push(flag.into());
        a.push(dir.join(file).into_os_string());
    }
    a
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
        .args(pair(&dir))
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
    let wall: Vec<f32> =
        class.as_raw().iter().zip(&disp).filter(|(c, d)| **c == 2 * 40 && d.is_finite()).map(|(_, d)| *d).collect();
    assert!(wall.len() > 20_000, "{} valid wall pixels", wall.len());
    let good = wall.iter().filter(|d| (*d - expect).abs() <= 0.5).count();
    assert!(good as f64 > 0.95 * wall.len() as f64, "{good} of {} within 0.5 px of {expect}", wall.len());
    // `--gt`: scored against itself, nothing is bad and every pixel with a truth is matched;
    // a truth of another size is one line and exit 2, before any matching.
    let scored = |gt: &std::path::Path| {
        parallax()
            .arg("stereo")
            .args(pair(&dir))
            .arg("--out")
            .arg(dir.join("again.pfm"))
            .arg("--gt")
            .arg(gt)
            .output()
            .unwrap()
    };
    let o = scored(&dir.join("disp.pfm"));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("bad-1.0 0.0 %, bad-2.0 0.0 %, bad-4.0 0.0 %") && stdout.contains("100.0 % of them matched"),
        "{stdout}"
    );
    std::fs::remove_file(dir.join("again.pfm")).unwrap();
    parallax_eval::middlebury::write_pfm(&dir.join("small.pfm"), 2, 2, &[1.0; 4]).unwrap();
    let o = scored(&dir.join("small.pfm"));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.trim().ends_with("the ground truth is 2×2, the pair 640×480") && stderr.trim().lines().count() == 1,
        "{stderr}"
    );
    assert!(!dir.join("again.pfm").exists(), "nothing matched or written for a bad truth");
    // Middlebury's doffs enters the depth as Z = f·B/(d + doffs): with doffs = 18 px the wall's
    // 8.75 px read 66.48/26.75 = 2.49 m, inside a 3 m threshold (without it: 7.6 m, outside).
    let with_doffs = |doffs: f64, name: &str| {
        let calib = dir.join(format!("calib-{name}.txt"));
        std::fs::write(
            &calib,
            format!(
                "cam0=[554 0 319.5; 0 554 239.5; 0 0 1]\ndoffs={doffs}\nbaseline=120\nwidth=640\nheight=480\nndisp=64\n"
            ),
        )
        .unwrap();
        let mask = dir.join(format!("mask-{name}.png"));
        let o = parallax()
            .args(["stereo", "--window", "15", "--threshold", "3.0", "--left"])
            .arg(dir.join("left.png"))
            .arg("--right")
            .arg(dir.join("right.png"))
            .arg("--calib")
            .arg(&calib)
            .arg("--out")
            .arg(dir.join(format!("disp-{name}.pfm")))
            .arg("--mask")
            .arg(&mask)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let m = image::open(&mask).unwrap().to_luma8();
        let on_wall = class.as_raw().iter().zip(m.as_raw()).filter(|(c, _)| **c == 2 * 40);
        let (n, flagged) = on_wall.fold((0, 0), |(n, f), (_, &v)| (n + 1, f + (v == 255) as usize));
        flagged as f64 / n as f64
    };
    let near = with_doffs(18.0, "near");
    assert!(near > 0.8, "doffs = 18: {:.1} % of the wall within 3 m", near * 100.0);
    let far = with_doffs(0.0, "zero");
    assert!(far < 0.01, "doffs = 0: {:.1} % of the wall within 3 m", far * 100.0);
    // A window whose costs would overflow 16 bits is refused up front, and nothing is written.
    let big =
        parallax().args(["stereo", "--window", "17"]).args(pair(&dir)).arg("--out").arg(dir.join("big.pfm")).output();
    let big = big.unwrap();
    assert_eq!(big.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&big.stderr).trim(),
        "error: --window must be an odd number between 3 and 15 (the costs are 16-bit) (got 17)"
    );
    assert!(!dir.join("big.pfm").exists());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn object_level_detector_on_image_files() {
    let dir = std::env::temp_dir().join(format!("parallax-detect-{}", std::process::id()));
    let snap = parallax().args(["snapshot", "scenes/box_ahead_2ms.toml", "--out"]).arg(&dir).output().unwrap();
    assert!(snap.status.success(), "{}", String::from_utf8_lossy(&snap.stderr));
    std::fs::write(dir.join("calib.txt"), "cam0=[554 0 319.5; 0 554 239.5; 0 0 1]\ndoffs=0\nbaseline=120\nndisp=128\n")
        .unwrap();
    // A label image holding just the box (class 3 is written as 3 × 40 in class_gt.png).
    let class = image::open(dir.join("class_gt.png")).unwrap().to_luma8();
    let labels: Vec<u8> = class.as_raw().iter().map(|&c| if c == 120 { 7 } else { 0 }).collect();
    image::save_buffer(dir.join("labels.png"), &labels, 640, 480, image::ColorType::L8).unwrap();
    let run = |threshold: &str| {
        let out = parallax()
            .args(["detect", "--threshold", threshold])
            .args(pair(&dir))
            .arg("--segmentation")
            .arg(dir.join("labels.png"))
            .arg("--out")
            .arg(dir.join("mask.png"))
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    // The box's front face is 7 − 0.3 − 0.3 = 6.4 m from the optical centres.
    let out = run("10");
    let line = out.lines().find(|l| l.starts_with("object")).unwrap();
    let depth: f64 = line.split("depth").nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap();
    assert!((depth - 6.4).abs() < 0.32, "{line}");
    assert!(line.contains("OBSTACLE"), "{line}");
    let mask = image::open(dir.join("mask.png")).unwrap().to_luma8();
    assert!(mask.as_raw().iter().filter(|&&v| v == 255).count() > 1000);
    assert!(!run("2.5").contains("OBSTACLE"), "6.4 m is beyond 2.5 m");
    // With doffs = 10.4 px the box's 10.4 px of disparity read f·B/(d + doffs) = 3.2 m.
    std::fs::write(
        dir.join("calib.txt"),
        "cam0=[554 0 319.5; 0 554 239.5; 0 0 1]\ndoffs=10.4\nbaseline=120\nndisp=128\n",
    )
    .unwrap();
    let out = run("10");
    let line = out.lines().find(|l| l.starts_with("object")).unwrap();
    let depth: f64 = line.split("depth").nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap();
    assert!((depth - 3.2).abs() < 0.16, "{line}");
    // A window whose 16-bit costs would wrap is refused, as for `parallax stereo`.
    let big = parallax()
        .args(["detect", "--window", "17"])
        .args(pair(&dir))
        .arg("--segmentation")
        .arg(dir.join("labels.png"))
        .arg("--out")
        .arg(dir.join("big.png"))
        .output()
        .unwrap();
    assert_eq!(big.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&big.stderr).trim(),
        "error: --window must be an odd number between 3 and 15 (the costs are 16-bit) (got 17)"
    );
    assert!(!dir.join("big.png").exists());
    // The GT segmenter needs the renderer's ground truth: refused in one line, no panic.
    let gt =
        parallax().args(["detect", "--segmenter", "gt"]).args(pair(&dir)).arg("--out").arg(dir.join("gt.png")).output();
    let gt = gt.unwrap();
    let stderr = String::from_utf8_lossy(&gt.stderr);
    assert_eq!(gt.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.starts_with("error: --segmenter gt needs the renderer's ground truth") && stderr.lines().count() == 1,
        "{stderr}"
    );
    // A model with COCO's 133 classes (crates/panoptic/tests/fixtures/coco_rows.onnx: sky,
    // a band of fence, road) runs with --classes coco, its fence an object of class fence;
    // read as the parallax table it is refused in one line.
    let coco = |classes: &[&str]| {
        parallax()
            .args(["detect", "--segmenter", "crates/panoptic/tests/fixtures/coco_rows.onnx"])
            .args(classes)
            .args(pair(&dir))
            .arg("--out")
            .arg(dir.join("coco.png"))
            .output()
            .unwrap()
    };
    let o = coco(&["--classes", "coco"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let objects: Vec<&str> = stdout.lines().filter(|l| l.starts_with("object")).collect();
    assert!(objects.len() == 1 && objects[0].contains("fence"), "{stdout}");
    let o = coco(&[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("expected [1, 2 to 16, h, w]") && stderr.lines().count() == 1, "{stderr}");
    let _ = std::fs::remove_dir_all(dir);
}
