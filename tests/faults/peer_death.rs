//! Death and silence told apart (docs/faults.md, "The watchdog").
//!
//! - kill -9 of either process at a random cycle, 10 times in a row with the peer restarted each time: the
//!   survivor applies its safe state after the last period the dead peer served and holds it, and every loss
//!   was the death (told by the death watcher, never by the silence window of 1000 periods); every death was
//!   told by the dead process's life lock (the kernel's robust-futex release at the start of the exit,
//!   rt/os/src/life.rs), not by the slower pidfd. How many periods the safe state took is printed, not bounded:
//!   it depends on the machine;
//! - SIGSTOP of the controller for three silence windows, then SIGCONT: the controller reports no peer loss (it
//!   was the one stopped, the plant kept publishing), the plant reports one (silence, not death) and recovers.

use nix::sys::signal::Signal;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use turret_tests::*;

/// The silence window of the kill tests: a second of evidence, so that a loss counted as a death was the death
/// watcher's. The periods from the last one the dead peer served to the survivor's safe state are printed and
/// reported in docs/faults.md ("The watchdog"): 0 to 1 on this VM by the life lock; the pidfd alone gave 2 to 7
/// (the kernel takes 1.3 to 6 ms from SIGKILL to the pidfd's notice for our mlocked RT processes).
const LONG_WINDOW: u64 = 1000;
const KILLS: usize = 10;
/// Cycles the survivor is served by each new peer before the next kill (then a random pause).
const SERVED: usize = 200;

fn config(tmp: &TempDir, prefix: &str, window: Option<u64>) -> PathBuf {
    let w = window.map_or(String::new(), |w| format!("watchdog_periods = {w}\n"));
    tmp.write_config(
        "cfg.toml",
        &format!(
            "[rt]\nservice_prefix = \"{prefix}\"\n[controller]\n{w}on_peer_loss = \"wait\"\n[plant]\n{w}safe_command = \"zero\"\n"
        ),
    )
}

fn args(tmp: &TempDir, cfg: &Path, prefix: &str, out: &str, duration_s: Option<f64>) -> RtArgs {
    let mut a = RtArgs::new(&tmp.subdir(out), prefix);
    a.config = Some(cfg.to_path_buf());
    a.duration_s = duration_s;
    a
}

/// The cycles a running controller (trace in `out`) has been served by its current peer, as far as written.
fn served(out: &Path) -> usize {
    normal_rows_since_last_safe(&trace_rows_so_far(out))
}

/// A small xorshift generator, seeded from the clock and printed, so a failing order of kills can be replayed.
/// It draws the kill instants only: every wait for a state of the run is a wait on that state.
struct Rng(u64);

impl Rng {
    fn new(test: &str) -> Rng {
        let seed = std::env::var("TURRET_KILL_SEED")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| SystemTime::now().duration_since(UNIX_EPOCH).map_or(1, |d| d.as_nanos() as u64) | 1);
        eprintln!("{test}: kill times seeded with TURRET_KILL_SEED={seed}");
        Rng(seed)
    }
    /// Uniform in [lo, hi) milliseconds.
    fn ms(&mut self, lo: u64, hi: u64) -> Duration {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        Duration::from_millis(lo + self.0 % (hi - lo))
    }
}

#[test]
fn plant_killed_ten_times_controller_goes_safe_on_the_death_not_the_window_and_resumes_with_each_new_plant() {
    let _rt = rt_lock();
    let tmp = TempDir::new("plant-kill9");
    let prefix = unique_prefix("plant-kill9");
    let cfg = config(&tmp, &prefix, Some(LONG_WINDOW));
    let mut rng = Rng::new("plant kill");
    let c_args = args(&tmp, &cfg, &prefix, "controller", Some(120.0));

    let mut plant = spawn_plant("plant-0", &args(&tmp, &cfg, &prefix, "plant0", None));
    let mut controller = spawn_controller("controller", &c_args);
    for i in 1..=KILLS {
        wait_until(&format!("the controller served {SERVED} cycles by plant {}", i - 1), PATIENCE, || {
            served(&c_args.out) >= SERVED
        });
        std::thread::sleep(rng.ms(0, 800)); // the kill's random instant
        assert!(controller.is_running(), "controller ended early:\n{}", controller.stderr());
        assert!(plant.is_running(), "plant {} ended early:\n{}", i - 1, plant.stderr());
        plant.kill9();
        // The controller holds the safe command; a new plant on the same prefix cleans the dead one's leftovers.
        // It starts once the trace shows this kill's outage 100 safe cycles long (an outage, not a hiccup).
        wait_until(&format!("100 cycles of the controller's safe command after kill {i}"), PATIENCE, || {
            let runs = flag_runs(&trace_rows_so_far(&c_args.out), flags::SAFE_COMMAND);
            runs.len() >= i && runs.last().is_some_and(|&(_, len)| len >= 100)
        });
        plant = spawn_plant(&format!("plant-{i}"), &args(&tmp, &cfg, &prefix, &format!("plant{i}"), None));
    }
    wait_until(&format!("the controller served {SERVED} cycles by the last plant"), PATIENCE, || {
        served(&c_args.out) >= SERVED
    });
    assert!(controller.is_running(), "controller ended early:\n{}", controller.stderr());
    controller.signal(Signal::SIGTERM);
    controller.expect_exit(Duration::from_secs(20), 0);
    plant.signal(Signal::SIGTERM);
    plant.expect_exit(Duration::from_secs(10), 0);

    let rows = read_trace(&c_args.out);
    let status = read_status(&c_args.out, "controller");
    assert_consecutive_cycles(&rows);
    assert!(rows.iter().all(|r| r.u_v.iter().all(|u| u.is_finite())), "non-finite command in the trace");
    // The outages: runs of stale cycles of 50 or more (the plant was gone until the trace showed 100 cycles of
    // the safe command, plus its start-up).
    let outages: Vec<(usize, usize)> =
        flag_runs(&rows, flags::STALE_INPUT).into_iter().filter(|&(_, len)| len >= 50).collect();
    assert_eq!(outages.len(), KILLS, "one outage per kill expected, found {outages:?}");
    for (n, &(start, len)) in outages.iter().enumerate() {
        // Cycle `start - 1` consumed the dead plant's last state: the last period it served.
        assert!(start > 0);
        let first_safe = (start..start + len)
            .find(|&i| rows[i].flags & flags::SAFE_COMMAND != 0)
            .unwrap_or_else(|| panic!("kill {}: no safe command in the {len} stale cycles from {start}", n + 1));
        let after = first_safe - (start - 1);
        eprintln!("plant kill {}: safe command {after} cycle(s) after the last state, outage {len} cycles", n + 1);
        // The safe command began at the cycle the watchdog declared the loss, and that loss was the death.
        let loss = status.faults.iter().find(|f| f.kind == "peer_loss" && f.cycle == rows[first_safe].cycle);
        let loss = loss.unwrap_or_else(|| {
            panic!("kill {}: no peer_loss fault at cycle {}: {:?}", n + 1, rows[first_safe].cycle, status.faults)
        });
        assert!(loss.detail.contains("process ended"), "kill {}: a loss by silence, not the death: {loss:?}", n + 1);
        for r in &rows[first_safe..start + len] {
            assert!(
                r.flags & flags::SAFE_COMMAND != 0,
                "cycle {}: safe command not held while the plant is gone",
                r.cycle
            );
            assert_eq!(r.u_v, [0.0, 0.0], "cycle {}: the safe command is zero volts", r.cycle);
        }
        // Resumed with the restarted plant: the law's commands on fresh states before the next outage.
        let next = outages.get(n + 1).map_or(rows.len(), |o| o.0);
        let normal = rows[start + len..next]
            .iter()
            .filter(|r| r.flags & (flags::STALE_INPUT | flags::SAFE_COMMAND) == 0)
            .count();
        assert!(normal >= SERVED, "kill {}: only {normal} normal cycles with plant {}", n + 1, n + 1);
    }
    assert_eq!(status.counter("peer_deaths"), KILLS as u64, "{:?}", status.counters);
    assert_eq!(status.counter("peer_deaths_by_lock"), KILLS as u64, "every death told by the plant's life lock");
    assert_eq!(status.counter("peer_losses"), KILLS as u64, "{:?}", status.counters);
    let deaths = status.faults.iter().filter(|f| f.kind == "peer_loss" && f.detail.contains("process ended")).count();
    assert_eq!(deaths, KILLS, "peer_loss faults naming the death: {:?}", status.faults);
    assert!(!status.faults.iter().any(|f| f.kind == "peer_watch"), "{:?}", status.faults);
}

#[test]
fn controller_killed_ten_times_plant_goes_safe_on_the_death_not_the_window_and_each_new_controller_takes_over() {
    let _rt = rt_lock();
    let tmp = TempDir::new("controller-kill9");
    let prefix = unique_prefix("controller-kill9");
    let cfg = config(&tmp, &prefix, Some(LONG_WINDOW));
    let mut rng = Rng::new("controller kill");
    let p_args = args(&tmp, &cfg, &prefix, "plant", None);
    let mut p_args = p_args;
    p_args.extra = vec!["--max-duration-s".into(), "120".into()];

    let mut plant = spawn_plant("plant-emu", &p_args);
    let monitor_log = tmp.join("monitor.csv");
    let stop_file = tmp.join("monitor.stop");
    let mut mcmd = Command::new(bin("ipc-monitor"));
    mcmd.args(["--service-prefix", &prefix, "--duration-s", "120", "--out"])
        .arg(&monitor_log)
        .arg("--stop-file")
        .arg(&stop_file);
    let mut monitor = Proc::spawn("ipc-monitor", mcmd, tmp.path());
    wait_until("ipc-monitor watching the services", PATIENCE, || monitor.stderr().contains("watching"));
    for i in 1..=KILLS {
        let c_args = args(&tmp, &cfg, &prefix, &format!("c{i}"), Some(60.0));
        let mut c = spawn_controller(&format!("controller-{i}"), &c_args);
        wait_until(&format!("plant served by controller {i} for {SERVED} cycles"), PATIENCE, || {
            served(&c_args.out) >= SERVED
        });
        std::thread::sleep(rng.ms(0, 800)); // the kill's random instant
        assert!(c.is_running(), "controller {i} ended early:\n{}", c.stderr());
        c.kill9();
        // The next controller only once the plant has applied its safe command (what the monitor saw).
        wait_until(&format!("the plant's safe command after kill {i}"), PATIENCE, || {
            safe_runs(&read_monitor_so_far(&monitor_log)) >= i
        });
        assert!(plant.is_running(), "the plant must keep emulating after controller {i}'s death:\n{}", plant.stderr());
    }
    // The last controller runs to its end; its END_OF_RUN stops the plant.
    let last = args(&tmp, &cfg, &prefix, "c-last", Some(1.0));
    let mut c = spawn_controller("controller-last", &last);
    c.expect_exit(Duration::from_secs(20), 0);
    plant.expect_exit(Duration::from_secs(10), 0);
    std::fs::write(&stop_file, b"").unwrap();
    monitor.expect_exit(Duration::from_secs(10), 0);

    // Every transition into SAFE_APPLIED in what crossed the services. L = the newest command seen before it
    // (it answered state L and was applied at tick L+1, the last tick the dead controller served); the state
    // flagged first, S, was published at the tick after the one that applied the safe command: tick S-1.
    let seen = read_monitor(&monitor_log);
    let mut last_cmd: Option<u64> = None;
    let mut prev_safe = false;
    let mut losses = Vec::new();
    for s in &seen {
        if !s.state {
            last_cmd = Some(last_cmd.map_or(s.seq, |l| l.max(s.seq)));
            continue;
        }
        let safe = s.flags & ipc_types::state_flags::SAFE_APPLIED != 0;
        if safe && !prev_safe {
            let l = last_cmd.expect("a safe state before any command");
            losses.push((l, s.seq));
        }
        if safe {
            assert_eq!(s.u, [0.0, 0.0], "state {}: the safe command applied is zero volts", s.seq);
        }
        prev_safe = safe;
    }
    assert_eq!(
        losses.len(),
        KILLS,
        "one safe run per kill expected, found (last command, first safe state) {losses:?}"
    );
    for (n, &(l, first_safe)) in losses.iter().enumerate() {
        let applied_at = first_safe - 1;
        // Never before the last tick the dead controller served (L + 1); how long after is printed, not bounded.
        let after = applied_at.checked_sub(l + 1).unwrap_or_else(|| {
            panic!("kill {}: the plant went safe at tick {applied_at}, before the last one served ({})", n + 1, l + 1)
        });
        eprintln!(
            "controller kill {}: last command answered {l}, safe applied at tick {applied_at}: {after} period(s) after the last served",
            n + 1
        );
    }

    let status = read_status(&p_args.out, "plant");
    // Every loss was a death (one per kill), told by the controller's life lock, never by the silence window.
    assert_eq!(status.counter("peer_deaths"), KILLS as u64, "{:?}", status.counters);
    assert_eq!(status.counter("peer_deaths_by_lock"), KILLS as u64, "every death told by the controller's life lock");
    assert_eq!(status.counter("peer_losses"), KILLS as u64, "{:?}", status.counters);
    let backs = status.faults.iter().filter(|f| f.kind == "peer_back").count();
    assert_eq!(backs, KILLS, "each new controller took over: {:?}", status.faults);
    assert_eq!(status.exit, "completed", "the plant ends on the last controller's END_OF_RUN");
    let rows = read_trace(&last.out);
    let normal = rows.iter().filter(|r| r.flags & (flags::STALE_INPUT | flags::SAFE_COMMAND) == 0).count();
    assert!(normal >= 900, "only {normal} normal cycles of the last controller");
}

#[test]
fn a_stopped_controller_is_silence_to_the_plant_and_no_peer_loss_to_itself() {
    let _rt = rt_lock();
    let tmp = TempDir::new("sigstop");
    let prefix = unique_prefix("sigstop");
    // The default silence windows.
    let cfg = config(&tmp, &prefix, None);
    let defaults = turret_config::Config::default();
    let window = u64::from(defaults.plant.watchdog_periods.max(defaults.controller.watchdog_periods));
    let stop_for = Duration::from_nanos(3 * window * defaults.rt.period_ns);
    let p_args = args(&tmp, &cfg, &prefix, "plant", None);
    let c_args = args(&tmp, &cfg, &prefix, "controller", Some(4.0));

    let mut plant = spawn_plant("plant-emu", &p_args);
    let mut controller = spawn_controller("controller", &c_args);
    wait_until("the plant serving the controller for 500 cycles", PATIENCE, || served(&c_args.out) >= 500);
    assert!(controller.is_running(), "controller ended early:\n{}", controller.stderr());
    controller.signal(Signal::SIGSTOP);
    std::thread::sleep(stop_for); // the stimulus: stopped for three silence windows
    controller.signal(Signal::SIGCONT);
    controller.expect_exit(Duration::from_secs(20), 0);
    plant.expect_exit(Duration::from_secs(10), 0);

    let c = read_status(&c_args.out, "controller");
    assert_eq!(c.counter("peer_losses"), 0, "the controller was the one stopped: {:?} {:?}", c.counters, c.faults);
    assert!(c.counter("overrun_skips") as u128 >= stop_for.as_nanos() / 2 / 1_000_000, "{:?}", c.counters);
    let p = read_status(&p_args.out, "plant");
    assert_eq!(p.counter("peer_losses"), 1, "{:?} {:?}", p.counters, p.faults);
    assert_eq!(p.counter("peer_deaths"), 0, "a stopped controller is alive: {:?}", p.counters);
    let kinds: Vec<&str> = p.faults.iter().filter(|f| f.kind.starts_with("peer_")).map(|f| f.kind.as_str()).collect();
    assert_eq!(kinds, ["peer_loss", "peer_back"], "{:?}", p.faults);
    assert_eq!(p.exit, "completed", "the plant recovered and ended on the controller's END_OF_RUN");
    let rows = read_trace(&c_args.out);
    assert_eq!(rows.len(), 4000);
    assert_eq!(count_flag(&rows, flags::SAFE_COMMAND), 0, "the controller never went safe");
}
