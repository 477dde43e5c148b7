//! Helpers shared by the integration tests: locating the release binaries, temporary run directories, unique
//! service prefixes, the global real-time lock, spawning/stopping processes with timeouts, and reading a
//! run's outputs (trace.csv, *-status.json, summary.json) with the turret_telemetry types.
//!
//! Every test that runs a real-time pair holds [`rt_lock`] for its whole duration: the machine has two
//! cores, so two pairs at once would measure each other, not themselves.

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::collections::BTreeSet;
use std::ffi::OsStr;
use std::fs::File;
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use turret_telemetry::{ProcessStatus, Summary, TRACE_HEADER, TraceRow, status_file_name};

pub use turret_telemetry::flags;

const BUILD_HINT: &str = "build them first with `cargo build --release --workspace --bins`";

/// The workspace root (this package lives in `<root>/tests`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// Where the release binaries are: beside the running test binary, else `$CARGO_TARGET_DIR/release` or
/// `<root>/target/release`.
pub fn release_dir() -> PathBuf {
    // The test binary itself sits in <target>/release/deps/: its grandparent is the release directory whatever
    // set the target directory (CARGO_TARGET_DIR, `build.target-dir` in a cargo config, --target-dir).
    if let Some(dir) = std::env::current_exe().ok().and_then(|exe| Some(exe.parent()?.parent()?.to_path_buf()))
        && dir.file_name().is_some_and(|n| n == "release")
    {
        return dir;
    }
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| workspace_root().join("target"));
    let target = if target.is_absolute() { target } else { workspace_root().join(target) };
    target.join("release")
}

/// Path of a release binary; panics with how to build it when it is missing. The RT tests need the release
/// build (a debug build cannot hold the 1 kHz loop), so they never fall back to target/debug.
pub fn bin(name: &str) -> PathBuf {
    let p = release_dir().join(name);
    assert!(p.is_file(), "release binary `{name}` not found at {}: {BUILD_HINT}", p.display());
    p
}

pub fn controller_bin() -> PathBuf {
    bin("controller")
}
pub fn plant_bin() -> PathBuf {
    bin("plant-emu")
}
pub fn turret_bin() -> PathBuf {
    bin("turret")
}
/// The test-only broken plant (tests/bin/hostile_plant.rs).
pub fn hostile_bin() -> PathBuf {
    bin("hostile-plant")
}

static COUNTER: AtomicU64 = AtomicU64::new(0);

fn nonce() -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let t = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_micros()) % 1_000_000_000;
    format!("{}-{n}-{t}", std::process::id())
}

/// A service prefix no other test (or earlier run of this one) uses: `tt-<test>-<pid>-<n>-<time>`.
pub fn unique_prefix(test: &str) -> String {
    let clean: String = test.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect();
    format!("tt-{clean}-{}", nonce())
}

/// A temporary directory, removed on drop unless the test panicked (then kept, and its path printed) or
/// TURRET_KEEP_TEST_DIRS is set.
#[derive(Debug)]
pub struct TempDir {
    path: PathBuf,
}

impl TempDir {
    pub fn new(test: &str) -> TempDir {
        let path = std::env::temp_dir().join("turret-tests").join(format!("{test}-{}", nonce()));
        std::fs::create_dir_all(&path).unwrap_or_else(|e| panic!("cannot create {}: {e}", path.display()));
        TempDir { path }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn join(&self, p: impl AsRef<Path>) -> PathBuf {
        self.path.join(p)
    }

    /// A subdirectory, created.
    pub fn subdir(&self, name: &str) -> PathBuf {
        let p = self.path.join(name);
        std::fs::create_dir_all(&p).unwrap_or_else(|e| panic!("cannot create {}: {e}", p.display()));
        p
    }

    /// Writes a config file (TOML text) and returns its path.
    pub fn write_config(&self, name: &str, toml: &str) -> PathBuf {
        let p = self.path.join(name);
        std::fs::write(&p, toml).unwrap_or_else(|e| panic!("cannot write {}: {e}", p.display()));
        p
    }

    /// Writes `cfg.toml`, a run configuration with its own service prefix (from `test`) and watchdogs of 200
    /// periods on both sides (the default, written out so a reader of the test sees it): this VM stalls for
    /// 5-20 ms now and then (docs/results.md), and once for 50 ms in the telemetry bridge's test under CI's
    /// load (2026-12-24, with a watchdog of 50: one peer loss, not reproduced in 5 runs alone). A peer loss in
    /// a test on this config must come from what the test puts beside the run (a loop blocked on it for
    /// 200 ms or more) or not at all.
    pub fn write_run_config(&self, test: &str) -> PathBuf {
        let prefix = unique_prefix(test);
        self.write_config(
            "cfg.toml",
            &format!(
                "[rt]\nservice_prefix = \"{prefix}\"\n[controller]\nwatchdog_periods = 200\n[plant]\nwatchdog_periods = 200\n"
            ),
        )
    }

    /// Makes the directory (and its parents up to the temp dir) usable by any user, for the unprivileged run.
    pub fn open_to_everyone(&self) {
        let mut p = self.path.as_path();
        let top = std::env::temp_dir();
        loop {
            let _ = std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o777));
            match p.parent() {
                Some(parent) if parent != top && parent.starts_with(&top) => p = parent,
                _ => break,
            }
        }
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() || std::env::var_os("TURRET_KEEP_TEST_DIRS").is_some() {
            eprintln!("test files kept in {}", self.path.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Holds the global real-time lock (flock on /tmp/turret-rt.lock) while alive.
#[derive(Debug)]
pub struct RtLock {
    _file: File,
}

/// Blocks until no other real-time pair (in this or any other process) is running.
pub fn rt_lock() -> RtLock {
    let path = Path::new("/tmp/turret-rt.lock");
    let file = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .unwrap_or_else(|e| panic!("cannot open {}: {e}", path.display()));
    // Others (e.g. a test run as another user) must be able to take it too.
    let _ = std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o666));
    file.lock().unwrap_or_else(|e| panic!("cannot flock {}: {e}", path.display()));
    RtLock { _file: file }
}

/// A spawned process whose stderr (and stdout) go to files in `log_dir`, killed on drop if still running.
#[derive(Debug)]
pub struct Proc {
    pub name: String,
    child: Child,
    stderr_path: PathBuf,
    stdout_path: PathBuf,
    status: Option<ExitStatus>,
}

impl Proc {
    /// Spawns `cmd`, its output captured under `log_dir/<name>.stderr|.stdout`.
    pub fn spawn(name: &str, mut cmd: Command, log_dir: &Path) -> Proc {
        let stderr_path = log_dir.join(format!("{name}.stderr"));
        let stdout_path = log_dir.join(format!("{name}.stdout"));
        let err = File::create(&stderr_path).expect("create stderr log");
        let out = File::create(&stdout_path).expect("create stdout log");
        cmd.stdin(Stdio::null()).stdout(out).stderr(err);
        let child = cmd.spawn().unwrap_or_else(|e| panic!("cannot spawn {name} ({cmd:?}): {e}"));
        Proc { name: name.to_string(), child, stderr_path, stdout_path, status: None }
    }

    pub fn pid(&self) -> Pid {
        Pid::from_raw(self.child.id() as i32)
    }

    pub fn signal(&self, sig: Signal) {
        if self.status.is_none() {
            let _ = kill(self.pid(), sig);
        }
    }

    /// SIGKILL (a crash) and reap.
    pub fn kill9(&mut self) -> ExitStatus {
        self.signal(Signal::SIGKILL);
        self.wait_timeout(Duration::from_secs(5)).unwrap_or_else(|| panic!("{} survived SIGKILL", self.name))
    }

    pub fn try_status(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    pub fn is_running(&mut self) -> bool {
        self.try_status().is_none()
    }

    /// Waits at most `timeout`; None if still running.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(st) = self.try_status() {
                return Some(st);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits at most `timeout` and panics (killing it) if it does not end, showing its stderr.
    pub fn wait_or_kill(&mut self, timeout: Duration) -> ExitStatus {
        match self.wait_timeout(timeout) {
            Some(st) => st,
            None => {
                self.kill9();
                panic!("{} did not end within {timeout:?}; stderr:\n{}", self.name, self.stderr());
            }
        }
    }

    /// Waits and asserts exit code `code`, showing the process's stderr otherwise.
    pub fn expect_exit(&mut self, timeout: Duration, code: i32) -> ExitStatus {
        let st = self.wait_or_kill(timeout);
        assert_eq!(
            st.code(),
            Some(code),
            "{} exited with {st} (expected {code}); stderr:\n{}",
            self.name,
            self.stderr()
        );
        st
    }

    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    pub fn stdout(&self) -> String {
        std::fs::read_to_string(&self.stdout_path).unwrap_or_default()
    }
}

/// A process still running when its test ends (it failed, or left it to the drop) gets SIGTERM first and
/// SIGKILL only if it has not ended 10 s later: a SIGKILLed `turret run` leaves its pair running, holding the
/// core reservations it inherited, and the next test of the same binary, which starts at once, would find the
/// cores reserved by a run nobody waits for.
impl Drop for Proc {
    fn drop(&mut self) {
        if self.try_status().is_none() {
            self.signal(Signal::SIGTERM);
            if self.wait_timeout(Duration::from_secs(10)).is_none() {
                let _ = self.child.kill();
                let _ = self.child.wait();
            }
        }
    }
}

/// Arguments common to both RT binaries.
#[derive(Debug, Clone)]
pub struct RtArgs {
    pub config: Option<PathBuf>,
    pub out: PathBuf,
    pub prefix: String,
    pub lockstep: bool,
    pub duration_s: Option<f64>,
    pub require_rt: bool,
    pub extra: Vec<String>,
}

impl RtArgs {
    pub fn new(out: &Path, prefix: &str) -> RtArgs {
        RtArgs {
            config: None,
            out: out.to_path_buf(),
            prefix: prefix.to_string(),
            lockstep: false,
            duration_s: None,
            require_rt: false,
            extra: Vec::new(),
        }
    }

    pub fn apply(&self, cmd: &mut Command) {
        if let Some(c) = &self.config {
            cmd.arg("--config").arg(c);
        }
        cmd.arg("--out").arg(&self.out).arg("--service-prefix").arg(&self.prefix);
        if self.lockstep {
            cmd.arg("--lockstep");
        }
        if let Some(d) = self.duration_s {
            cmd.arg("--duration-s").arg(d.to_string());
        }
        if self.require_rt {
            cmd.arg("--require-rt");
        }
        cmd.args(&self.extra);
    }

    pub fn command(&self, bin: &Path) -> Command {
        let mut cmd = Command::new(bin);
        self.apply(&mut cmd);
        cmd
    }
}

/// Spawns plant-emu with `args` (logs in `args.out`).
pub fn spawn_plant(name: &str, args: &RtArgs) -> Proc {
    std::fs::create_dir_all(&args.out).expect("create out dir");
    Proc::spawn(name, args.command(&plant_bin()), &args.out)
}

/// Spawns the controller with `args` (logs in `args.out`).
pub fn spawn_controller(name: &str, args: &RtArgs) -> Proc {
    std::fs::create_dir_all(&args.out).expect("create out dir");
    Proc::spawn(name, args.command(&controller_bin()), &args.out)
}

/// Output of a process run to completion.
#[derive(Debug)]
pub struct Finished {
    pub status: ExitStatus,
    pub stdout: String,
    pub stderr: String,
}

impl Finished {
    pub fn code(&self) -> Option<i32> {
        self.status.code()
    }
}

/// Runs `cmd` to completion (killing it after `timeout`, then panicking), output captured.
pub fn run_to_end(name: &str, cmd: Command, log_dir: &Path, timeout: Duration) -> Finished {
    let mut p = Proc::spawn(name, cmd, log_dir);
    let status = p.wait_or_kill(timeout);
    Finished { status, stdout: p.stdout(), stderr: p.stderr() }
}

/// Polls `cond` every 10 ms until it holds (true) or `timeout` passes (false).
pub fn wait_for(timeout: Duration, cond: impl FnMut() -> bool) -> bool {
    wait_every(Duration::from_millis(10), timeout, cond)
}

/// How long [`wait_until`] waits by default: generous, because the VM stalls for milliseconds and builds share
/// its two cores; a condition that holds comes long before, and only a broken run waits this long.
pub const PATIENCE: Duration = Duration::from_secs(60);

/// Waits until `cond` holds, polling every 20 ms: the condition a test needs, where a fixed sleep would only
/// hope for it. Panics after `timeout` naming `what` was awaited, so a failure says what did not happen.
pub fn wait_until(what: &str, timeout: Duration, cond: impl FnMut() -> bool) {
    assert!(wait_every(Duration::from_millis(20), timeout, cond), "waited {timeout:?} in vain for {what}");
}

/// Polls `cond` every `every` until it holds (true) or `timeout` passes (false).
fn wait_every(every: Duration, timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    loop {
        if cond() {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(every);
    }
}

/// The number of rows after the last row flagged SAFE_COMMAND (all rows when there is none) that answered a
/// fresh state with the law's command: how long the current peer has been served.
pub fn normal_rows_since_last_safe(rows: &[TraceRow]) -> usize {
    let from = rows.iter().rposition(|r| r.flags & flags::SAFE_COMMAND != 0).map_or(0, |i| i + 1);
    rows[from..].iter().filter(|r| r.flags & (flags::STALE_INPUT | flags::SAFE_COMMAND) == 0).count()
}

/// The raw text of DIR/trace.csv.
pub fn read_trace_text(dir: &Path) -> String {
    let p = dir.join("trace.csv");
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

/// DIR/trace.csv parsed; panics naming the line if the header or a row is wrong.
pub fn read_trace(dir: &Path) -> Vec<TraceRow> {
    let text = read_trace_text(dir);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(TRACE_HEADER), "{}: wrong or missing header", dir.join("trace.csv").display());
    lines
        .enumerate()
        .map(|(i, l)| TraceRow::parse_csv(l).unwrap_or_else(|e| panic!("trace.csv line {}: {e}: {l:?}", i + 2)))
        .collect()
}

/// The complete lines of a file another process is still writing (it flushes in blocks, so a partial last
/// line is left out); empty while the file does not exist yet.
pub fn complete_lines(path: &Path) -> Vec<String> {
    let Ok(text) = std::fs::read_to_string(path) else { return Vec::new() };
    let end = text.rfind('\n').map_or(0, |i| i + 1);
    text[..end].lines().map(str::to_string).collect()
}

/// The rows of DIR/trace.csv written so far by a running controller (complete lines only).
pub fn trace_rows_so_far(dir: &Path) -> Vec<TraceRow> {
    complete_lines(&dir.join("trace.csv")).iter().skip(1).filter_map(|l| TraceRow::parse_csv(l).ok()).collect()
}

/// `turret set --run DIR ARGS...`, retried while the run's live service is not up yet ("no such run": a run
/// still starting); the first answer of a live controller is returned.
pub fn set_when_up(tmp: &TempDir, dir: &Path, args: &[&str]) -> Finished {
    let mut all = vec!["set", "--run", dir.to_str().expect("a UTF-8 run directory")];
    all.extend(args);
    let mut last = None;
    let up = wait_for(Duration::from_secs(30), || {
        let mut cmd = Command::new(turret_bin());
        cmd.args(&all);
        let f = run_to_end("turret-set", cmd, tmp.path(), Duration::from_secs(120));
        let not_up = f.code() == Some(2) && f.stderr.contains("no such run");
        last = Some(f);
        !not_up
    });
    let f = last.expect("tried at least once");
    assert!(up, "the run's live service never came up: {}", f.stderr);
    f
}

/// `turret set`'s answer "applied at cycle N (t = ...)" -> N.
pub fn applied_cycle(stdout: &str) -> u64 {
    let rest = stdout.split("applied at cycle ").nth(1).unwrap_or_else(|| panic!("no cycle in: {stdout}"));
    rest.split_whitespace().next().and_then(|n| n.parse().ok()).unwrap_or_else(|| panic!("bad cycle in: {stdout}"))
}

/// Waits until a running controller's trace holds at least `rows` rows: proof that the loop runs, where a fixed
/// sleep would only hope so. Panics naming the process if it does not come within `timeout`.
pub fn wait_for_trace_rows(p: &mut Proc, dir: &Path, rows: usize, timeout: Duration) {
    let ok = wait_for(timeout, || !p.is_running() || trace_rows_so_far(dir).len() >= rows);
    let running = p.is_running();
    assert!(
        ok && running,
        "{} has not written {rows} trace rows in {timeout:?} (running: {running}):\n{}",
        p.name,
        p.stderr()
    );
}

/// `turret replay DIR` recomputes all `cycles` of the run bit for bit (stale, rejected and safe cycles too).
pub fn assert_replays_identically(dir: &Path, cycles: u64) {
    let mut cmd = Command::new(turret_bin());
    cmd.arg("replay").arg(dir);
    let done = run_to_end("turret-replay", cmd, dir, Duration::from_secs(120));
    assert_eq!(done.code(), Some(0), "replay of {}:\n{}\n{}", dir.display(), done.stdout, done.stderr);
    assert!(done.stdout.contains(&format!("replayed {cycles} cycles: identical")), "{}", done.stdout);
}

/// One line of ipc-monitor's log: a state or a command that crossed the services.
#[derive(Debug, Clone, Copy)]
pub struct Seen {
    pub state: bool,
    /// The state's seq, or the seq the command answers.
    pub seq: u64,
    pub flags: u32,
    /// The state's applied voltages, or the command's.
    pub u: [f64; 2],
}

/// ipc-monitor's whole log (after it exited).
pub fn read_monitor(path: &Path) -> Vec<Seen> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    parse_monitor(path, text.lines())
}

/// What a running ipc-monitor has flushed so far (it flushes every ~0.2 s; complete lines only).
pub fn read_monitor_so_far(path: &Path) -> Vec<Seen> {
    let lines = complete_lines(path);
    parse_monitor(path, lines.iter().map(String::as_str))
}

/// The number of runs of states flagged SAFE_APPLIED (the plant's safe command) in ipc-monitor's log.
pub fn safe_runs(seen: &[Seen]) -> usize {
    let mut prev = false;
    let mut runs = 0;
    for s in seen.iter().filter(|s| s.state) {
        let safe = s.flags & ipc_types::state_flags::SAFE_APPLIED != 0;
        runs += usize::from(safe && !prev);
        prev = safe;
    }
    runs
}

fn parse_monitor<'a>(path: &Path, lines: impl Iterator<Item = &'a str>) -> Vec<Seen> {
    lines
        .skip(1)
        .enumerate()
        .map(|(i, l)| {
            let c: Vec<&str> = l.split(',').collect();
            fn field<T: std::str::FromStr>(c: &[&str], j: usize, path: &Path, line: usize) -> T {
                c.get(j).and_then(|v| v.parse().ok()).unwrap_or_else(|| {
                    panic!("{} line {line}: not kind,seq,flags,u_m,u_c: {:?}", path.display(), c.join(","))
                })
            }
            Seen {
                state: c[0] == "state",
                seq: field(&c, 1, path, i + 2),
                flags: field(&c, 2, path, i + 2),
                u: [field(&c, 3, path, i + 2), field(&c, 4, path, i + 2)],
            }
        })
        .collect()
}

/// DIR/<process>-status.json (`process` = "controller" or "plant").
pub fn read_status(dir: &Path, process: &str) -> ProcessStatus {
    let p = dir.join(status_file_name(process));
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: not a ProcessStatus: {e}\n{text}", p.display()))
}

/// DIR/summary.json.
pub fn read_summary(dir: &Path) -> Summary {
    let p = dir.join("summary.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: not a Summary: {e}\n{text}", p.display()))
}

/// Rows whose flags contain `bit`.
pub fn count_flag(rows: &[TraceRow], bit: u32) -> usize {
    rows.iter().filter(|r| r.flags & bit != 0).count()
}

/// The cycles of the trace are 0, 1, 2, ... with none missing or repeated.
pub fn assert_consecutive_cycles(rows: &[TraceRow]) {
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.cycle, i as u64, "trace row {i} has cycle {} (a cycle is missing or repeated)", r.cycle);
    }
}

/// Runs of consecutive rows having `bit`, as (first index, length), in order.
pub fn flag_runs(rows: &[TraceRow], bit: u32) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut start = None;
    for (i, r) in rows.iter().enumerate() {
        match (r.flags & bit != 0, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                runs.push((s, i - s));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        runs.push((s, rows.len() - s));
    }
    runs
}

/// The effective user id of this process (owner of /proc/self).
pub fn effective_uid() -> u32 {
    std::os::unix::fs::MetadataExt::uid(&std::fs::metadata("/proc/self").expect("/proc/self"))
}

/// The iceoryx2 state directories (shared memory and the node/service registry).
pub const IPC_DIRS: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2"];

/// Every file (recursively) under the iceoryx2 state directories.
pub fn ipc_files() -> BTreeSet<PathBuf> {
    let mut out = BTreeSet::new();
    for d in IPC_DIRS {
        walk(Path::new(d), &mut out);
    }
    out
}

fn walk(dir: &Path, out: &mut BTreeSet<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let p = e.path();
        match e.file_type() {
            Ok(t) if t.is_dir() => walk(&p, out),
            Ok(_) => {
                out.insert(p);
            }
            Err(_) => {}
        }
    }
}

/// Files under the iceoryx2 directories whose name or (small, readable) content mentions `prefix`: iceoryx2
/// names most files by a hash, but its static service and node descriptions carry the names in clear text.
pub fn ipc_files_mentioning(prefix: &str) -> Vec<PathBuf> {
    ipc_files()
        .into_iter()
        .filter(|p| {
            p.to_string_lossy().contains(prefix)
                || std::fs::metadata(p).is_ok_and(|m| m.len() <= 1 << 20)
                    && std::fs::read(p).is_ok_and(|b| contains(&b, prefix.as_bytes()))
        })
        .collect()
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    !needle.is_empty() && hay.windows(needle.len()).any(|w| w == needle)
}

/// Runs `cmd` as user/group 65534 (nobody) with no supplementary groups, via setpriv.
pub fn as_nobody<S: AsRef<OsStr>>(bin: &Path, args: &[S]) -> Command {
    let mut cmd = Command::new("setpriv");
    cmd.args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"]).arg(bin).args(args.iter().map(AsRef::as_ref));
    cmd
}
