//! The one rule for a live block at a cycle boundary: the controller's cycle, `turret sim`'s sampled loop
//! and `turret replay` all apply a [`LiveParams`] block (a `[[schedule]]` set, a `turret set`) through
//! [`apply_at_boundary`], after that cycle's watchdog period and before its law update, so a change acts
//! identically in a clocked run, lock-step, the simulator and replay.

use crate::SampledController;
use turret_config::{Config, LiveParams, PeerLossPolicy, live_bits};

/// The live values the cycle's shell keeps beside the law: its watchdog's window (the shell owns the
/// watchdog) and what it does once the watchdog fired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShellLive {
    /// `controller.watchdog_periods`: the silence window of the controller's watchdog, periods.
    pub watchdog_periods: u32,
    /// `controller.on_peer_loss`: what the controller does after its watchdog fired.
    pub on_peer_loss: PeerLossPolicy,
}

impl ShellLive {
    /// The start-up values of `config`.
    pub fn of(config: &Config) -> ShellLive {
        ShellLive { watchdog_periods: config.controller.watchdog_periods, on_peer_loss: config.controller.on_peer_loss }
    }
}

/// Applies every key of `block`: the law's ([`SampledController::apply`]: references, gains, cap,
/// saturation, the measurement limits, and `controller.alpha_hat_max` with alpha-hat clamped to a lowered
/// bound at once) and the shell's (`shell`; the caller then sets its watchdog's window from it). Plain stores.
#[inline]
pub fn apply_at_boundary(law: &mut SampledController, shell: &mut ShellLive, block: &LiveParams) {
    law.apply(block);
    if block.has(live_bits::WATCHDOG_PERIODS) {
        shell.watchdog_periods = block.watchdog_periods;
    }
    if block.has(live_bits::ON_PEER_LOSS) {
        shell.on_peer_loss = block.on_peer_loss;
    }
}
