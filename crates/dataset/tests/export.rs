//! The COCO panoptic export: well-formed, consistent with its PNGs, and the same every time.

use parallax_dataset::{Family, export};
use parallax_render::Backend;

fn files(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut out = vec![];
    for sub in ["images", "panoptic"] {
        let mut names: Vec<_> = std::fs::read_dir(dir.join(sub)).unwrap().map(|e| e.unwrap().path()).collect();
        names.sort();
        out.extend(names.into_iter().map(|p| (p.display().to_string(), std::fs::read(p).unwrap())));
    }
    out.push(("json".into(), std::fs::read(dir.join("panoptic.json")).unwrap()));
    out
}

#[test]
fn export_is_well_formed_and_deterministic() {
    let base = std::env::temp_dir().join(format!("parallax-ds-{}", std::process::id()));
    let (a, b) = (base.join("a"), base.join("b"));
    export(&a, &Family::default(), 4, 9, Backend::Auto, |_| {}).unwrap();
    export(&b, &Family::default(), 4, 9, Backend::Auto, |_| {}).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.len(), fb.len());
    for ((_, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(x == y, "same seed, same bytes");
    }

    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(a.join("panoptic.json")).unwrap()).unwrap();
    let cats = json["categories"].as_array().unwrap();
    assert_eq!(cats.len(), 5);
    assert_eq!(cats.iter().filter(|c| c["isthing"] == 1).count(), 3);
    let anns = json["annotations"].as_array().unwrap();
    assert_eq!(anns.len(), 4);
    for ann in anns {
        let png = image::open(a.join("panoptic").join(ann["file_name"].as_str().unwrap())).unwrap().to_rgb8();
        let (w, h) = png.dimensions();
        let ids: Vec<u32> = png.pixels().map(|p| p[0] as u32 + 256 * p[1] as u32 + 65536 * p[2] as u32).collect();
        let mut total = ids.iter().filter(|&&i| i == 0).count() as u64;
        for s in ann["segments_info"].as_array().unwrap() {
            let id = s["id"].as_u64().unwrap() as u32;
            let area = ids.iter().filter(|&&i| i == id).count() as u64;
            assert_eq!(s["area"].as_u64().unwrap(), area, "area of segment {id}");
            assert_eq!(s["iscrowd"], 0);
            let bb: Vec<u64> = s["bbox"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
            assert!(bb[0] + bb[2] <= w as u64 && bb[1] + bb[3] <= h as u64);
            total += area;
        }
        assert_eq!(total, (w * h) as u64, "every pixel is one segment or void");
    }
    let _ = std::fs::remove_dir_all(base);
}
