//! The `scenes/` regression suite, run as a user runs it: `parallax test scenes --junit`.

use std::process::Command;

#[test]
fn every_shipped_scene_meets_its_expectations() {
    let junit = std::env::temp_dir().join(format!("parallax-suite-{}.xml", std::process::id()));
    let out =
        Command::new(env!("CARGO_BIN_EXE_parallax")).args(["test", "scenes", "--junit"]).arg(&junit).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let scenes = std::fs::read_dir("scenes")
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "toml"))
        .count();
    assert!(scenes >= 12, "{scenes} scenes");
    assert!(stdout.contains(&format!("{scenes} of {scenes} scenes passed")), "{stdout}");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(xml.contains(&format!(r#"tests="{scenes}""#)) && xml.contains(r#"failures="0""#), "{xml}");
    let _ = std::fs::remove_file(junit);
}

#[test]
fn a_failing_expectation_fails_the_suite() {
    let dir = std::env::temp_dir().join(format!("parallax-failing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The headline scene collides; claiming otherwise must fail with exit code 1.
    let text =
        std::fs::read_to_string("scenes/box_ahead_10ms.toml").unwrap().replace("collided = true", "collided = false");
    std::fs::write(dir.join("wrong.toml"), text).unwrap();
    let out =
        Command::new(env!("CARGO_BIN_EXE_parallax")).args(["test", "--segmenter", "gt"]).arg(&dir).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("collided: wanted false, got true"), "{stdout}");
    assert!(stdout.contains("0 of 1 scenes passed"), "{stdout}");
    let _ = std::fs::remove_dir_all(dir);
}
