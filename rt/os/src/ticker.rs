//! Absolute-deadline ticker on the shared grid: release k at t_k + phase, slept to with
//! `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` so wake-up errors never accumulate.
//!
//! Overruns: when the next release is already past, the releases that can no longer be served are counted
//! and skipped, and the latest one that has passed runs at once (late, once). Never a burst of catch-up
//! cycles.
//!
//! A failed `clock_nanosleep` (anything but EINTR) is never taken for a wake-up: the ticker falls back to a
//! relative sleep up to the release (so the loop does not turn into a silent busy loop) and the release
//! carries the errno, which the processes count and report as a fault.

use crate::monotonic_now_ns;
use nix::errno::Errno;
use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_nanosleep};

/// One release of the ticker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Release {
    /// Tick index k (release at t_k + phase).
    pub k: u64,
    /// Release instant t_k + phase, ns.
    pub release_ns: u64,
    /// When the thread actually ran, ns.
    pub wake_ns: u64,
    /// Releases skipped just before this one (overrun catch-up).
    pub skipped: u64,
    /// `clock_nanosleep` failed waiting for this release (then a relative sleep stood in for it).
    pub sleep_error: Option<Errno>,
}

impl Release {
    /// How late the thread woke after the release, ns (0 if early).
    pub fn wake_latency_ns(&self) -> u64 {
        self.wake_ns.saturating_sub(self.release_ns)
    }
}

/// The absolute sleep; a field so that tests can make it fail.
type AbsSleep = fn(&TimeSpec) -> Result<(), Errno>;

fn clock_nanosleep_abs(ts: &TimeSpec) -> Result<(), Errno> {
    clock_nanosleep(ClockId::CLOCK_MONOTONIC, ClockNanosleepFlags::TIMER_ABSTIME, ts).map(|_| ())
}

/// The message for a failed absolute sleep, for the fault lists.
pub fn sleep_error_message(e: Errno) -> String {
    format!(
        "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) failed with {e} ({}); slept relative to the release instead",
        e.desc()
    )
}

/// The absolute-deadline ticker on the grid t_k = k T + phase of CLOCK_MONOTONIC (docs/design.md section 4).
#[derive(Debug, Clone)]
pub struct Ticker {
    period_ns: u64,
    phase_ns: u64,
    next_k: u64,
    sleep: AbsSleep,
}

impl Ticker {
    /// A ticker whose first release is the first one strictly after `now_ns`.
    pub fn starting_after(now_ns: u64, period_ns: u64, phase_ns: u64) -> Self {
        assert!(period_ns > 0 && phase_ns < period_ns, "0 <= phase < period");
        let next_k = if now_ns < phase_ns { 0 } else { (now_ns - phase_ns) / period_ns + 1 };
        Self { period_ns, phase_ns, next_k, sleep: clock_nanosleep_abs }
    }

    /// The release instant of tick `k`, ns: k T + phase.
    pub fn release_ns(&self, k: u64) -> u64 {
        k.saturating_mul(self.period_ns).saturating_add(self.phase_ns)
    }

    /// The tick of the next release.
    pub fn next_k(&self) -> u64 {
        self.next_k
    }

    /// Sleeps until the next release (absolute). Returns None when `stop()` turned true while waiting.
    pub fn wait(&mut self, stop: impl Fn() -> bool) -> Option<Release> {
        let now = monotonic_now_ns();
        let mut k = self.next_k;
        let mut skipped = 0;
        if self.release_ns(k) <= now {
            // Late: the latest release that has passed runs now; the ones before it are skipped.
            let latest = (now - self.phase_ns) / self.period_ns;
            if latest > k {
                skipped = latest - k;
                k = latest;
            }
        }
        let release_ns = self.release_ns(k);
        let ts = TimeSpec::new((release_ns / 1_000_000_000) as _, (release_ns % 1_000_000_000) as _);
        let mut sleep_error = None;
        loop {
            if stop() {
                return None;
            }
            match (self.sleep)(&ts) {
                Ok(()) => break,
                Err(Errno::EINTR) => continue,
                Err(e) => {
                    sleep_error = Some(e);
                    // Relative stand-in, so that a broken absolute sleep neither spins nor releases early.
                    let now = monotonic_now_ns();
                    if release_ns > now {
                        std::thread::sleep(std::time::Duration::from_nanos(release_ns - now));
                    }
                    break;
                }
            }
        }
        self.next_k = k + 1;
        Some(Release { k, release_ns, wake_ns: monotonic_now_ns(), skipped, sleep_error })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_release_is_in_the_future_and_on_the_grid() {
        let t = Ticker::starting_after(3_500_000, 1_000_000, 500_000);
        assert_eq!(t.next_k(), 4);
        let t = Ticker::starting_after(3_499_999, 1_000_000, 500_000);
        assert_eq!(t.next_k(), 3);
    }

    #[test]
    fn ticks_advance_one_per_wait_and_overruns_skip_instead_of_bursting() {
        let period = 2_000_000;
        let mut t = Ticker::starting_after(monotonic_now_ns(), period, 0);
        let a = t.wait(|| false).unwrap();
        let b = t.wait(|| false).unwrap();
        assert!(b.k > a.k);
        assert!(b.wake_ns >= b.release_ns);
        assert_eq!(b.release_ns % period, 0);
        // Overrun by ~3 periods: one late release, the missed ones counted, no burst.
        std::thread::sleep(std::time::Duration::from_nanos(3 * period + period / 2));
        let c = t.wait(|| false).unwrap();
        assert!(c.skipped >= 2, "{c:?}");
        assert_eq!(c.k, b.k + 1 + c.skipped);
        let d = t.wait(|| false).unwrap();
        assert_eq!(d.k, c.k + 1 + d.skipped);
        assert!(d.wake_ns >= d.release_ns);
    }

    #[test]
    fn a_failing_absolute_sleep_is_reported_and_does_not_release_early() {
        let period = 2_000_000;
        let mut t = Ticker::starting_after(monotonic_now_ns(), period, 0);
        t.sleep = |_| Err(Errno::EINVAL);
        for _ in 0..3 {
            let r = t.wait(|| false).unwrap();
            assert_eq!(r.sleep_error, Some(Errno::EINVAL));
            assert!(r.wake_ns >= r.release_ns, "released early: {r:?}");
        }
        let msg = sleep_error_message(Errno::EINVAL);
        assert!(msg.contains("clock_nanosleep") && msg.contains("EINVAL"), "{msg}");
    }

    #[test]
    fn a_working_sleep_reports_no_error() {
        let mut t = Ticker::starting_after(monotonic_now_ns(), 1_000_000, 0);
        assert_eq!(t.wait(|| false).unwrap().sleep_error, None);
    }

    #[test]
    fn stop_returns_none() {
        let mut t = Ticker::starting_after(monotonic_now_ns(), 1_000_000, 0);
        assert_eq!(t.wait(|| true), None);
    }
}
