//! Who may change a running turret (docs/authorization.md): another user's `turret set` is stopped by
//! iceoryx2's owner-only files, and one that gets past them (CAP_DAC_OVERRIDE, without being root) is refused
//! by the controller's check; both change nothing; the controller's own user's change is applied; every
//! request the controller answered is in the status, summary.json, the report and inputs.bin with its pid and
//! uid, and the run replays identically. An operator group lets its members through; an unknown one refuses
//! the start.
//!
//! Needs root (to switch users with setpriv) and a temporary directory the other users can traverse (the
//! binary is copied there, so the clone may live in a 0700 home). Checked up front.

use std::collections::BTreeSet;
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use turret_telemetry::inputs::{RequestOutcome, read_run_inputs};
use turret_tests::*;

/// A uid that is neither root nor nobody nor the controller's: the "operator" of these tests.
const OTHER: u32 = 4321;
/// The operator group's gid.
const OPS_GID: u32 = 4300;

/// A copy of turret every user can run, in `tmp` (opened to everyone).
fn turret_for_everyone(tmp: &TempDir) -> PathBuf {
    assert!(effective_uid() == 0, "the authorization test must run as root to switch users");
    let dir = tmp.subdir("bin");
    let to = dir.join("turret");
    std::fs::copy(turret_bin(), &to).unwrap_or_else(|e| panic!("cannot copy turret to {}: {e}", to.display()));
    std::fs::set_permissions(&to, std::fs::Permissions::from_mode(0o755)).unwrap();
    tmp.open_to_everyone();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut d = to.as_path();
    while let Some(parent) = d.parent() {
        let m = std::fs::metadata(parent).unwrap().permissions().mode();
        assert!(m & 0o001 != 0, "other users cannot traverse {} (mode {m:o}); set TMPDIR", parent.display());
        d = parent;
    }
    to
}

/// `turret ARGS` as uid `OTHER` with `groups`, holding CAP_DAC_OVERRIDE: past every file permission, as if
/// the run's files were open to it, but not root.
fn as_other_past_the_files(turret: &Path, groups: Option<u32>, args: &[&str]) -> Command {
    let mut cmd = Command::new("setpriv");
    cmd.arg(format!("--reuid={OTHER}")).arg(format!("--regid={OTHER}"));
    match groups {
        Some(g) => cmd.arg(format!("--groups={g}")),
        None => cmd.arg("--clear-groups"),
    };
    cmd.args(["--inh-caps=+dac_override", "--ambient-caps=+dac_override", "--"]).arg(turret).args(args);
    cmd
}

/// Starts a 5 s run with its own registry. Its `nodes/` and `services/` are made 0777 before iceoryx2 creates
/// them 0750: iceoryx2 checks them with access(2), which ignores capabilities of a non-root uid, so without
/// this not even uid `OTHER` with CAP_DAC_OVERRIDE reaches the service. It stands for a deployment that opened
/// its registry to other users; the files in them stay iceoryx2's (owner-only).
fn start_run(tmp: &TempDir, case: &str, rt_extra: &str) -> (Proc, PathBuf, PathBuf) {
    let prefix = unique_prefix(&format!("authz-{case}"));
    let ipc = tmp.subdir(&format!("ipc-{case}"));
    for d in ["nodes", "services"] {
        let p = ipc.join(d);
        std::fs::create_dir_all(&p).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o777)).unwrap();
    }
    let cfg = tmp.write_config(
        &format!("{case}.toml"),
        &format!("[rt]\nservice_prefix = \"{prefix}\"\nipc_root_dir = \"{}/\"\n{rt_extra}", ipc.display()),
    );
    let dir = tmp.join(case);
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--no-plots", "--duration", "5", "--config", cfg.to_str().unwrap(), "--out"]).arg(&dir);
    (Proc::spawn(&format!("turret-run-{case}"), cmd, tmp.path()), dir, ipc)
}

fn finish(name: &str, cmd: Command, tmp: &TempDir) -> Finished {
    run_to_end(name, cmd, tmp.path(), Duration::from_secs(60))
}

/// The run's live service address for `turret set --prefix P --ipc-root-dir DIR` (a uid past the files
/// cannot rely on `--run`'s choice of directory, which follows what that uid may write).
fn address(dir: &Path, ipc: &Path) -> (String, String) {
    let prefix = std::fs::read_to_string(dir.join("service-prefix")).expect("service-prefix").trim().to_string();
    (prefix, format!("{}/", ipc.display()))
}

/// Files under `dir`, recursively, with their modes.
fn modes_under(dir: &Path) -> Vec<(PathBuf, u32)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let Ok(m) = e.metadata() else { continue };
            out.push((e.path(), m.permissions().mode() & 0o7777));
            if m.is_dir() {
                stack.push(e.path());
            }
        }
    }
    out
}

#[test]
fn a_foreign_users_change_is_refused_recorded_with_its_requester_and_changes_nothing() {
    let tmp = TempDir::new("live-authz");
    let turret = turret_for_everyone(&tmp);
    let _rt = rt_lock();
    let shm_before: BTreeSet<PathBuf> = ipc_files().into_iter().filter(|p| p.starts_with("/dev/shm")).collect();
    let (mut run, dir, ipc) = start_run(&tmp, "foreign", "");
    wait_for_trace_rows(&mut run, &dir, 300, Duration::from_secs(30));
    // The controller's own user (root here) changes it: applied, and the service is up from now on.
    let own = set_when_up(&tmp, &dir, &["controller.gamma=400"]);
    assert_eq!(own.code(), Some(0), "{}\n{}", own.stdout, own.stderr);
    let n = applied_cycle(&own.stdout);

    // 1. nobody: iceoryx2's owner-only files stop it before the controller hears of it.
    let nobody = finish(
        "set-nobody",
        as_nobody(&turret, &["set", "--run", dir.to_str().unwrap(), "controller.gamma=300"]),
        &tmp,
    );
    assert_eq!(nobody.code(), Some(2), "{}\n{}", nobody.stdout, nobody.stderr);
    assert!(
        nobody.stderr.contains("not authorized") && nobody.stderr.contains("belongs to uid 0 and this is uid 65534"),
        "{}",
        nobody.stderr
    );

    // 2. uid OTHER past the files: the controller checks its claim in /proc and refuses it.
    let (prefix, root) = address(&dir, &ipc);
    let args = ["set", "--prefix", &prefix, "--ipc-root-dir", &root, "controller.gamma=300"];
    let other = finish("set-other", as_other_past_the_files(&turret, None, &args), &tmp);
    assert_eq!(other.code(), Some(2), "{}\n{}", other.stdout, other.stderr);
    assert!(
        other
            .stderr
            .contains("refused by the controller: not authorized: uid 4321 is neither the controller's uid 0 nor root"),
        "{}",
        other.stderr
    );

    // The files the run created: owner-only (the node directories iceoryx2 made 0750), but iceoryx2's global
    // management segment, which it opens to every user on purpose.
    let registry = modes_under(&ipc);
    assert!(registry.iter().any(|(p, _)| p.extension().is_some_and(|e| e == "service")), "{registry:?}");
    for (p, mode) in registry.iter().filter(|(p, _)| p.parent() != Some(ipc.as_path())) {
        let open = if p.is_dir() { mode & 0o027 } else { mode & 0o077 };
        assert_eq!(open, 0, "{} has mode {mode:o}", p.display());
    }
    let shm_new: Vec<PathBuf> = ipc_files()
        .into_iter()
        .filter(|p| p.starts_with("/dev/shm") && !shm_before.contains(p))
        .filter(|p| p.file_name().is_some_and(|f| f.to_string_lossy().starts_with("iox2_")))
        .collect();
    assert!(!shm_new.is_empty(), "the run created no iceoryx2 segment in /dev/shm");
    for p in shm_new.iter().filter(|p| !p.to_string_lossy().ends_with(".global_mgmt")) {
        let Ok(m) = std::fs::metadata(p) else { continue };
        assert_eq!(m.permissions().mode() & 0o077, 0, "{} has mode {:o}", p.display(), m.permissions().mode());
    }

    let done = run.wait_or_kill(Duration::from_secs(60));
    assert_eq!(done.code(), Some(0), "{}", run.stderr());

    // Exactly the one change, at n, with its requester; the refusal with its requester; nobody's attempt never
    // reached the controller.
    let status = read_status(&dir, "controller");
    let changes: Vec<_> = status.faults.iter().filter(|f| f.kind == "change").collect();
    assert_eq!(changes.len(), 1, "{:?}", status.faults);
    assert_eq!(changes[0].cycle, n);
    assert!(
        changes[0].detail.contains("requested by pid ")
            && changes[0].detail.contains(" uid 0 (turret, parent pid ")
            && changes[0].detail.contains("uid checked in /proc")
            && changes[0].detail.contains("gamma = 400"),
        "{:?}",
        changes[0]
    );
    let refused: Vec<_> = status.faults.iter().filter(|f| f.kind == "change_refused").collect();
    assert_eq!(refused.len(), 1, "{:?}", status.faults);
    assert!(
        refused[0].detail.contains("uid 4321 (turret, parent pid") && refused[0].detail.contains("not authorized"),
        "{:?}",
        refused[0]
    );
    assert_eq!(status.counters.get("live_changes_applied"), Some(&1), "{:?}", status.counters);
    assert_eq!(status.counters.get("live_changes_refused"), Some(&1), "{:?}", status.counters);
    let summary = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    assert!(summary.contains("change_refused") && summary.contains("uid 4321"), "{summary}");
    let report = std::fs::read_to_string(dir.join("report.txt")).unwrap();
    assert!(
        report
            .lines()
            .any(|l| l.contains(": change_refused live (turret set) refused, requested by pid ")
                && l.contains("uid 4321")),
        "{report}"
    );
    assert!(report.contains(&format!("cycle {n}: change live")), "{report}");

    // inputs.bin: the refusal and the applied change with their requesters, as /proc saw them.
    let (inputs, _) = read_run_inputs(&dir.join("inputs.bin")).expect("inputs.bin");
    let applied: Vec<_> = inputs.requests.iter().filter(|r| r.outcome == RequestOutcome::Applied).collect();
    let refusals: Vec<_> = inputs.requests.iter().filter(|r| r.outcome == RequestOutcome::Refused).collect();
    assert_eq!(applied.len(), 1, "{:?}", inputs.requests);
    assert_eq!((applied[0].uid, applied[0].os_uid, applied[0].cycle, applied[0].change_id), (0, Some(0), n, 1));
    assert_eq!(refusals.len(), 1, "{:?}", inputs.requests);
    assert_eq!((refusals[0].uid, refusals[0].os_uid, refusals[0].change_id), (OTHER, Some(OTHER), 0));
    assert!(refusals[0].pid != 0 && refusals[0].os_ppid.is_some() && refusals[0].reason.contains("not authorized"));
    assert!(refusals[0].cycle > n, "refused after the applied change: {:?}", refusals[0]);
    assert_replays_identically(&dir, inputs.cycles.len() as u64);
}

#[test]
fn an_operator_group_member_may_change_the_run_and_an_unknown_group_refuses_the_start() {
    let tmp = TempDir::new("live-authz-ops");
    let turret = turret_for_everyone(&tmp);
    let _rt = rt_lock();
    let (mut run, dir, ipc) = start_run(&tmp, "ops", &format!("operator_group = \"{OPS_GID}\"\n"));
    wait_for_trace_rows(&mut run, &dir, 300, Duration::from_secs(30));
    // The service is up once the controller's own user can reach it.
    let own = set_when_up(&tmp, &dir, &["controller.k2=2.0"]);
    assert_eq!(own.code(), Some(0), "{}\n{}", own.stdout, own.stderr);
    let (prefix, root) = address(&dir, &ipc);
    let args = ["set", "--prefix", &prefix, "--ipc-root-dir", &root, "controller.gamma=300"];
    let member = finish("set-member", as_other_past_the_files(&turret, Some(OPS_GID), &args), &tmp);
    assert_eq!(member.code(), Some(0), "{}\n{}", member.stdout, member.stderr);
    let outsider = finish("set-outsider", as_other_past_the_files(&turret, None, &args), &tmp);
    assert_eq!(outsider.code(), Some(2), "{}\n{}", outsider.stdout, outsider.stderr);
    assert!(outsider.stderr.contains("nor a member of the operator group 4300 (gid 4300"), "{}", outsider.stderr);
    let done = run.wait_or_kill(Duration::from_secs(60));
    assert_eq!(done.code(), Some(0), "{}", run.stderr());
    let status = read_status(&dir, "controller");
    let changes: Vec<_> = status.faults.iter().filter(|f| f.kind == "change").collect();
    assert_eq!(changes.len(), 2, "{:?}", status.faults);
    assert!(changes[1].detail.contains("uid 4321") && changes[1].detail.contains("gamma = 300"), "{:?}", changes[1]);
    assert_eq!(status.faults.iter().filter(|f| f.kind == "change_refused").count(), 1, "{:?}", status.faults);
    let (inputs, _) = read_run_inputs(&dir.join("inputs.bin")).expect("inputs.bin");
    assert_replays_identically(&dir, inputs.cycles.len() as u64);

    // A group the host does not have: the controller refuses to start, naming the key.
    let cfg = tmp.write_config(
        "nogroup.toml",
        &format!(
            "[rt]\nservice_prefix = \"{}\"\noperator_group = \"turret-no-such-group\"\n",
            unique_prefix("authz-nogroup")
        ),
    );
    let mut cmd = Command::new(turret_bin());
    cmd.args(["run", "--no-plots", "--duration", "1", "--config", cfg.to_str().unwrap(), "--out"])
        .arg(tmp.join("nogroup"));
    let r = finish("run-nogroup", cmd, &tmp);
    assert_eq!(r.code(), Some(2), "{}\n{}", r.stdout, r.stderr);
    assert!(r.stderr.contains("rt.operator_group \"turret-no-such-group\": no such group"), "{}", r.stderr);
}
