//! The deployment example in deploy/ is sound.
//! - `systemd-analyze verify` accepts the units (on temporary copies whose ExecStart/ExecStartPre point at the
//!   built binaries and the repository's run-dir script, as verify checks that they exist), and a broken
//!   copy is rejected, so the check can fail;
//! - deploy/turret.toml is a valid configuration whose cores match the units' CPUAffinity=;
//! - the units carry what a real-time pair needs (non-root user, RT limits, ordering, restart policy);
//! - with the units' privileges (AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK, that bounding set, the CPU
//!   affinity) a non-root user gets SCHED_FIFO, the core and mlockall: the pair runs with rt.require_rt and
//!   completes. (The units' other route, LimitRTPRIO=99 + LimitMEMLOCK=infinity, cannot be exercised here:
//!   raising a hard limit needs CAP_SYS_RESOURCE, which this machine's root lacks.)
//! - the run-dir script rotates instead of overwriting.
//!
//! Needs `systemd-analyze` (Debian package `systemd`; no running systemd required), util-linux (`setpriv`,
//! `taskset`), root (to switch to nobody) and the release binaries.

use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use turret_config::Config;
use turret_tests::*;

const UNITS: [&str; 3] = ["turret-plant-emu.service", "turret-controller.service", "turret.target"];

fn deploy_dir() -> PathBuf {
    workspace_root().join("deploy")
}

fn unit_text(name: &str) -> String {
    let p = deploy_dir().join("systemd").join(name);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

/// Values of `key=` in the unit (all occurrences, comments skipped).
fn values(text: &str, key: &str) -> Vec<String> {
    let prefix = format!("{key}=");
    text.lines()
        .map(str::trim)
        .filter(|l| !l.starts_with('#') && !l.starts_with(';'))
        .filter_map(|l| l.strip_prefix(&prefix).map(str::to_string))
        .collect()
}

fn value(text: &str, key: &str) -> String {
    let v = values(text, key);
    assert_eq!(v.len(), 1, "expected exactly one {key}= in the unit, found {v:?}");
    v[0].clone()
}

fn deploy_config() -> Config {
    let p = deploy_dir().join("turret.toml");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()));
    let c = Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    c.validate().unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    c
}

/// Copies the units into `dir` with the install paths replaced by the built ones.
fn copy_units(dir: &Path) -> Vec<PathBuf> {
    let script = deploy_dir().join("bin").join("turret-run-dir");
    UNITS
        .iter()
        .map(|name| {
            let text = unit_text(name)
                .replace("/usr/local/bin/plant-emu", &plant_bin().display().to_string())
                .replace("/usr/local/bin/controller", &controller_bin().display().to_string())
                .replace("/usr/local/lib/turret/turret-run-dir", &script.display().to_string());
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        })
        .collect()
}

/// Runs `systemd-analyze verify` on `files` (their directory first in the unit path, so the units find each
/// other); returns (success, everything it printed).
fn verify(dir: &Path, files: &[PathBuf]) -> (bool, String) {
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg("--man=no")
        .args(files)
        // Trailing colon: the default unit path is appended (for local-fs.target, multi-user.target).
        .env("SYSTEMD_UNIT_PATH", format!("{}:", dir.display()))
        .output()
        .unwrap_or_else(|e| panic!("cannot run systemd-analyze (Debian package `systemd`): {e}"));
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.success(), text)
}

#[test]
fn systemd_analyze_verify_accepts_the_units_and_rejects_a_broken_one() {
    let tmp = TempDir::new("deploy-verify");
    let files = copy_units(tmp.path());
    let (ok, text) = verify(tmp.path(), &files);
    // verify exits 0 on warnings such as an unknown key: any output at all is a problem.
    assert!(ok && text.trim().is_empty(), "systemd-analyze verify reports problems:\n{text}");

    // The check can fail: an unknown key is reported, a missing executable fails.
    let bad = tmp.subdir("bad");
    let files = copy_units(&bad);
    let c = std::fs::read_to_string(&files[1]).unwrap();
    std::fs::write(&files[1], c.replace("[Service]\n", "[Service]\nCPUAfinity=1\n")).unwrap();
    let (_, text) = verify(&bad, &files);
    assert!(text.contains("CPUAfinity"), "verify did not report the misspelt key:\n{text}");
    let p = std::fs::read_to_string(&files[0]).unwrap();
    std::fs::write(&files[0], p.replace(&plant_bin().display().to_string(), "/nonexistent/plant-emu")).unwrap();
    let (ok, text) = verify(&bad, &files);
    assert!(!ok && text.contains("/nonexistent/plant-emu"), "verify accepted a missing executable:\n{text}");
}

#[test]
fn units_carry_what_the_real_time_pair_needs_and_match_the_example_config() {
    let config = deploy_config();
    assert!(config.rt.require_rt, "the deployment example should refuse to run without its RT settings");
    assert!(config.rt.ipc_root_dir.starts_with("/run/turret/"), "iceoryx2 state in the units' RuntimeDirectory");
    let plant = unit_text("turret-plant-emu.service");
    let ctl = unit_text("turret-controller.service");
    for (name, text, cpu) in
        [("plant-emu", &plant, config.rt.plant_cpu), ("controller", &ctl, config.rt.controller_cpu)]
    {
        assert_eq!(value(text, "User"), "turret", "{name}: non-root user");
        // Documentation= names what the install steps put on the target, not a web page that may not exist.
        let doc = value(text, "Documentation");
        let installed = doc.strip_prefix("file:").unwrap_or_else(|| panic!("{name}: Documentation={doc} is no file:"));
        let readme = std::fs::read_to_string(deploy_dir().join("README.md")).unwrap();
        assert!(
            readme.contains(&format!("deploy/README.md {installed}")),
            "{name}: deploy/README.md installs no {installed}"
        );
        assert_eq!(value(text, "CPUAffinity"), cpu.to_string(), "{name}: CPUAffinity= vs deploy/turret.toml");
        assert_eq!(value(text, "LimitRTPRIO"), "99", "{name}");
        assert_eq!(value(text, "LimitMEMLOCK"), "infinity", "{name}");
        assert_eq!(value(text, "AmbientCapabilities"), "CAP_SYS_NICE CAP_IPC_LOCK", "{name}");
        assert_eq!(value(text, "CapabilityBoundingSet"), "CAP_SYS_NICE CAP_IPC_LOCK", "{name}");
        assert_eq!(value(text, "Restart"), "on-failure", "{name}");
        assert_eq!(
            value(text, "RestartPreventExitStatus"),
            "2 4",
            "{name}: a refusal, and the safe stop after a divergence, are not retried"
        );
        assert!(!values(text, "StartLimitBurst").is_empty(), "{name}: restart rate limit");
        let exec = value(text, "ExecStart");
        assert!(exec.contains("--config ${TURRET_CONFIG}") && exec.contains("--out ${TURRET_RUN_DIR}"), "{exec}");
        assert!(values(text, "PrivateTmp").is_empty(), "{name}: iceoryx2 needs the shared /tmp");
        assert_eq!(value(text, "WantedBy"), "turret.target");
        assert_eq!(value(text, "RuntimeDirectory"), "turret", "{name}: holds rt.ipc_root_dir");
        assert_eq!(value(text, "RuntimeDirectoryPreserve"), "yes", "{name}: shared by both units");
    }
    assert_eq!(value(&ctl, "BindsTo"), "turret-plant-emu.service");
    assert_eq!(value(&ctl, "After"), "turret-plant-emu.service");
    let target = unit_text("turret.target");
    let wants = value(&target, "Wants");
    assert!(wants.contains("turret-plant-emu.service") && wants.contains("turret-controller.service"), "{wants}");
}

fn script(args: &[&str]) -> std::process::Output {
    Command::new(deploy_dir().join("bin").join("turret-run-dir"))
        .args(args)
        .env("TURRET_KEEP_RUNS", "2")
        .output()
        .unwrap()
}

#[test]
fn run_dir_script_rotates_instead_of_overwriting() {
    let tmp = TempDir::new("deploy-run-dir");
    let run = tmp.join("run");
    let run_s = run.display().to_string();
    assert!(script(&["rotate", &run_s]).status.success());
    assert!(run.is_dir());
    std::fs::write(run.join("trace.csv"), "first").unwrap();
    std::fs::write(run.join("round_trip.hlog"), "first").unwrap();
    // A controller restart moves only the controller's files away.
    let o = script(&["rotate-controller", &run_s]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!run.join("trace.csv").exists() && run.join("round_trip.hlog").exists());
    let moved: Vec<_> = std::fs::read_dir(&run).unwrap().flatten().filter(|e| e.path().is_dir()).collect();
    assert_eq!(moved.len(), 1);
    assert_eq!(std::fs::read_to_string(moved[0].path().join("trace.csv")).unwrap(), "first");
    // Plant starts rotate the whole directory; only the newest 2 rotated runs are kept.
    for _ in 0..4 {
        std::fs::write(run.join("trace.csv"), "x").unwrap();
        assert!(script(&["rotate", &run_s]).status.success());
        assert!(run.is_dir() && !run.join("trace.csv").exists());
    }
    let rotated = std::fs::read_dir(tmp.path())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("run."))
        .count();
    assert_eq!(rotated, 2, "TURRET_KEEP_RUNS=2");
    assert_eq!(script(&["bogus", &run_s]).status.code(), Some(2));
    assert_eq!(script(&["rotate"]).status.code(), Some(2));
}

/// What the units give a process, as a command: the CPU affinity, user nobody, the two ambient capabilities
/// and a bounding set of only those.
fn as_unit(cpu: usize, bin: &Path, args: &[String], cwd: &Path) -> Command {
    let mut cmd = Command::new("taskset");
    cmd.args(["-c", &cpu.to_string(), "setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]);
    cmd.args([
        "--inh-caps=+sys_nice,+ipc_lock",
        "--ambient-caps=+sys_nice,+ipc_lock",
        "--bounding-set=-all,+sys_nice,+ipc_lock",
        "--",
    ]);
    cmd.arg(bin).args(args).current_dir(cwd);
    cmd
}

#[test]
fn a_non_root_user_with_the_unit_limits_gets_the_rt_settings() {
    assert!(effective_uid() == 0, "this test must run as root to switch to nobody");
    let _rt = rt_lock();
    let tmp = TempDir::new("deploy-unprivileged");
    tmp.open_to_everyone();
    // rt.ipc_root_dir as the deployment uses it, in a directory nobody owns (its /run/turret stand-in).
    let iox = tmp.subdir("iox");
    let out = tmp.subdir("run");
    for d in [&iox, &out] {
        std::fs::set_permissions(d, std::fs::Permissions::from_mode(0o777)).unwrap();
    }
    // The example config, but without cpu_dma_latency (its udev rule is not installed here) and a test prefix.
    let mut config = deploy_config();
    config.rt.cpu_dma_latency = false;
    config.rt.service_prefix = unique_prefix("deploy");
    config.rt.ipc_root_dir = iox.display().to_string();
    config.run.duration_s = 1.0;
    let cfg = tmp.write_config("turret.toml", &config.to_toml_string());
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();
    let args = vec!["--config".to_string(), cfg.display().to_string(), "--out".into(), out.display().to_string()];

    let mut plant = Proc::spawn("plant-emu", as_unit(config.rt.plant_cpu, &plant_bin(), &args, tmp.path()), tmp.path());
    let mut controller =
        Proc::spawn("controller", as_unit(config.rt.controller_cpu, &controller_bin(), &args, tmp.path()), tmp.path());
    let c = controller.wait_or_kill(Duration::from_secs(30));
    let p = plant.wait_or_kill(Duration::from_secs(10));
    assert!(
        c.success() && p.success(),
        "with rt.require_rt and the units' privileges both should run (controller {c}, plant {p}):\ncontroller: {}\nplant-emu: {}",
        controller.stderr(),
        plant.stderr()
    );
    for (process, cpu, prio) in [
        ("controller", config.rt.controller_cpu, config.rt.controller_priority),
        ("plant", config.rt.plant_cpu, config.rt.plant_priority),
    ] {
        let s = read_status(&out, process);
        assert_eq!(s.exit, "completed", "{process}");
        assert_eq!((s.rt.policy.as_str(), s.rt.priority), ("SCHED_FIFO", prio), "{process}: {:?}", s.rt);
        assert_eq!(s.rt.cpu, Some(cpu), "{process}");
        assert!(s.rt.mlockall && s.rt.failures.is_empty(), "{process}: {:?}", s.rt);
    }
    let owner = std::fs::metadata(out.join("trace.csv")).map(|m| std::os::unix::fs::MetadataExt::uid(&m)).unwrap();
    assert_eq!(owner, 65534, "the controller did not run as nobody");
}
