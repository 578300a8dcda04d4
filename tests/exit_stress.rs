//! Every process exits cleanly, however many evaluations run at once.
//!
//! Four shards of a small plan run concurrently, round after round, each process with two
//! worker threads that drive GL renderers. Before the workers were joined at the end of a
//! pool (`parallax_eval::on_joined_pool`), about 1 process in 50–100 died at exit ("double
//! free or corruption", "corrupted size vs. prev_size", SIGSEGV): libEGL's exit-time
//! destructor in the main thread raced a worker freeing its EGL thread state.

use std::process::{Command, Stdio};

const PLAN: &str = "tests/plans/exit_stress.toml";
/// 4 × 30 = 120 process exits: a fault of 1 in 50 shows up with probability ≈ 91 %.
const ROUNDS: usize = 30;
const SHARDS: usize = 4;

#[test]
fn concurrent_evaluations_always_exit_cleanly() {
    let dir = std::env::temp_dir().join(format!("parallax-exit-stress-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut failures = Vec::new();
    for round in 0..ROUNDS {
        let out = dir.join(format!("round-{round}"));
        let children: Vec<_> = (0..SHARDS)
            .map(|k| {
                Command::new(env!("CARGO_BIN_EXE_parallax"))
                    .args(["eval", PLAN, "--jobs", "2", "--shard", &format!("{k}/{SHARDS}"), "--out"])
                    .arg(&out)
                    .stdout(Stdio::null())
                    .stderr(Stdio::piped())
                    .spawn()
                    .expect("start parallax")
            })
            .collect();
        for (k, child) in children.into_iter().enumerate() {
            let o = child.wait_with_output().expect("wait for parallax");
            if !o.status.success() {
                failures.push(format!("round {round} shard {k}: {} {}", o.status, String::from_utf8_lossy(&o.stderr)));
            }
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        failures.is_empty(),
        "{} of {} processes did not exit cleanly:\n{}",
        failures.len(),
        ROUNDS * SHARDS,
        failures.join("\n")
    );
}
