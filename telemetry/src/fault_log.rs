//! A long run's fault list within bounds: the first N and the latest N events are kept, every event is
//! counted per kind, and the number dropped in between is known (a week-long
//! run's status file stays small). Used by both writer
//! threads (non-RT), so it may allocate.

use crate::{Counter, EventKind, FaultEvent, FaultKind};
use std::collections::{BTreeMap, VecDeque};

/// Events kept at each end of a fault list by default.
pub const KEEP_EACH_END: usize = 1000;

/// The kind of the marker event [`FaultLog::into_events`] puts where events were dropped.
pub const DROPPED_KIND: FaultKind = FaultKind::FaultsDropped;

/// A run's fault list, bounded: the first and the latest events, every one counted by kind.
#[derive(Debug, Clone)]
pub struct FaultLog {
    keep: usize,
    first: Vec<FaultEvent>,
    latest: VecDeque<FaultEvent>,
    dropped: u64,
    per_kind: BTreeMap<EventKind, u64>,
}

impl FaultLog {
    /// Keeps the first `keep` and the latest `keep` events (`keep` 0 keeps none, counting only).
    pub fn new(keep: usize) -> Self {
        Self { keep, first: Vec::new(), latest: VecDeque::new(), dropped: 0, per_kind: BTreeMap::new() }
    }

    /// Counts `event` and keeps it if it is among the first or the latest.
    pub fn push(&mut self, event: FaultEvent) {
        *self.per_kind.entry(event.kind.clone()).or_insert(0) += 1;
        if self.first.len() < self.keep {
            self.first.push(event);
            return;
        }
        if self.keep == 0 {
            self.dropped += 1;
            return;
        }
        if self.latest.len() == self.keep {
            self.latest.pop_front();
            self.dropped += 1;
        }
        self.latest.push_back(event);
    }

    /// Events seen (kept and dropped).
    pub fn total(&self) -> u64 {
        self.per_kind.values().sum()
    }

    /// Events neither among the first nor the latest kept.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Events seen per kind, dropped ones included.
    pub fn per_kind(&self) -> &BTreeMap<EventKind, u64> {
        &self.per_kind
    }

    /// Status counters: `faults_dropped` and `faults.<kind>` for every kind seen.
    pub fn counters(&self) -> Vec<(String, u64)> {
        std::iter::once((Counter::FaultsDropped.as_str().to_string(), self.dropped))
            .chain(self.per_kind.iter().map(|(k, v)| (crate::fault_counter(k), *v)))
            .collect()
    }

    /// The kept events in order; where some were dropped, one `faults_dropped` event between the first and the
    /// latest says how many (at the time of the first latest one kept), so a reader sees the gap.
    pub fn into_events(self) -> Vec<FaultEvent> {
        let mut out = self.first;
        if self.dropped > 0 {
            let at = self.latest.front().map_or((0.0, 0), |e| (e.t_s, e.cycle));
            out.push(FaultEvent {
                t_s: at.0,
                cycle: at.1,
                kind: DROPPED_KIND.into(),
                detail: format!(
                    "{} fault event(s) dropped here (the first {} and the latest {} are kept; counters faults.<kind> \
                     count them all)",
                    self.dropped, self.keep, self.keep
                ),
            });
        }
        out.extend(self.latest);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(i: u64, kind: &str) -> FaultEvent {
        FaultEvent { t_s: i as f64, cycle: i, kind: kind.into(), detail: String::new() }
    }

    #[test]
    fn under_the_bound_everything_is_kept_in_order() {
        let mut log = FaultLog::new(3);
        for i in 0..5 {
            log.push(ev(i, "a"));
        }
        assert_eq!(log.dropped(), 0);
        let cycles: Vec<u64> = log.into_events().iter().map(|e| e.cycle).collect();
        assert_eq!(cycles, [0, 1, 2, 3, 4]);
    }

    #[test]
    fn keeps_the_first_and_latest_and_counts_the_gap_and_every_kind() {
        let mut log = FaultLog::new(3);
        for i in 0..20 {
            log.push(ev(i, if i % 2 == 0 { "even" } else { "odd" }));
        }
        assert_eq!(log.total(), 20);
        assert_eq!(log.dropped(), 14);
        assert_eq!(log.per_kind()[&"even".into()], 10);
        assert_eq!(log.per_kind()[&"odd".into()], 10);
        let counters = log.counters();
        assert!(counters.contains(&("faults_dropped".into(), 14)));
        assert!(counters.contains(&("faults.odd".into(), 10)));
        let events = log.into_events();
        let cycles: Vec<u64> = events.iter().filter(|e| e.kind != DROPPED_KIND).map(|e| e.cycle).collect();
        assert_eq!(cycles, [0, 1, 2, 17, 18, 19]);
        assert_eq!(events[3].kind, DROPPED_KIND);
        assert_eq!(events[3].cycle, 17);
        assert!(events[3].detail.starts_with("14 fault event(s) dropped"), "{}", events[3].detail);
    }

    #[test]
    fn keep_zero_only_counts() {
        let mut log = FaultLog::new(0);
        log.push(ev(1, "a"));
        log.push(ev(2, "a"));
        assert_eq!(log.dropped(), 2);
        let events = log.into_events();
        assert_eq!(events.len(), 1);
        assert_eq!(events[0].kind, DROPPED_KIND);
    }
}
