//! A newcomer's first hour (docs/running.md, "A newcomer's safety rails"), through the release binaries: an earlier run
//! is never overwritten, an output that cannot fit is refused before anything is written, --no-trace / --decimate, core
//! reservations (an overlapping run refused, a stale reservation taken over), an unprivileged default run, a process
//! that cannot start (one line, no report), the kernel's preemption model in the report, and `| head`.

use std::collections::BTreeMap;
use std::io::{BufRead as _, BufReader, Read as _};
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;
use turret_tests::*;

const RESERVATIONS: &str = "/tmp/turret-cores";

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn turret(args: &[&str]) -> Command {
    let mut c = Command::new(turret_bin());
    c.args(args);
    c
}

fn run(name: &str, cmd: Command, tmp: &TempDir) -> Finished {
    run_to_end(name, cmd, tmp.path(), Duration::from_secs(120))
}

fn sim(tmp: &TempDir, name: &str, out: &Path, extra: &[&str]) -> Finished {
    let mut c = turret(&["sim", "--duration", "2", "--out"]);
    c.arg(out).args(extra);
    run(name, c, tmp)
}

fn trace_lines(dir: &Path) -> Vec<String> {
    read_trace_text(dir).lines().map(str::to_string).collect()
}

#[test]
fn an_earlier_run_is_refused_byte_for_byte_unchanged_and_overwrite_replaces_it() {
    let tmp = TempDir::new("newcomer-overwrite");
    let out = tmp.join("sim");
    let first = sim(&tmp, "first", &out, &[]);
    assert_eq!(first.code(), Some(0), "{}", first.stderr);
    let before = snapshot(&out);
    assert!(before.len() >= 3, "{before:?}");

    let second = sim(&tmp, "second", &out, &["--law", "lqr"]);
    assert_eq!(second.code(), Some(2), "sim into a run directory: {}", second.stderr);
    let msg = second.stderr.to_string();
    assert!(msg.contains(&out.display().to_string()) && msg.contains("already holds a run"), "{msg}");
    assert!(msg.contains("trace.csv") && msg.contains("--overwrite"), "{msg}");
    assert_eq!(snapshot(&out), before, "the refused sim changed the earlier run");

    // turret run refuses it the same way, before starting anything.
    let mut c = turret(&["run", "--lockstep", "--duration", "0.1", "--no-plots", "--out"]);
    c.arg(&out);
    let r = run("run-into-sim", c, &tmp);
    assert_eq!(r.code(), Some(2), "turret run into a run directory: {}", r.stderr);
    assert!(r.stderr.contains("already holds a run"), "{}", r.stderr);
    assert_eq!(snapshot(&out), before, "the refused run changed the earlier run");

    let third = sim(&tmp, "third", &out, &["--law", "lqr", "--overwrite"]);
    assert_eq!(third.code(), Some(0), "{}", third.stderr);
    assert_ne!(read_trace_text(&out), String::from_utf8_lossy(&before[&out.join("trace.csv")]), "not replaced");
    assert_eq!(read_summary(&out).law, "lqr");
}

#[test]
fn an_output_that_cannot_fit_is_refused_before_writing_and_a_large_one_warned() {
    let tmp = TempDir::new("newcomer-estimate");
    let out = tmp.join("huge");
    let r = run("huge-sim", turret(&["sim", "--duration", "1e9", "--out", out.to_str().unwrap()]), &tmp);
    assert_eq!(r.code(), Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("would need about") && r.stderr.contains(" free"), "{}", r.stderr);
    assert!(r.stderr.contains("TB"), "1e12 rows of ~200 bytes are terabytes: {}", r.stderr);
    assert!(!out.exists(), "the refused sim created {}", out.display());

    let r = run("huge-run", turret(&["run", "--duration", "1e8", "--out", out.to_str().unwrap()]), &tmp);
    assert_eq!(r.code(), Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("would need about") && r.stderr.contains(" free"), "{}", r.stderr);
    assert!(r.stderr.contains("records of inputs.bin"), "the replay record is counted too: {}", r.stderr);
    assert!(!out.exists());

    let cfg = tmp.write_config("warn.toml", "[run]\noutput_warn_mib = 0\n");
    let small = tmp.join("small");
    let r = sim(&tmp, "warned", &small, &["--config", cfg.to_str().unwrap()]);
    assert_eq!(r.code(), Some(0), "{}", r.stderr);
    assert!(r.stderr.contains("warning: this writes about"), "{}", r.stderr);
    let quiet = sim(&tmp, "quiet", &tmp.join("quiet"), &[]);
    assert!(!quiet.stderr.contains("warning"), "a 2 s sim is below the default warning: {}", quiet.stderr);
}

#[test]
fn sim_no_trace_and_decimate_keep_the_summary_of_every_row() {
    let tmp = TempDir::new("newcomer-decimate");
    let (full, none, dec) = (tmp.join("full"), tmp.join("none"), tmp.join("dec"));
    for (name, dir, extra) in
        [("full", &full, &[][..]), ("none", &none, &["--no-trace"][..]), ("dec", &dec, &["--decimate", "7"][..])]
    {
        let r = sim(&tmp, name, dir, extra);
        assert_eq!(r.code(), Some(0), "{name}: {}", r.stderr);
    }
    assert!(!none.join("trace.csv").exists(), "--no-trace wrote a trace");
    let (s_full, s_none, s_dec) = (read_summary(&full), read_summary(&none), read_summary(&dec));
    assert_eq!(s_none.tracking, s_full.tracking);
    assert_eq!(s_none.alpha_hat, s_full.alpha_hat);
    assert_eq!(s_dec.tracking, s_full.tracking);
    let full_lines = trace_lines(&full);
    let dec_lines = trace_lines(&dec);
    // Header, then the rows of cycles 0, 7, 14, ... (nothing flagged offline with the defaults).
    let expected: Vec<String> =
        full_lines.iter().enumerate().filter(|(i, _)| *i == 0 || (i - 1) % 7 == 0).map(|(_, l)| l.clone()).collect();
    assert_eq!(dec_lines, expected);
    // The report knows the trace is decimated: no "missing cycles".
    for dir in [&dec, &none] {
        let r = run("report", turret(&["report", "--no-plots", dir.to_str().unwrap()]), &tmp);
        assert_eq!(r.code(), Some(0), "report of {}: {}\n{}", dir.display(), r.stdout, r.stderr);
    }
}

/// A reservation file of core `core` made to name `pid`, as a crashed run leaves it.
fn plant_stale_reservation(core: usize, pid: u32, run_dir: &str) {
    std::fs::create_dir_all(RESERVATIONS).unwrap();
    let _ = std::fs::set_permissions(RESERVATIONS, std::fs::Permissions::from_mode(0o1777));
    let path = Path::new(RESERVATIONS).join(format!("cpu{core}.lock"));
    std::fs::write(&path, format!("pid={pid}\nrun_dir={run_dir}\ncores={core}\n")).unwrap();
    let _ = std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o666));
}

fn dead_pid() -> u32 {
    let mut c = Command::new("true").spawn().unwrap();
    let pid = c.id();
    c.wait().unwrap();
    pid
}

#[test]
fn overlapping_runs_are_refused_and_stale_reservations_taken_over() {
    let _rt = rt_lock();
    let tmp = TempDir::new("newcomer-cores");
    let cfg = tmp.write_config("cfg.toml", &format!("[rt]\nservice_prefix = \"{}\"\n", unique_prefix("cores")));

    // A crashed run's reservation (its pid is gone) never blocks: the next run takes it over and says so.
    let gone = dead_pid();
    plant_stale_reservation(0, gone, "/gone/run");
    let a_dir = tmp.join("a");
    let mut a_cmd = turret(&["run", "--lockstep", "--duration", "30", "--no-plots", "--config"]);
    a_cmd.arg(&cfg).arg("--out").arg(&a_dir);
    let mut a = Proc::spawn("run-a", a_cmd, tmp.path());
    assert!(
        wait_for(Duration::from_secs(20), || a_dir.join("trace.csv").exists()),
        "run A did not start: {}",
        a.stderr()
    );
    assert!(
        a.stderr().contains(&format!("took over the stale reservation of pid {gone}")),
        "run A should say it took over the stale reservation:\n{}",
        a.stderr()
    );

    // B overlaps A's cores: refused, naming A's pid, run directory and cores; nothing of B is written.
    let b_dir = tmp.join("b");
    let mut b_cmd = turret(&["run", "--lockstep", "--duration", "0.2", "--no-plots", "--config"]);
    b_cmd.arg(&cfg).arg("--out").arg(&b_dir);
    let b = run("run-b", b_cmd, &tmp);
    assert!(a.is_running(), "run A ended before B was tried; lengthen it");
    assert_eq!(b.code(), Some(2), "an overlapping run must be refused: {}", b.stderr);
    let a_pid = a.pid().as_raw().to_string();
    for what in [format!("pid {a_pid}"), a_dir.display().to_string(), "cores 0,1".to_string()] {
        assert!(b.stderr.contains(&what), "the refusal should name {what}:\n{}", b.stderr);
    }
    assert!(b.stderr.contains("--allow-shared-cores"), "{}", b.stderr);
    assert!(!b_dir.exists(), "the refused run created its directory");

    // Those who mean it can share.
    let c_dir = tmp.join("c");
    let mut c_cmd =
        turret(&["run", "--lockstep", "--duration", "0.1", "--no-plots", "--allow-shared-cores", "--config"]);
    c_cmd.arg(&cfg).arg("--out").arg(&c_dir);
    let c = run("run-c", c_cmd, &tmp);
    assert_eq!(c.code(), Some(0), "--allow-shared-cores: {}", c.stderr);
    assert!(c.stderr.contains("also used by") && c.stderr.contains(&a_pid), "{}", c.stderr);

    // A was not disturbed: its lock-step trace is the simulator's, byte for byte.
    a.expect_exit(Duration::from_secs(120), 0);
    let sim_dir = tmp.join("sim");
    let mut s = turret(&["sim", "--duration", "30", "--delay-samples", "1", "--config"]);
    s.arg(&cfg).arg("--out").arg(&sim_dir);
    assert_eq!(run("sim", s, &tmp).code(), Some(0));
    assert!(read_trace_text(&a_dir) == read_trace_text(&sim_dir), "run A's lock-step trace differs from the sim");

    // Released at the end: the files are empty and the next run starts without a word about them.
    for core in [0, 1] {
        let text = std::fs::read_to_string(Path::new(RESERVATIONS).join(format!("cpu{core}.lock"))).unwrap();
        assert_eq!(text, "", "core {core} still names a holder after the run ended");
    }
    let d_dir = tmp.join("d");
    let mut d_cmd = turret(&["run", "--lockstep", "--duration", "0.1", "--no-plots", "--config"]);
    d_cmd.arg(&cfg).arg("--out").arg(&d_dir);
    let d = run("run-d", d_cmd, &tmp);
    assert_eq!(d.code(), Some(0), "{}", d.stderr);
    assert!(!d.stderr.contains("reserv"), "{}", d.stderr);
}

#[test]
fn lockstep_run_decimated_and_without_trace() {
    let _rt = rt_lock();
    let tmp = TempDir::new("newcomer-run-trace");
    let cfg = tmp.write_config("cfg.toml", &format!("[rt]\nservice_prefix = \"{}\"\n", unique_prefix("trace")));
    let go = |name: &str, extra: &[&str]| {
        let dir = tmp.join(name);
        let mut c = turret(&["run", "--lockstep", "--duration", "0.5", "--no-plots", "--config"]);
        c.arg(&cfg).arg("--out").arg(&dir).args(extra);
        let r = run(name, c, &tmp);
        assert_eq!(r.code(), Some(0), "{name}: {}\n{}", r.stdout, r.stderr);
        (dir, r)
    };
    let (dec, _) = go("dec", &["--decimate", "5"]);
    let sim_dir = tmp.join("sim");
    let mut s = turret(&["sim", "--duration", "0.5", "--decimate", "5", "--config"]);
    s.arg(&cfg).arg("--out").arg(&sim_dir);
    assert_eq!(run("sim", s, &tmp).code(), Some(0));
    assert_eq!(trace_lines(&dec), trace_lines(&sim_dir), "decimated lock-step and decimated sim differ");
    assert_eq!(trace_lines(&dec).len(), 1 + 100);

    let (none, r) = go("none", &["--no-trace"]);
    assert!(!none.join("trace.csv").exists());
    assert!(none.join("summary.json").exists() && none.join("report.txt").exists());
    assert_eq!(read_summary(&none).cycles, 500);
    assert!(r.stdout.contains("--no-trace"), "the report should say why there is no trace:\n{}", r.stdout);
}

#[test]
fn unprivileged_default_run_uses_a_per_user_ipc_dir_and_reports_the_kernel() {
    assert!(effective_uid() == 0, "this test must run as root to switch to nobody");
    let _rt = rt_lock();
    // The situation of the issue: root's /tmp/iceoryx2 (0750) exists.
    if std::fs::create_dir("/tmp/iceoryx2").is_ok() {
        std::fs::set_permissions("/tmp/iceoryx2", std::fs::Permissions::from_mode(0o750)).unwrap();
    }
    let tmp = TempDir::new("newcomer-nobody");
    // Copies of the binaries nobody can reach, wherever the clone is (a 0700 home directory too).
    let bin_dir = tmp.subdir("bin");
    for name in ["controller", "plant-emu", "turret"] {
        let to = bin_dir.join(name);
        std::fs::copy(bin(name), &to).unwrap_or_else(|e| panic!("cannot copy {name} to {}: {e}", to.display()));
        std::fs::set_permissions(&to, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    tmp.open_to_everyone();
    std::fs::set_permissions(&bin_dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = tmp.join("run");
    let args: Vec<std::ffi::OsString> =
        ["run", "--duration", "1", "--no-plots", "--out"].iter().map(Into::into).chain([out.clone().into()]).collect();
    let mut cmd = as_nobody(&bin_dir.join("turret"), &args);
    cmd.env_remove("XDG_RUNTIME_DIR");
    let r = run("nobody-run", cmd, &tmp);
    assert_eq!(r.code(), Some(0), "unprivileged default run:\n{}\n{}", r.stdout, r.stderr);
    let lines: Vec<&str> = r.stderr.lines().filter(|l| l.contains("/tmp/turret-65534")).collect();
    assert_eq!(lines.len(), 1, "one line about the per-user iceoryx2 directory:\n{}", r.stderr);
    assert!(lines[0].contains("/tmp/iceoryx2"), "it names why: {}", lines[0]);
    let m = std::fs::metadata("/tmp/turret-65534").unwrap();
    assert_eq!(m.permissions().mode() & 0o777, 0o700);
    let summary = read_summary(&out);
    assert_eq!(summary.cycles, 1000);
    let rt = &summary.rt["controller"];
    assert!(!rt.preempt_model.is_empty() && !rt.preempt_source.is_empty(), "{rt:?}");
    let report = std::fs::read_to_string(out.join("report.txt")).unwrap();
    assert!(report.contains(&format!("preemption model {}", rt.preempt_model)), "{report}");
    let fully = ["PREEMPT_RT", "full", "lazy"].contains(&rt.preempt_model.as_str());
    assert_eq!(report.contains("WARNING: the kernel is not fully preemptible"), !fully, "{report}");
}

#[test]
fn a_process_that_cannot_start_gives_one_line_and_no_report() {
    let _rt = rt_lock();
    let tmp = TempDir::new("newcomer-nostart");
    let not_a_dir = tmp.join("plain-file");
    std::fs::write(&not_a_dir, "").unwrap();
    let cfg = tmp.write_config(
        "cfg.toml",
        &format!(
            "[rt]\nservice_prefix = \"{}\"\nipc_root_dir = \"{}/\"\n",
            unique_prefix("nostart"),
            not_a_dir.display()
        ),
    );
    let out = tmp.join("run");
    let mut c = turret(&["run", "--duration", "1", "--no-plots", "--config"]);
    c.arg(&cfg).arg("--out").arg(&out);
    let r = run("nostart", c, &tmp);
    assert_eq!(r.code(), Some(1), "{}\n{}", r.stdout, r.stderr);
    assert_eq!(r.stdout, "", "no report of 0 cycles");
    assert!(!out.join("report.txt").exists());
    let last = r.stderr.lines().last().unwrap_or_default();
    assert!(
        last.contains("did not start") && last.contains("rt.ipc_root_dir"),
        "cause and fix in one line:\n{}",
        r.stderr
    );
}

/// Spawns `cmd` with stdout (and, with `merge`, stderr) into a pipe, reads `lines` lines, closes the pipe
/// and returns the exit code and stderr.
fn closed_early(mut cmd: Command, lines: usize, merge: bool, log: &Path) -> (Option<i32>, String) {
    // One file per call (the tests of this binary run in parallel and may share `log`).
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let err_path = log.join(format!("closed-early-{n}.stderr"));
    let (reader, writer) = std::io::pipe().unwrap();
    cmd.stdin(Stdio::null()).stdout(writer.try_clone().unwrap());
    if merge {
        cmd.stderr(writer);
    } else {
        drop(writer);
        cmd.stderr(std::fs::File::create(&err_path).unwrap());
    }
    let mut child = cmd.spawn().unwrap();
    drop(cmd); // our copies of the write end
    let mut r = BufReader::new(reader);
    for _ in 0..lines {
        let mut l = String::new();
        if r.read_line(&mut l).unwrap() == 0 {
            break;
        }
    }
    drop(r);
    let st = child.wait().unwrap();
    let mut stderr = String::new();
    if let Ok(mut f) = std::fs::File::open(&err_path) {
        f.read_to_string(&mut stderr).unwrap();
    }
    (st.code(), stderr)
}

#[test]
fn every_command_ends_quietly_with_0_when_stdout_closes_early() {
    let _rt = rt_lock();
    let tmp = TempDir::new("newcomer-head");
    let sim_dir = tmp.join("sim");
    assert_eq!(sim(&tmp, "sim", &sim_dir, &[]).code(), Some(0));
    for (what, cmd) in [
        ("report", turret(&["report", "--no-plots", sim_dir.to_str().unwrap()])),
        ("config", turret(&["config"])),
        ("help", turret(&["--help"])),
        ("sim", turret(&["sim", "--duration", "0.5", "--overwrite", "--out", sim_dir.to_str().unwrap()])),
    ] {
        let (code, stderr) = closed_early(cmd, 1, false, tmp.path());
        assert_eq!(code, Some(0), "turret {what} | head -1: {stderr}");
        assert!(!stderr.contains("panicked") && !stderr.contains("Broken pipe"), "{what}: {stderr}");
    }
    // turret run 2>&1 | head -3: the run still completes, writes its report, and exits 0.
    let out = tmp.join("run");
    let cfg = tmp.write_config("cfg.toml", &format!("[rt]\nservice_prefix = \"{}\"\n", unique_prefix("head")));
    let mut c = turret(&["run", "--duration", "1", "--no-plots", "--config"]);
    c.arg(&cfg).arg("--out").arg(&out);
    let (code, _) = closed_early(c, 3, true, tmp.path());
    assert_eq!(code, Some(0), "turret run 2>&1 | head -3");
    assert!(out.join("report.txt").exists(), "the run did not finish its report");
    for p in ["controller", "plant"] {
        assert_eq!(read_status(&out, p).exit, "completed", "{p}");
    }
}
