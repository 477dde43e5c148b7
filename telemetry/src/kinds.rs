//! The names a run's records use, each spelled once: the kinds of its faults and events ([`FaultKind`], held as
//! an [`EventKind`]: the `kind` of a status file's `faults`, of `summary.json`'s faults and events, of the
//! MCAP/Zenoh `events`) and the status files' counters ([`Counter`]). Writers (controller, plant-emu, `turret sim`, the bridge) and
//! readers (`turret report`, `turret export`, `turret watch`, the benches' witness) use the enums; their text
//! form ([`FaultKind::as_str`], [`Counter::as_str`]) is the file format's, unchanged.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

/// Defines a fieldless enum with one text per variant: `as_str`, `ALL`, Display and a parse of the text.
macro_rules! named {
    ($(#[$m:meta])* $vis:vis enum $name:ident { $($(#[$vm:meta])* $v:ident = $text:literal,)* }) => {
        $(#[$m])*
        $vis enum $name { $($(#[$vm])* $v,)* }

        impl $name {
            /// Every variant, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$v,)*];

            /// The text form, as the files spell it.
            pub const fn as_str(self) -> &'static str {
                match self { $($name::$v => $text,)* }
            }

            /// The variant of text `s`, None for a text that names none.
            pub fn parse(s: &str) -> Option<$name> {
                match s { $($text => Some($name::$v),)* _ => None }
            }
        }
    };
}

named! {
    /// A kind of fault or event a turret process writes (its text first), the one place each is spelled.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
    pub enum FaultKind {
        /// `peer_loss`: the peer went silent over its watchdog window, or its process ended.
        PeerLoss = "peer_loss",
        /// `peer_back`: the peer answers again after a loss.
        PeerBack = "peer_back",
        /// `nonfinite_command`: a command (the law's, or one received by the plant) was not finite.
        NonfiniteCommand = "nonfinite_command",
        /// `rejected_state`: a state refused by the controller's checks.
        RejectedState = "rejected_state",
        /// `alpha_clamp`: alpha-hat reached its bound.
        AlphaClamp = "alpha_clamp",
        /// `overrun`: releases skipped after an overrun.
        Overrun = "overrun",
        /// `receive_error`: receiving from the peer's service failed.
        ReceiveError = "receive_error",
        /// `clock_fault`: a clock read or sleep failed.
        ClockFault = "clock_fault",
        /// `plant_diverged`: the controller saw the plant's last finite state flagged DIVERGED.
        PlantDiverged = "plant_diverged",
        /// `divergence`: the plant's integration (or `turret sim`'s run) diverged.
        Divergence = "divergence",
        /// `divergence_unanswered`: no END_OF_RUN came for the plant's DIVERGED state.
        DivergenceUnanswered = "divergence_unanswered",
        /// `change`: a parameter change took effect (an event, not a fault).
        Change = "change",
        /// `change_refused`: a live change was refused (an event).
        ChangeRefused = "change_refused",
        /// `write_error`: an output failed and was given up; the run went on.
        WriteError = "write_error",
        /// `signal`: stopped by SIGINT/SIGTERM.
        Signal = "signal",
        /// `rt_alloc`: RT allocations the locked pool could not serve.
        RtAlloc = "rt_alloc",
        /// `rt_setting`: an RT setting that could not be had.
        RtSetting = "rt_setting",
        /// `life_lock`: the life segment could not be used.
        LifeLock = "life_lock",
        /// `peer_watch`: the peer-death watcher failed.
        PeerWatch = "peer_watch",
        /// `faults_dropped`: the marker where a long fault list dropped events.
        FaultsDropped = "faults_dropped",
        /// `deadline_miss`: a cycle's command after its deadline (the bridge's event from the trace flags).
        DeadlineMiss = "deadline_miss",
        /// `stale_input`: a cycle without a fresh state (an event from the trace flags).
        StaleInput = "stale_input",
        /// `safe_command`: the onset of the safe command (the bridge's event from the trace flags).
        SafeCommand = "safe_command",
        /// `live_change`: a live change asked through the bridge.
        LiveChange = "live_change",
        /// `applied`: a live change asked through the bridge was applied.
        Applied = "applied",
        /// `refused`: a live change asked through the bridge was refused.
        Refused = "refused",
    }
}

/// The `kind` of a recorded fault or event: a [`FaultKind`] turret's processes write, or (read from a foreign
/// driver's status, docs/drivers.md) any other text, kept as it is. Its text form is the `kind` of every file and
/// message; it compares equal to its [`FaultKind`] and to its text.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum EventKind {
    /// A kind turret's own processes write.
    Known(FaultKind),
    /// A kind no turret process writes (a foreign driver's), its text kept.
    Other(String),
}

impl EventKind {
    /// The text form, as the files spell it.
    pub fn as_str(&self) -> &str {
        match self {
            EventKind::Known(k) => k.as_str(),
            EventKind::Other(s) => s,
        }
    }

    /// The kind turret's processes write, None for a foreign one.
    pub fn known(&self) -> Option<FaultKind> {
        match self {
            EventKind::Known(k) => Some(*k),
            EventKind::Other(_) => None,
        }
    }
}

/// An event kind reads as its text (`f.kind.starts_with("peer_")`), as a `String` kind did.
impl std::ops::Deref for EventKind {
    type Target = str;
    fn deref(&self) -> &str {
        self.as_str()
    }
}

impl From<FaultKind> for EventKind {
    fn from(k: FaultKind) -> Self {
        EventKind::Known(k)
    }
}

impl From<&str> for EventKind {
    /// The kind of text `s`: a [`FaultKind`] if it names one, else [`EventKind::Other`].
    fn from(s: &str) -> Self {
        FaultKind::parse(s).map_or_else(|| EventKind::Other(s.to_string()), EventKind::Known)
    }
}

impl From<String> for EventKind {
    fn from(s: String) -> Self {
        FaultKind::parse(&s).map_or(EventKind::Other(s), EventKind::Known)
    }
}

impl std::str::FromStr for EventKind {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(EventKind::from(s))
    }
}

impl fmt::Display for EventKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.as_str())
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.as_str())
    }
}

impl PartialEq<FaultKind> for EventKind {
    fn eq(&self, other: &FaultKind) -> bool {
        *self == EventKind::Known(*other)
    }
}

impl PartialEq<str> for EventKind {
    fn eq(&self, other: &str) -> bool {
        self.as_str() == other
    }
}

impl PartialEq<&str> for EventKind {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

impl Serialize for EventKind {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for EventKind {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d).map(EventKind::from)
    }
}

named! {
    /// A counter of a status file (`counters`), in its text form (in parentheses). The map stays keyed by text:
    /// a foreign driver may add its own, and the fault list adds one per kind ([`fault_counter`]).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
    pub enum Counter {
        /// `deadline_misses`: cycles whose command came after its deadline.
        DeadlineMisses = "deadline_misses",
        /// `stale_inputs`: controller cycles without a fresh state.
        StaleInputs = "stale_inputs",
        /// `lost_records`: records the writer never wrote (ring full, or a failed trace).
        LostRecords = "lost_records",
        /// `lost_ring_full`: records lost to a full ring.
        LostRingFull = "lost_ring_full",
        /// `lost_write_failed`: trace rows lost to a failed trace.csv.
        LostWriteFailed = "lost_write_failed",
        /// `rejected_states`: states the controller refused.
        RejectedStates = "rejected_states",
        /// `rejected_commands`: commands the plant refused (not finite).
        RejectedCommands = "rejected_commands",
        /// `safe_commands`: cycles (ticks) with the safe command.
        SafeCommands = "safe_commands",
        /// `alpha_clamps`: cycles with alpha-hat at its bound.
        AlphaClamps = "alpha_clamps",
        /// `overrun_skips`: releases skipped after overruns.
        OverrunSkips = "overrun_skips",
        /// `peer_losses`: losses of the peer.
        PeerLosses = "peer_losses",
        /// `peer_deaths`: losses that were the peer's process ending.
        PeerDeaths = "peer_deaths",
        /// `peer_deaths_by_lock`: deaths told by the peer's life lock.
        PeerDeathsByLock = "peer_deaths_by_lock",
        /// `longest_silence_periods`: the longest run of periods without the peer.
        LongestSilencePeriods = "longest_silence_periods",
        /// `publish_failures`: samples that could not be published.
        PublishFailures = "publish_failures",
        /// `receive_errors`: failed receives from the peer's service.
        ReceiveErrors = "receive_errors",
        /// `clock_faults`: failed sleeps (and drawn clock faults).
        ClockFaults = "clock_faults",
        /// `plant_divergences`: the controller's count of the plant's divergence (0 or 1).
        PlantDivergences = "plant_divergences",
        /// `divergences`: the plant's own divergence (0 or 1).
        Divergences = "divergences",
        /// `live_changes_applied`: `turret set` changes applied.
        LiveChangesApplied = "live_changes_applied",
        /// `live_changes_refused`: `turret set` changes refused.
        LiveChangesRefused = "live_changes_refused",
        /// `live_receive_errors`: failed receives on the live-change service.
        LiveReceiveErrors = "live_receive_errors",
        /// `clock_read_errors`: failed CLOCK_MONOTONIC reads.
        ClockReadErrors = "clock_read_errors",
        /// `rt_pool_bytes`: the locked pool's size.
        RtPoolBytes = "rt_pool_bytes",
        /// `rt_pool_peak_bytes`: the pool's peak use.
        RtPoolPeakBytes = "rt_pool_peak_bytes",
        /// `rt_pool_allocs`: allocations the pool served.
        RtPoolAllocs = "rt_pool_allocs",
        /// `rt_system_allocs`: RT allocations that fell back to the system allocator.
        RtSystemAllocs = "rt_system_allocs",
        /// `rt_system_frees`: system-allocator frees on RT threads.
        RtSystemFrees = "rt_system_frees",
        /// `faults_dropped`: fault events the bounded list dropped.
        FaultsDropped = "faults_dropped",
    }
}

impl fmt::Display for Counter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.as_str())
    }
}

impl Serialize for Counter {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl AsRef<str> for Counter {
    fn as_ref(&self) -> &str {
        self.as_str()
    }
}

/// The prefix of the per-kind fault counters, `faults.<kind>`.
pub const FAULT_COUNTER_PREFIX: &str = "faults.";

/// The status counter of the fault events of `kind`, `faults.<kind>`.
pub fn fault_counter(kind: &EventKind) -> String {
    format!("{FAULT_COUNTER_PREFIX}{kind}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_reads_back_from_its_text_and_none_is_spelled_twice() {
        let mut seen = std::collections::BTreeSet::new();
        for &k in FaultKind::ALL {
            assert_eq!(FaultKind::parse(k.as_str()), Some(k));
            assert_eq!(EventKind::from(k.as_str()), k);
            assert!(seen.insert(k.as_str()), "{k} twice");
        }
        let mut seen = std::collections::BTreeSet::new();
        for &c in Counter::ALL {
            assert_eq!(Counter::parse(c.as_str()), Some(c));
            assert!(seen.insert(c.as_str()), "{c} twice");
        }
    }

    #[test]
    fn a_kind_is_its_text_in_json_and_a_foreign_one_is_kept() {
        assert_eq!(serde_json::to_string(&EventKind::from(FaultKind::PeerLoss)).unwrap(), "\"peer_loss\"");
        let k: EventKind = serde_json::from_str("\"driver_hiccup\"").unwrap();
        assert_eq!(k, EventKind::Other("driver_hiccup".into()));
        assert_eq!(serde_json::to_string(&k).unwrap(), "\"driver_hiccup\"");
        assert_eq!(serde_json::from_str::<EventKind>("\"signal\"").unwrap(), FaultKind::Signal);
        assert!(EventKind::from(FaultKind::Change) == "change");
        assert_eq!(fault_counter(&FaultKind::Overrun.into()), "faults.overrun");
    }
}
