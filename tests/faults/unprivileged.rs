//! Without privileges (user nobody via setpriv) SCHED_FIFO and cpu_dma_latency fail, mlockall
//! may fail (it depends on RLIMIT_MEMLOCK); each failure is one stderr line naming the setting, the run goes
//! on best-effort and records it, and --require-rt refuses with exit 2.
//!
//! Needs: the test runs as root (to switch to nobody), a temporary directory nobody can reach (the binaries
//! are copied there, so the clone itself may live in a 0700 home), and /dev/shm writable by nobody. The test
//! checks these up front and fails naming what is missing rather than reporting a misleading RT result.

use std::os::unix::fs::PermissionsExt as _;
use std::path::PathBuf;
use std::time::Duration;
use turret_telemetry::ProcessStatus;
use turret_tests::*;

const NOBODY: u32 = 65534;

/// Copies of the release binaries that nobody can run. The clone (and so target/release) may sit in a
/// directory nobody cannot traverse (a 0700 home: /root is), so the test runs copies placed in its own
/// temporary directory, which it opens to everyone.
struct NobodyBins {
    controller: PathBuf,
    plant: PathBuf,
    turret: PathBuf,
}

fn preconditions(tmp: &TempDir) -> NobodyBins {
    assert!(effective_uid() == 0, "the unprivileged-run test must run as root to switch to nobody");
    let dir = tmp.subdir("bin");
    let copy = |name: &str| -> PathBuf {
        let to = dir.join(name);
        std::fs::copy(bin(name), &to).unwrap_or_else(|e| panic!("cannot copy {} to {}: {e}", name, to.display()));
        std::fs::set_permissions(&to, std::fs::Permissions::from_mode(0o755)).unwrap();
        to
    };
    let bins = NobodyBins { controller: copy("controller"), plant: copy("plant-emu"), turret: copy("turret") };
    tmp.open_to_everyone();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    // A real precondition still fails loudly: the temporary directory itself must be reachable by nobody.
    let mut d = bins.turret.as_path();
    while let Some(parent) = d.parent() {
        let m = std::fs::metadata(parent).unwrap().permissions().mode();
        assert!(
            m & 0o001 != 0,
            "nobody cannot traverse {} (mode {m:o}); set TMPDIR to a directory it can",
            parent.display()
        );
        d = parent;
    }
    // Shared memory lives in /dev/shm (1777 on Linux); iceoryx2's registry goes to rt.ipc_root_dir (below),
    // since a /tmp/iceoryx2 created by root is 0750 and unusable by nobody.
    let mode = std::fs::metadata("/dev/shm").expect("/dev/shm").permissions().mode();
    assert!(mode & 0o002 != 0, "/dev/shm (mode {mode:o}) is not writable by nobody");
    bins
}

/// stderr lines mentioning `what`.
fn lines_naming<'a>(stderr: &'a str, what: &str) -> Vec<&'a str> {
    stderr.lines().filter(|l| l.contains(what)).collect()
}

fn check_best_effort(name: &str, stderr: &str, status: &ProcessStatus) {
    let prefix = format!("{name}:");
    assert!(
        stderr.lines().all(|l| l.starts_with(&prefix)),
        "every {name} stderr line starts with `{prefix}`:\n{stderr}"
    );
    assert_eq!(status.rt.policy, "SCHED_OTHER", "{name}: policy in force as nobody");
    assert!(!status.rt.cpu_dma_latency, "{name}: cpu_dma_latency cannot be held by nobody");
    // One line per failed setting, naming it; the status records each one.
    for (setting, failed) in [("SCHED_FIFO", true), ("cpu_dma_latency", true), ("mlockall", !status.rt.mlockall)] {
        let lines = lines_naming(stderr, setting);
        if failed {
            assert_eq!(lines.len(), 1, "{name}: expected one stderr line naming {setting}, got {lines:#?}\n{stderr}");
            assert!(
                status.rt.failures.iter().any(|f| f.contains(setting)),
                "{name}: status rt.failures does not record {setting}: {:?}",
                status.rt.failures
            );
        } else {
            assert!(lines.is_empty(), "{name}: {setting} was applied but a line reports it failed: {lines:#?}");
        }
    }
    assert_eq!(status.exit, "completed", "{name} should run best-effort to the end");
}

#[test]
fn unprivileged_run_is_best_effort_and_recorded_and_require_rt_refuses() {
    let tmp = TempDir::new("unprivileged");
    let bins = preconditions(&tmp);
    let _rt = rt_lock();
    let prefix = unique_prefix("unprivileged");
    let ipc_root = tmp.subdir("ipc");
    std::fs::set_permissions(&ipc_root, std::fs::Permissions::from_mode(0o777)).unwrap();
    let cfg = tmp.write_config(
        "cfg.toml",
        &format!("[rt]\nservice_prefix = \"{prefix}-run\"\nipc_root_dir = \"{}/\"\n", ipc_root.display()),
    );
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();
    let cfg_s = cfg.display().to_string();

    // 1. Both binaries as nobody, best-effort.
    let p_out = tmp.subdir("plant");
    let c_out = tmp.subdir("controller");
    tmp.open_to_everyone();
    for d in [&p_out, &c_out] {
        std::fs::set_permissions(d, std::fs::Permissions::from_mode(0o777)).unwrap();
    }
    let os = |s: &str| s.to_string();
    let plant_args = [
        os("--config"),
        cfg_s.clone(),
        os("--out"),
        p_out.display().to_string(),
        os("--service-prefix"),
        prefix.clone(),
    ];
    let ctl_args = [
        os("--config"),
        cfg_s.clone(),
        os("--out"),
        c_out.display().to_string(),
        os("--service-prefix"),
        prefix.clone(),
        os("--duration-s"),
        os("1"),
    ];
    let to_os = |v: &[String]| -> Vec<std::ffi::OsString> { v.iter().map(Into::into).collect() };
    let pa = to_os(&plant_args);
    let ca = to_os(&ctl_args);
    let mut plant = Proc::spawn("plant-emu", as_nobody(&bins.plant, &pa), tmp.path());
    let mut controller = Proc::spawn("controller", as_nobody(&bins.controller, &ca), tmp.path());
    controller.expect_exit(Duration::from_secs(20), 0);
    plant.expect_exit(Duration::from_secs(10), 0);
    check_best_effort("controller", &controller.stderr(), &read_status(&c_out, "controller"));
    check_best_effort("plant-emu", &plant.stderr(), &read_status(&p_out, "plant"));
    let owner = std::fs::metadata(c_out.join("trace.csv")).map(|m| std::os::unix::fs::MetadataExt::uid(&m)).unwrap();
    assert_eq!(owner, NOBODY, "the controller did not actually run as nobody");
    assert_eq!(read_trace(&c_out).len(), 1000);

    // 2. turret run as nobody: the run completes best-effort and summary.json records the failed settings.
    let run_dir = tmp.join("run");
    let args: Vec<std::ffi::OsString> = ["run", "--duration", "1", "--no-plots", "--config"]
        .iter()
        .map(Into::into)
        .chain([cfg.clone().into_os_string(), "--out".into(), run_dir.clone().into_os_string()])
        .collect();
    let run = run_to_end("turret-run", as_nobody(&bins.turret, &args), tmp.path(), Duration::from_secs(60));
    assert_eq!(run.code(), Some(0), "turret run as nobody:\n{}", run.stderr);
    let summary = read_summary(&run_dir);
    for process in ["controller", "plant"] {
        let rt = summary.rt.get(process).unwrap_or_else(|| panic!("summary.rt has no `{process}`: {:?}", summary.rt));
        assert_eq!(rt.policy, "SCHED_OTHER");
        assert!(rt.failures.iter().any(|f| f.contains("SCHED_FIFO")), "{process}: {:?}", rt.failures);
    }

    // 3. --require-rt: each refuses with exit 2, naming the failed setting; so does turret run.
    for (name, b) in [("controller", &bins.controller), ("plant-emu", &bins.plant)] {
        let out = tmp.subdir(&format!("{name}-require"));
        std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o777)).unwrap();
        let a: Vec<std::ffi::OsString> = ["--require-rt", "--duration-s", "1", "--config", &cfg_s, "--service-prefix"]
            .iter()
            .map(Into::into)
            .chain([format!("{prefix}-req").into(), "--out".into(), out.into_os_string()])
            .collect();
        let r = run_to_end(&format!("{name}-require"), as_nobody(b, &a), tmp.path(), Duration::from_secs(20));
        assert_eq!(r.code(), Some(2), "{name} --require-rt as nobody: {}\n{}", r.status, r.stderr);
        assert!(r.stderr.contains("SCHED_FIFO"), "{name}: the refusal should name SCHED_FIFO:\n{}", r.stderr);
    }
    let req_dir = tmp.join("run-require");
    let args: Vec<std::ffi::OsString> = ["run", "--require-rt", "--duration", "1", "--no-plots", "--config"]
        .iter()
        .map(Into::into)
        .chain([cfg.into_os_string(), "--out".into(), req_dir.into_os_string()])
        .collect();
    let r = run_to_end("turret-require", as_nobody(&bins.turret, &args), tmp.path(), Duration::from_secs(60));
    assert_eq!(r.code(), Some(2), "turret run --require-rt as nobody: {}\n{}", r.status, r.stderr);
    assert!(
        r.stderr.contains("SCHED_FIFO"),
        "turret run --require-rt: the refusal should name SCHED_FIFO:\n{}",
        r.stderr
    );
}
