//! `turret sweep submit --slurm` on a real Slurm: deploy/sweep/slurm-e2e.sh brings up a throwaway
//! single-node cluster from Debian's slurm-wlm and munge (its own config, key, ports and state in a
//! temporary directory), submits a small campaign as an array job with a dependent merge, checks every
//! task's exit state, the merged directory against the unsharded run byte for byte, the refusals of
//! misconfigured submissions and a failing task, and stops its daemons. Where Slurm cannot run (not root,
//! packages not installed) the test says so in one line and passes; CI installs the packages.

use std::process::Command;
use std::time::Duration;
use turret_tests::*;

#[test]
fn a_campaign_on_a_single_node_slurm_merges_to_the_unsharded_run() {
    // Not a real-time pair, but a minute of two daemons and a sharded campaign on both cores: with the RT lock
    // no pair of this binary (newcomer, deploy_systemd) runs beside it and measures it instead of itself.
    let _rt = rt_lock();
    let tmp = TempDir::new("slurm-e2e");
    let script = workspace_root().join("deploy/sweep/slurm-e2e.sh");
    let mut cmd = Command::new("bash");
    cmd.arg(&script).arg("--turret").arg(turret_bin()).args(["--count", "40", "--shards", "4", "--duration", "1.5"]);
    let f = run_to_end("slurm-e2e", cmd, tmp.path(), Duration::from_secs(900));
    if f.code() == Some(77) {
        eprintln!("SKIPPED: {}", f.stdout.lines().last().unwrap_or("slurm-e2e.sh cannot run Slurm here"));
        return;
    }
    assert_eq!(f.code(), Some(0), "deploy/sweep/slurm-e2e.sh failed:\n{}\n{}", f.stdout, f.stderr);
    assert!(f.stdout.contains("slurm-e2e: PASS"), "{}", f.stdout);
}

/// `turret sweep submit --k8s` writes an Indexed Job (with its ConfigMap) and the merge Job that pass the
/// Kubernetes schema check of PyPI's kubernetes-validate (strict: no unknown field), and the examples in
/// deploy/sweep are exactly what it writes (so they cannot drift from the command). Without the validator the
/// schema check is skipped in one line; the comparison with the examples still runs.
#[test]
fn k8s_manifests_pass_the_schema_check_and_the_examples_are_what_submit_writes() {
    let tmp = TempDir::new("sweep-k8s");
    let out = tmp.join("campaign");
    let mut cmd = Command::new(turret_bin());
    cmd.args(["sweep", "submit", "--k8s", "--shards", "16", "--count", "10000", "--cpus-per-task", "4"])
        .args(["--image", "turret-arc:0.1.0", "--out"])
        .arg(&out);
    let f = run_to_end("submit-k8s", cmd, tmp.path(), Duration::from_secs(60));
    assert_eq!(f.code(), Some(0), "{}{}", f.stdout, f.stderr);
    let manifests = [out.join("k8s/campaign.yaml"), out.join("k8s/merge.yaml")];
    for (made, example) in manifests.iter().zip(["k8s-campaign.yaml", "k8s-merge.yaml"]) {
        let example = workspace_root().join("deploy/sweep").join(example);
        let (a, b) = (std::fs::read_to_string(made).unwrap(), std::fs::read_to_string(&example).unwrap());
        assert_eq!(a, b, "{} is not what `turret sweep submit --k8s` writes: regenerate it", example.display());
    }
    let validate = Command::new("kubernetes-validate").args(["--strict", "--quiet"]).args(&manifests).output();
    match validate {
        Err(e) => eprintln!("SKIPPED the schema check: kubernetes-validate ({e}; pip install kubernetes-validate)"),
        Ok(v) => assert!(
            v.status.success(),
            "kubernetes-validate refused the manifests:\n{}{}",
            String::from_utf8_lossy(&v.stdout),
            String::from_utf8_lossy(&v.stderr)
        ),
    }

    // `latest` (or no tag) is refused: the pods could run different binaries.
    for image in ["turret-arc", "turret-arc:latest", "registry.example:5000/turret-arc"] {
        let mut cmd = Command::new(turret_bin());
        cmd.args(["sweep", "submit", "--k8s", "--shards", "2", "--count", "10", "--image", image, "--out"])
            .arg(tmp.join("refused"));
        let f = run_to_end("submit-k8s-latest", cmd, tmp.path(), Duration::from_secs(60));
        assert_eq!(f.code(), Some(2), "--image {image}: {}", f.stderr);
        assert!(f.stderr.contains("not latest"), "{}", f.stderr);
        assert!(!tmp.join("refused").exists());
    }
}
