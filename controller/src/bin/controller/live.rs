//! Live changes (`turret set`): a non-RT thread serves `<prefix>/live`, checks each change set against the
//! configuration as it stands with the file's own validation, hands the prepared block to the RT thread
//! through a fixed wait-free ring, and answers with the cycle at which the RT thread applied it.
//!
//! The RT side ([`LiveLink`]) is two rtrb rings and an atomic: at a cycle boundary the cycle pops at most one
//! block (all keys of one `turret set` are one block, so they take effect in the same cycle), applies it by
//! plain stores and pushes the acknowledgement. Nothing on the RT thread allocates, locks or blocks for it.

use crate::authz::{Policy, Requester, authorize};
use ipc_types::live::{LiveAnswer, LiveRequest, LiveStatus, live_service_name, open_live_service};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::thread::JoinHandle;
use std::time::Duration;
use turret_config::live::{Change, change_set_line, changes_to_text, prepare, scheduled_change_sets};
use turret_config::{Config, LiveParams};
use turret_rt::ring::{Consumer, Producer, RingBuffer};
use turret_telemetry::inputs::{RequestOutcome, RequestRecord};

/// Change sets waiting for the RT thread at most (each `turret set` waits for its answer, so a few).
pub const LIVE_RING: usize = 8;

/// A change set prepared off the RT thread.
#[derive(Debug, Clone, Copy)]
pub struct LiveBlock {
    pub change_id: u32,
    pub block: LiveParams,
}

/// The RT thread's acknowledgement: the change set took effect at the start of `cycle`.
#[derive(Debug, Clone, Copy)]
pub struct LiveAck {
    pub change_id: u32,
    pub cycle: u64,
    /// Model time of the state that cycle answered, s.
    pub t_s: f64,
}

/// The RT thread's ends of the live channel.
#[derive(Debug)]
pub struct LiveLink {
    pub blocks: Consumer<LiveBlock>,
    pub acks: Producer<LiveAck>,
    /// The cycle about to run, stored by the RT thread each cycle (the live thread's view of the schedule).
    pub cycle_now: Arc<AtomicU64>,
}

impl LiveLink {
    /// At a cycle boundary: the next change set handed over, if any. Wait-free.
    #[inline]
    pub fn take(&mut self) -> Option<LiveBlock> {
        self.blocks.pop().ok()
    }

    /// At the end of every cycle: tells the live thread which cycle ran (its view of the schedule) and
    /// acknowledges the change set `change_id` (0: none) this cycle ran with first; `t_s` is the model time
    /// of the state it answered. Wait-free.
    #[inline]
    pub fn end_cycle(&mut self, cycle: u64, change_id: u32, t_s: f64) {
        self.cycle_now.store(cycle, Ordering::Relaxed);
        if change_id != 0 {
            // The ack ring is as deep as the block ring and drained by the one waiting client: never full.
            let _ = self.acks.push(LiveAck { change_id, cycle, t_s });
        }
    }
}

/// A live change set's record: its id, its text with every value resolved (what inputs.bin keeps, so replay
/// applies the same block whatever it is applied to), its one-line form for the event list, and who asked
/// for it (the writer fills in the cycle of its inputs.bin request record).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveText {
    pub change_id: u32,
    pub text: String,
    pub line: String,
    pub requester: String,
    pub request: RequestRecord,
}

/// A refused request: its inputs.bin record (the cycle the controller had reached) and its event's detail.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refusal {
    pub request: RequestRecord,
    pub detail: String,
}

/// What the live thread hands the writer thread: the sets by id (added before the block is handed over, so
/// the writer always finds the text of an id that a cycle record names) and the refusals not yet written.
#[derive(Debug, Default)]
pub struct LiveLog {
    pub sets: Vec<LiveText>,
    pub refusals: Vec<Refusal>,
}

/// The live log, shared with the writer thread (which the RT thread never waits on).
pub type LiveTexts = Arc<Mutex<LiveLog>>;

/// The server thread; [`LiveServer::stop`] ends it (after the RT loop, so a pending set is answered as not
/// applied).
#[derive(Debug)]
pub struct LiveServer {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<LiveCounters>>,
}

/// What the live thread saw, for the status.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiveCounters {
    pub applied: u64,
    pub refused: u64,
    pub receive_errors: u64,
}

impl LiveServer {
    pub fn stop(mut self) -> LiveCounters {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().and_then(|h| h.join().ok()).unwrap_or_default()
    }
}

/// The live thread, spawned but not serving yet: [`Pending::start`] opens the service.
#[derive(Debug)]
pub struct Pending {
    go: mpsc::Sender<()>,
    ready: mpsc::Receiver<Result<(), String>>,
    server: LiveServer,
    link: LiveLink,
}

impl Pending {
    /// Lets the thread create its node and serve `<prefix>/live`; returns once it does, or the error that
    /// kept it from it. Dropping a `Pending` instead ends the thread without touching shared memory.
    pub fn start(self) -> Result<(LiveServer, LiveLink), String> {
        let _ = self.go.send(());
        match self.ready.recv() {
            Ok(Ok(())) => Ok((self.server, self.link)),
            Ok(Err(e)) => {
                let _ = self.server.stop();
                Err(e)
            }
            Err(_) => Err("the live-change thread ended while starting".into()),
        }
    }
}

/// Spawns the live thread. Spawn it before the RT set-up, so it keeps SCHED_OTHER and every CPU; it
/// touches shared memory only once [`Pending::start`] is called (after `--require-rt` had its say).
pub fn spawn(config: &Config, texts: LiveTexts, policy: Policy) -> Result<Pending, String> {
    let (block_tx, block_rx) = RingBuffer::<LiveBlock>::new(LIVE_RING);
    let (ack_tx, ack_rx) = RingBuffer::<LiveAck>::new(LIVE_RING);
    let cycle_now = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
    let (go_tx, go_rx) = mpsc::channel::<()>();
    let mut state = State {
        base: config.clone(),
        schedule: scheduled_change_sets(config),
        applied: Vec::new(),
        next_id: 1,
        blocks: block_tx,
        acks: ack_rx,
        cycle_now: cycle_now.clone(),
        texts,
        policy,
    };
    let name = live_service_name(&config.rt.service_prefix);
    let root = config.rt.ipc_root_dir.clone();
    let stop_flag = stop.clone();
    let handle = std::thread::Builder::new()
        .name("controller-live".into())
        .spawn(move || {
            let mut counters = LiveCounters::default();
            if go_rx.recv().is_err() {
                return counters;
            }
            let opened = ipc_types::create_node_in("controller-live", &root)
                .and_then(|node| open_live_service(&node, &name, true).map(|s| (node, s)))
                .map_err(|e| e.to_string())
                .and_then(|(node, service)| {
                    service.server_builder().create().map(|s| (node, service, s)).map_err(|e| {
                        format!("cannot serve `{name}`: {e:?} (another controller with this service prefix?)")
                    })
                });
            let (_node, _service, server) = match opened {
                Ok(x) => {
                    let _ = ready_tx.send(Ok(()));
                    x
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return counters;
                }
            };
            while !stop_flag.load(Ordering::Relaxed) {
                match server.receive() {
                    Ok(Some(request)) => {
                        let answer = state.handle(&request, &stop_flag);
                        match answer.status() {
                            Some(LiveStatus::Applied) => counters.applied += 1,
                            _ => counters.refused += 1,
                        }
                        // A client that gave up is gone; nothing to do about a failed answer.
                        let _ = request.send_copy(answer);
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                    Err(_) => {
                        counters.receive_errors += 1;
                        std::thread::sleep(Duration::from_millis(5));
                    }
                }
            }
            counters
        })
        .map_err(|e| format!("cannot start the live-change thread: {e}"))?;
    let link = LiveLink { blocks: block_rx, acks: ack_tx, cycle_now };
    Ok(Pending { go: go_tx, ready: ready_rx, server: LiveServer { stop, handle: Some(handle) }, link })
}

struct State {
    base: Config,
    schedule: Vec<(u64, Vec<Change>)>,
    /// Live change sets applied so far: (cycle, resolved changes).
    applied: Vec<(u64, Vec<Change>)>,
    next_id: u32,
    blocks: Producer<LiveBlock>,
    acks: Consumer<LiveAck>,
    cycle_now: Arc<AtomicU64>,
    texts: LiveTexts,
    policy: Policy,
}

impl State {
    /// The configuration as the RT thread runs it now: the file, the scheduled sets already due and the
    /// live sets applied, in cycle order (a schedule's set before a live one of the same cycle, as the cycle
    /// applies them). Only a leaf of a reference depends on it (`scenario.reference1.value_rad` is resolved
    /// against the reference that runs); no rule relates two live keys.
    fn view(&self) -> Config {
        let now = self.cycle_now.load(Ordering::Relaxed);
        let mut sets: Vec<(u64, u8, &Vec<Change>)> = self
            .schedule
            .iter()
            .filter(|(k, _)| *k <= now)
            .map(|(k, s)| (*k, 0, s))
            .chain(self.applied.iter().map(|(k, s)| (*k, 1, s)))
            .collect();
        sets.sort_by_key(|(k, order, _)| (*k, *order));
        let mut c = self.base.clone();
        for (_, _, set) in sets {
            // Each was valid when applied; one that no longer applies on this view leaves it as it was.
            if let Ok(next) = c.with_changes(set) {
                c = next;
            }
        }
        c
    }

    /// Refuses `who`'s request for `why`, recording it for the writer (inputs.bin and the run's events).
    fn refuse(&self, who: &Requester, why: &str) -> LiveAnswer {
        let cycle = self.cycle_now.load(Ordering::Relaxed);
        let refusal = Refusal {
            request: who.record(RequestOutcome::Refused, cycle, 0, why),
            detail: format!("live (turret set) refused, requested by {}: {why}", who.describe()),
        };
        if let Ok(mut log) = self.texts.lock() {
            log.refusals.push(refusal);
        }
        LiveAnswer::new(LiveStatus::Refused, 0, 0, 0.0, why)
    }

    fn handle(&mut self, request: &impl std::ops::Deref<Target = LiveRequest>, stop: &AtomicBool) -> LiveAnswer {
        // Who asks, checked against /proc before anything else of the request is looked at.
        let who = Requester::check(request.pid, request.uid);
        if let Err(why) = authorize(&self.policy, &who) {
            return self.refuse(&who, &why);
        }
        let text = match request.text() {
            Ok(t) => t,
            Err(e) => return self.refuse(&who, &format!("unreadable request: {e}")),
        };
        let mut changes = Vec::new();
        for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
            match Change::parse(line) {
                Ok(c) => changes.push(c),
                Err(e) => return self.refuse(&who, &e.to_string()),
            }
        }
        if changes.is_empty() {
            return self.refuse(&who, "no change in the request (KEY=VALUE, one per line)");
        }
        // Refused when outside the envelope of the configuration the run started with (`base`).
        let (_, block) = match prepare(&self.base, &self.view(), &changes) {
            Ok(x) => x,
            Err(e) => return self.refuse(&who, &e.to_string()),
        };
        let resolved = block.to_changes();
        let change_id = self.next_id;
        let record = LiveText {
            change_id,
            text: changes_to_text(&resolved),
            line: change_set_line(&resolved),
            requester: who.describe(),
            request: who.record(RequestOutcome::Applied, 0, change_id, ""),
        };
        let shown = record.text.clone();
        // Only this thread pushes, so a ring with room now still has it below.
        if self.blocks.is_full() {
            return self.refuse(&who, &format!("busy: {LIVE_RING} change sets are waiting for the control loop"));
        }
        if let Ok(mut t) = self.texts.lock() {
            t.sets.push(record);
        }
        self.next_id += 1;
        if self.blocks.push(LiveBlock { change_id, block }).is_err() {
            return self.refuse(&who, "the control loop's change ring is full");
        }
        // The RT thread takes it at its next boundary (a period); it is answered when it did.
        loop {
            while let Ok(ack) = self.acks.pop() {
                if ack.change_id == change_id {
                    self.applied.push((ack.cycle, resolved));
                    return LiveAnswer::new(LiveStatus::Applied, change_id, ack.cycle, ack.t_s, &shown);
                }
            }
            if stop.load(Ordering::Relaxed) || self.blocks.is_abandoned() {
                return LiveAnswer::new(
                    LiveStatus::NotApplied,
                    change_id,
                    0,
                    0.0,
                    "the run ended before the control loop took the change",
                );
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }
}
