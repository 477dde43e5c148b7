//! The peer watchdog of both RT loops, as a pure state machine (no clock, no I/O): death and silence told
//! apart.
//!
//! - **Death** (the peer's process ended: kill -9, crash, exit) comes from [`crate::peer`]'s watcher, which
//!   blocks on a pidfd of the peer; the loop hands its flag in every period and the loss is immediate.
//! - **Silence** (the peer alive but not publishing) is counted only over periods that are evidence against the
//!   peer: periods in which the owner itself ran on time, and whose previous period was on time too. A period
//!   whose release the owner skipped or woke late for says nothing about the peer: after a stall of the owner
//!   (or of the whole VM) the peer's answer is late because the owner's own output was.

/// Whether one of the owner's periods ran on time: its release was not skipped and it woke within half a
/// period of the release (then its output of the period reached the peer when the peer looked for it).
#[inline]
pub fn on_time(skipped: u64, wake_latency_ns: u64, period_ns: u64) -> bool {
    skipped == 0 && wake_latency_ns < period_ns / 2
}

/// Why the peer was declared lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    /// Its process ended (seen by the death watcher).
    Death,
    /// No fresh input over `window` periods of evidence.
    Silence,
}

/// What a period changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    /// Nothing changed.
    None,
    /// The peer was declared lost this period.
    Lost(Cause),
    /// Fresh input again after a loss.
    Back,
}

/// The peer watchdog of one RT loop: silence over the owner's evidence periods, death at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Watchdog {
    window: u32,
    /// Periods of evidence without fresh input, since the last fresh one.
    silent: u32,
    /// The longest such run seen (for the status: how close a clean run came to the window).
    longest_silence: u32,
    prev_on_time: bool,
    lost: Option<Cause>,
}

impl Watchdog {
    /// A watchdog declaring silence after `window_periods` periods of evidence (at least 1).
    pub fn new(window_periods: u32) -> Self {
        Self { window: window_periods.max(1), silent: 0, longest_silence: 0, prev_on_time: true, lost: None }
    }

    /// A live change of the silence window.
    pub fn set_window(&mut self, window_periods: u32) {
        self.window = window_periods.max(1);
    }

    /// One period of the owner. `fresh`: a fresh input from the peer arrived; `on_time`: the owner ran this
    /// period on time ([`on_time`]; always true in a loop without a clock); `peer_dead`: the death watcher says
    /// the peer's process is gone (and no successor was acquired yet).
    ///
    /// While the peer is dead, fresh input does not count: it is the dead process's last samples, or a
    /// successor's that the watcher has not acquired yet.
    #[inline]
    pub fn period(&mut self, fresh: bool, on_time: bool, peer_dead: bool) -> Transition {
        let evidence = on_time && self.prev_on_time;
        self.prev_on_time = on_time;
        if peer_dead {
            self.silent = 0;
            return match self.lost {
                Some(_) => Transition::None,
                None => {
                    self.lost = Some(Cause::Death);
                    Transition::Lost(Cause::Death)
                }
            };
        }
        if fresh {
            self.silent = 0;
            return match self.lost.take() {
                Some(_) => Transition::Back,
                None => Transition::None,
            };
        }
        if evidence {
            self.silent = self.silent.saturating_add(1);
            if self.lost.is_none() {
                self.longest_silence = self.longest_silence.max(self.silent);
            }
        }
        if self.lost.is_none() && self.silent >= self.window {
            self.lost = Some(Cause::Silence);
            return Transition::Lost(Cause::Silence);
        }
        Transition::None
    }

    /// Whether the peer is lost now (the safe state holds).
    pub fn is_lost(&self) -> bool {
        self.lost.is_some()
    }

    /// Why the peer is lost now, None while it is not.
    pub fn cause(&self) -> Option<Cause> {
        self.lost
    }

    /// The longest run of evidence periods without fresh input while the peer was not lost, periods.
    pub fn longest_silence(&self) -> u32 {
        self.longest_silence
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn silence_over_on_time_periods_trips_at_the_window_and_fresh_input_brings_the_peer_back() {
        let mut w = Watchdog::new(3);
        assert_eq!(w.period(true, true, false), Transition::None);
        assert_eq!(w.period(false, true, false), Transition::None);
        assert_eq!(w.period(false, true, false), Transition::None);
        assert_eq!(w.period(false, true, false), Transition::Lost(Cause::Silence));
        assert!(w.is_lost());
        assert_eq!(w.period(false, true, false), Transition::None, "lost once, not again every period");
        assert!(w.is_lost());
        assert_eq!(w.period(true, true, false), Transition::Back);
        assert!(!w.is_lost());
        assert_eq!(w.longest_silence(), 3);
    }

    #[test]
    fn periods_the_owner_skipped_or_ran_late_are_no_evidence() {
        let mut w = Watchdog::new(3);
        // 100 late periods without input: nothing, since the owner was the one that stalled.
        for _ in 0..100 {
            assert_eq!(w.period(false, false, false), Transition::None);
        }
        // The first on-time period after a late one is no evidence either (its view of the peer depended on the
        // owner's late output).
        assert_eq!(w.period(false, true, false), Transition::None);
        assert_eq!(w.longest_silence(), 0);
        assert_eq!(w.period(false, true, false), Transition::None);
        assert_eq!(w.period(false, true, false), Transition::None);
        // Late periods interleaved keep the count where it was.
        assert_eq!(w.period(false, false, false), Transition::None);
        assert_eq!(w.period(false, true, false), Transition::None);
        assert_eq!(w.period(false, true, false), Transition::Lost(Cause::Silence));
    }

    #[test]
    fn fresh_input_resets_the_count() {
        let mut w = Watchdog::new(3);
        for _ in 0..10 {
            assert_eq!(w.period(false, true, false), Transition::None);
            assert_eq!(w.period(false, true, false), Transition::None);
            assert_eq!(w.period(true, true, false), Transition::None);
        }
        assert_eq!(w.longest_silence(), 2);
    }

    #[test]
    fn death_is_immediate_whatever_the_window_and_input_from_a_dead_peer_does_not_count() {
        let mut w = Watchdog::new(1000);
        assert_eq!(w.period(true, true, false), Transition::None);
        assert_eq!(w.period(true, true, true), Transition::Lost(Cause::Death));
        assert_eq!(w.cause(), Some(Cause::Death));
        assert_eq!(w.period(true, false, true), Transition::None);
        assert!(w.is_lost());
        // A successor acquired (no longer dead): its input brings the peer back.
        assert_eq!(w.period(true, true, false), Transition::Back);
        assert_eq!(w.cause(), None);
    }

    #[test]
    fn a_silent_peer_that_then_dies_stays_lost_once() {
        let mut w = Watchdog::new(2);
        w.period(false, true, false);
        assert_eq!(w.period(false, true, false), Transition::Lost(Cause::Silence));
        assert_eq!(w.period(false, true, true), Transition::None);
        assert!(w.is_lost());
    }

    #[test]
    fn window_changes_live_and_is_at_least_one() {
        let mut w = Watchdog::new(0);
        assert_eq!(w.period(false, true, false), Transition::Lost(Cause::Silence));
        let mut w = Watchdog::new(10);
        w.period(false, true, false);
        w.period(false, true, false);
        w.set_window(3);
        assert_eq!(w.period(false, true, false), Transition::Lost(Cause::Silence));
    }

    /// A live window of 0 is one period, like a configured one: periods that are no evidence never trip it
    /// (a window of 0 would trip on any period, the owner's own stall included).
    #[test]
    fn a_live_window_of_zero_is_one_period_of_evidence() {
        let mut w = Watchdog::new(5);
        w.set_window(0);
        assert_eq!(w.period(false, false, false), Transition::None, "a late period is no evidence");
        assert_eq!(w.period(false, true, false), Transition::None, "nor the first on-time one after it");
        assert_eq!(w.period(false, true, false), Transition::Lost(Cause::Silence));
        assert_eq!(w.longest_silence(), 1);
    }

    #[test]
    fn on_time_means_no_skip_and_woken_within_half_a_period() {
        assert!(on_time(0, 0, 1_000_000));
        assert!(on_time(0, 499_999, 1_000_000));
        assert!(!on_time(0, 500_000, 1_000_000));
        assert!(!on_time(1, 0, 1_000_000));
    }
}
