//! The plant's latch, the one rule of what a plant applies: a command that arrived in time is held from the
//! next period on; without one the plant holds what it applies, and once its watchdog has fired
//! (`plant.watchdog_periods` periods without a command) it applies `plant.safe_command`. plant-emu (clocked and
//! lock-step) and `turret sim` both latch through [`Latch`], so they cannot disagree on it.

use turret_config::SafeCommand;
use turret_os::watchdog::{Transition, Watchdog};

/// The voltages a plant holds and the watchdog over the commands that reach it.
#[derive(Debug, Clone)]
pub struct Latch {
    held_v: [f64; 2],
    watchdog: Watchdog,
    safe: SafeCommand,
}

impl Latch {
    /// 0 V held before the first command; the watchdog's window `watchdog_periods`, then `safe`.
    pub fn new(watchdog_periods: u32, safe: SafeCommand) -> Self {
        Self { held_v: [0.0; 2], watchdog: Watchdog::new(watchdog_periods), safe }
    }

    /// What the plant applies now.
    #[inline]
    pub fn held_v(&self) -> [f64; 2] {
        self.held_v
    }

    /// One period of the latch: `command` (finite, answering the plant's state in time) is held from now on;
    /// none is one more period of silence, `on_time` and `dead` as for [`Watchdog::period`]. While the
    /// watchdog is lost the safe command is applied. Returns the watchdog's transition.
    #[inline]
    pub fn period(&mut self, command: Option<[f64; 2]>, on_time: bool, dead: bool) -> Transition {
        if let Some(u) = command {
            self.held_v = u;
        }
        let t = self.watchdog.period(command.is_some(), on_time, dead);
        if self.watchdog.is_lost() && self.safe == SafeCommand::Zero {
            self.held_v = [0.0; 2];
        }
        t
    }

    /// The safe stop (the plant diverged): `plant.safe_command` from now on, whatever the watchdog says.
    #[inline]
    pub fn apply_safe(&mut self) {
        if self.safe == SafeCommand::Zero {
            self.held_v = [0.0; 2];
        }
    }

    /// Whether the watchdog has fired (and no command came since).
    #[inline]
    pub fn is_lost(&self) -> bool {
        self.watchdog.is_lost()
    }

    /// The longest silence seen while not lost, periods.
    pub fn longest_silence(&self) -> u32 {
        self.watchdog.longest_silence()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latch_holds_then_applies_its_safe_command_from_the_window_th_silent_period() {
        let mut l = Latch::new(3, SafeCommand::Zero);
        assert_eq!(l.held_v(), [0.0; 2], "0 V before the first command");
        l.period(Some([1.0, 2.0]), true, false);
        assert_eq!(l.held_v(), [1.0, 2.0]);
        l.period(None, true, false);
        l.period(None, true, false);
        assert_eq!(l.held_v(), [1.0, 2.0], "two silent periods: still held");
        assert!(matches!(l.period(None, true, false), Transition::Lost(_)));
        assert_eq!(l.held_v(), [0.0; 2], "the third silent period trips the window");
        assert_eq!(l.period(Some([3.0, 4.0]), true, false), Transition::Back);
        assert_eq!(l.held_v(), [3.0, 4.0]);
        l.period(None, true, false);
        assert_eq!(l.held_v(), [3.0, 4.0], "a command restarts the count");
    }

    #[test]
    fn a_hold_latch_keeps_the_last_command_after_its_window_and_a_death_is_lost_at_once() {
        let mut l = Latch::new(2, SafeCommand::Hold);
        l.period(Some([5.0, 6.0]), true, false);
        for _ in 0..4 {
            l.period(None, true, false);
        }
        assert!(l.is_lost());
        assert_eq!(l.held_v(), [5.0, 6.0]);
        let mut z = Latch::new(100, SafeCommand::Zero);
        z.period(Some([5.0, 6.0]), true, false);
        assert!(matches!(z.period(None, true, true), Transition::Lost(_)));
        assert_eq!(z.held_v(), [0.0; 2]);
    }

    #[test]
    fn late_periods_do_not_count_as_silence() {
        let mut l = Latch::new(2, SafeCommand::Zero);
        l.period(Some([1.0, 1.0]), true, false);
        for _ in 0..10 {
            l.period(None, false, false);
        }
        assert!(!l.is_lost(), "the plant's own late periods are no evidence of the controller's silence");
        assert_eq!(l.held_v(), [1.0, 1.0]);
    }
}
