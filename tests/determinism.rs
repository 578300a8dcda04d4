//! Same scene + seed → the same recording content, run after run (one machine, one backend).

use parallax_record::read::Recording;
use parallax_scene::Scene;
use parallax_sim::{RunOptions, run};

#[test]
fn ten_reruns_record_identical_content() {
    // The noisy-sensor scene exercises every seeded stream (noise, frame drops) with the
    // learned segmenter; shortened to keep the test quick.
    let mut scene = Scene::from_file("scenes/noisy_sensor.toml").unwrap();
    scene.duration_s = 1.0;
    let dir = std::env::temp_dir().join(format!("parallax-det-{}", std::process::id()));
    let mut digests = vec![];
    for i in 0..10 {
        let path = dir.join(format!("run{i}.mcap"));
        run(&scene, &RunOptions { record: Some(path.clone()), ..Default::default() }, |_| {}).unwrap();
        digests.push(Recording::open(&path).unwrap().content_digest().unwrap());
    }
    assert!(digests.iter().all(|d| d == &digests[0]), "{digests:#?}");
    // And the digest does see the content: another seed records something else.
    scene.seed += 1;
    let path = dir.join("other.mcap");
    run(&scene, &RunOptions { record: Some(path.clone()), ..Default::default() }, |_| {}).unwrap();
    assert_ne!(Recording::open(&path).unwrap().content_digest().unwrap(), digests[0]);
    let _ = std::fs::remove_dir_all(dir);
}
