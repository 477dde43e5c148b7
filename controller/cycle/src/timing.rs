//! Where a controller's cycle sits on the plant's grid t_k = k T (docs/design.md section 4), for every shell
//! that plays the controller on a clock (the controller, `turret driver-check`): the ticker's phase, and the
//! cycle's [`Clocked`] (its state's tick t_k and its command's deadline) from a release. Pure: a release in, a
//! clock out.

use crate::decide::Clocked;
use turret_config::{CommandTiming, RtConfig};
use turret_os::ticker::{Release, Ticker};

/// Where the controller's cycle sits on the plant's grid (docs/design.md section 4): next-period timing wakes at
/// t_k + `rt.phase_ns` and polls once, its command due at t_(k+1); same-period timing wakes
/// `rt.same_period_lead_ns` before t_k, answers state k on arrival, its command due at t_k +
/// `rt.same_period_deadline_frac` T.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleTiming {
    pub same_period: bool,
    /// The ticker's phase on the grid: release j at j T + phase.
    phase_ns: u64,
    period_ns: u64,
    /// t_k - release, ns (wrapping: the same-period release is before t_k).
    t_k_offset_ns: u64,
    /// deadline - t_k, ns.
    deadline_after_ns: u64,
}

impl CycleTiming {
    pub fn of(rt: &RtConfig) -> Self {
        let period_ns = rt.period_ns;
        match rt.timing {
            CommandTiming::NextPeriod => Self {
                same_period: false,
                phase_ns: rt.phase_ns,
                period_ns,
                t_k_offset_ns: rt.phase_ns.wrapping_neg(),
                deadline_after_ns: period_ns,
            },
            CommandTiming::SamePeriod => Self {
                same_period: true,
                // Validated: 0 < lead < T.
                phase_ns: period_ns - rt.same_period_lead_ns,
                period_ns,
                t_k_offset_ns: rt.same_period_lead_ns,
                deadline_after_ns: rt.command_deadline_after_ns(),
            },
        }
    }

    /// The ticker of these cycles, its first release the first one after `now_ns`.
    pub fn ticker(&self, now_ns: u64) -> Ticker {
        Ticker::starting_after(now_ns, self.period_ns, self.phase_ns)
    }

    /// The cycle's clock for release `rel`.
    #[inline]
    pub fn clock(&self, rel: &Release) -> Clocked {
        let t_k_ns = rel.release_ns.wrapping_add(self.t_k_offset_ns);
        Clocked {
            t_k_ns,
            period_ns: self.period_ns,
            deadline_ns: t_k_ns + self.deadline_after_ns,
            release_ns: rel.release_ns,
            wake_ns: rel.wake_ns,
            skipped: rel.skipped,
            sleep_error: rel.sleep_error,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn release(release_ns: u64) -> Release {
        Release { k: 0, release_ns, wake_ns: release_ns + 7, skipped: 0, sleep_error: None }
    }

    #[test]
    fn next_period_answers_the_state_of_its_half_period_and_is_due_at_the_next_tick() {
        let rt = RtConfig::default();
        let t = CycleTiming::of(&rt);
        assert_eq!((t.same_period, t.phase_ns), (false, 500_000));
        let c = t.clock(&release(7_500_000));
        assert_eq!((c.t_k_ns, c.deadline_ns, c.grid_tick()), (7_000_000, 8_000_000, 7));
        assert_eq!((c.release_ns, c.wake_ns), (7_500_000, 7_500_007));
    }

    #[test]
    fn same_period_wakes_before_its_tick_and_is_due_at_the_deadline_fraction() {
        let rt = RtConfig { timing: CommandTiming::SamePeriod, ..RtConfig::default() };
        let t = CycleTiming::of(&rt);
        assert_eq!((t.same_period, t.phase_ns), (true, 900_000));
        let c = t.clock(&release(6_900_000));
        assert_eq!((c.t_k_ns, c.deadline_ns, c.grid_tick()), (7_000_000, 7_500_000, 7));
    }
}
