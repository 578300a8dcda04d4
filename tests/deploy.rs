//! The scale-out recipes in `deploy/` stay consistent with the program (checked as text: no
//! cluster here; `kubernetes-validate --strict` checks the manifest against the schemas).

fn value_after<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find_map(|l| l.trim().strip_prefix(key)).map(|v| v.trim().trim_matches('"'))
}

#[test]
fn the_kubernetes_job_passes_its_shard_count_and_defines_its_volume() {
    let job = std::fs::read_to_string("deploy/kubernetes-job.yaml").unwrap();
    let completions = value_after(&job, "completions:").expect("completions");
    // JOB_COMPLETIONS is the shard count: the line after its name holds the same number.
    let env = job.split("- name: JOB_COMPLETIONS").nth(1).expect("JOB_COMPLETIONS is set");
    assert_eq!(value_after(env, "value:"), Some(completions), "JOB_COMPLETIONS = completions");
    let claim = value_after(&job, "claimName:").unwrap().split_whitespace().next().unwrap();
    let pvc = job.split("---").find(|doc| doc.contains("kind: PersistentVolumeClaim")).expect("the claim is defined");
    assert_eq!(value_after(pvc, "name:"), Some(claim));
    assert!(pvc.contains("ReadWriteMany"), "every pod writes to it");
    let image = value_after(&job, "image:").unwrap();
    assert!(!image.contains(":latest"), "a pinned image tag: {image}");
    assert!(value_after(pvc, "storageClassName:").is_some(), "the claim names its storage class");
    // The merge runs the same image on the same claim, with the plan.
    let merge = std::fs::read_to_string("deploy/kubernetes-merge.yaml").unwrap();
    assert_eq!(
        value_after(&merge, "image:").map(|i| i.split_whitespace().next().unwrap()),
        image.split_whitespace().next()
    );
    assert_eq!(value_after(&merge, "claimName:"), Some(claim));
    assert!(merge.contains(r#"args: ["eval", "merge", "/results", "--out", "/results/merged", "--plan""#), "{merge}");
}

#[test]
fn the_image_needs_no_network_and_the_slurm_script_declares_its_shards() {
    let docker = std::fs::read_to_string("deploy/Dockerfile").unwrap();
    assert!(docker.contains("ENV PARALLAX_CACHE=/opt/parallax-cache"), "ONNX Runtime fetched at build time, cached");
    assert!(docker.contains("COPY --from=build /opt/parallax-cache"), "and carried into the image");
    assert!(docker.contains("cargo build --release --locked"));
    let slurm = std::fs::read_to_string("deploy/slurm-eval.sh").unwrap();
    assert!(slurm.contains("--shards \"$SHARDS\""), "the task id is the shard of a declared count");
    assert!(slurm.contains("#SBATCH --output="), "one log per task");
    let array = value_after(&slurm, "#SBATCH --array=0-").unwrap().parse::<u64>().unwrap();
    let shards = value_after(&slurm, "SHARDS=${SHARDS:-").unwrap().trim_end_matches('}').parse::<u64>().unwrap();
    assert_eq!(array + 1, shards, "the default array covers the default shards");
}
