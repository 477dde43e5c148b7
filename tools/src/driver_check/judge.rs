//! The script of a driver-check session and the clause-by-clause judgement of what it recorded.
//!
//! The judgement models the contract's latch rule: the voltages a driver reports as applied in state m
//! (`applied_u_v`, over [t_(m-1), t_m]) are those of the newest on-time, finite command answering some state
//! j <= m - 2 (a command answering j is latched at t_(j+1) if published before it, and applied from then on),
//! the held value when none came, the safe value once the watchdog fired. Each state is judged under the
//! clause its situation belongs to (latched, held, hostile command). States the model cannot call (a
//! repeated seq, a state the check itself missed, a driver that read its commands only after the next one was
//! already out) are left out and counted.

use ipc_types::{CommandSample, StateSample, state_flags};
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write as _;
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Normal,
    Silent,
    NaN,
    Inf,
    EndOfRun,
}

/// The cycle script.
#[derive(Debug, Clone, Copy)]
pub struct Plan {
    pub watchdog: u64,
    pub safe_zero: bool,
    gap: u64,
    silence_start: u64,
    silence_len: u64,
    end: u64,
}

const NORMAL_1: u64 = 300;
// Two of each, 25 cycles apart, so that a stall or a repeated seq around one leaves others to judge.
const NAN_AT: [u64; 2] = [400, 450];
const INF_AT: [u64; 2] = [425, 475];
const SILENCE_AT: u64 = 550;
const AFTER_SILENCE: u64 = 300;

impl Plan {
    pub fn new(watchdog: u64, safe_zero: bool) -> Plan {
        // Slack for the ticks a driver may leave out of its count (its own late ticks, `excused_ticks`).
        let silence_len = watchdog + 30;
        Plan {
            watchdog,
            safe_zero,
            // Fewer missing commands than the watchdog window, so the driver must hold, not go safe.
            gap: watchdog.saturating_sub(1).min(2),
            silence_start: SILENCE_AT,
            silence_len,
            end: SILENCE_AT + silence_len + AFTER_SILENCE,
        }
    }

    pub fn total_cycles(&self) -> u64 {
        self.end + 1
    }

    pub fn listen_after_end_ms(&self) -> u64 {
        300
    }

    /// What to send at `cycle` (None: nothing scripted).
    pub fn action(&self, cycle: u64) -> Option<Action> {
        Some(match cycle {
            c if c == self.end => Action::EndOfRun,
            c if c > self.end => return None,
            c if (NORMAL_1..NORMAL_1 + self.gap).contains(&c) => Action::Silent,
            c if NAN_AT.contains(&c) => Action::NaN,
            c if INF_AT.contains(&c) => Action::Inf,
            c if (self.silence_start..self.silence_start + self.silence_len).contains(&c) => Action::Silent,
            _ => Action::Normal,
        })
    }
}

#[derive(Debug, Clone, Copy)]
pub struct SeenState {
    pub s: StateSample,
    /// Our cycle when it was received.
    pub cycle: u64,
    pub t_recv_ns: u64,
    /// Our own wake-up latency that cycle.
    pub our_late_ns: u64,
}

#[derive(Debug, Clone, Copy)]
pub struct SentCommand {
    pub c: CommandSample,
    pub action: Action,
}

#[derive(Debug, Default)]
pub struct Recorded {
    pub states: Vec<SeenState>,
    pub commands: Vec<SentCommand>,
    pub period_ns: u64,
    pub end_sent_ns: Option<u64>,
    /// Same-period timing: the command's deadline after t_k, ns (None: next-period timing).
    pub same_period_deadline_ns: Option<u64>,
}

#[derive(Debug, Clone)]
pub struct Clause {
    pub name: &'static str,
    pub pass: bool,
    pub evidence: String,
}

fn clause(name: &'static str, pass: bool, evidence: String) -> Clause {
    Clause { name, pass, evidence }
}

fn v2(u: [f64; 2]) -> String {
    format!("[{}, {}]", u[0], u[1])
}

/// At most this many failures are listed per clause.
const SHOW: usize = 3;

/// Ticks in (after, upto) that a driver may leave out of its watchdog count: those it skipped (a gap in seq)
/// or woke half a period late for, each with the tick after it (plant-emu counts silence only over ticks it
/// ran on time, after an on-time one: rt/os/src/watchdog.rs).
fn excused_ticks(session: &[&SeenState], after: u64, upto: u64, period_ns: u64) -> u64 {
    let mut excused = 0;
    let mut prev: Option<u64> = None;
    for x in session.iter().filter(|x| x.s.seq > after && x.s.seq < upto) {
        if let Some(p) = prev
            && x.s.seq > p + 1
        {
            excused += x.s.seq - p;
        }
        if x.s.plant_wake_ns >= period_ns / 2 {
            excused += 2;
        }
        prev = Some(x.s.seq);
    }
    excused
}

pub fn judge(plan: &Plan, rec: &Recorded) -> Vec<Clause> {
    let t = rec.period_ns;
    let first_cmd = rec.commands.iter().find(|c| c.action == Action::Normal);
    let end_ns = rec.end_sent_ns.unwrap_or(u64::MAX);
    // States before END_OF_RUN took effect are the session; later ones belong to the END clause.
    let session: Vec<&SeenState> =
        rec.states.iter().filter(|x| x.s.t_sample_ns <= end_ns.saturating_add(2 * t)).collect();
    let mut out = Vec::new();

    out.push(frozen_clause(&session, first_cmd));

    let (seq, dup_or_bad) = seq_clause(&session, t);
    out.push(seq);

    out.push(stamps_clause(&session, t));

    // The latch model.
    let by_answer: BTreeMap<u64, &SentCommand> = rec.commands.iter().map(|c| (c.c.answers_seq, c)).collect();
    let mut count: BTreeMap<u64, usize> = BTreeMap::new();
    for x in &session {
        *count.entry(x.s.seq).or_default() += 1;
    }
    let state_of: BTreeMap<u64, &SeenState> = session.iter().map(|x| (x.s.seq, *x)).collect();
    // Next-period: the command answering j is latched at tick j + 1, reported applied in state j + 2.
    // Same-period: applied within period j (from its arrival, before t_j + the deadline), reported in state j + 1.
    let report_lag: u64 = if rec.same_period_deadline_ns.is_some() { 1 } else { 2 };
    let due_at = |j: u64| match rec.same_period_deadline_ns {
        Some(d) => j.saturating_mul(t).saturating_add(d),
        None => (j + 1).saturating_mul(t),
    };
    let on_time = |c: &SentCommand| c.c.t_publish_ns < due_at(c.c.answers_seq);
    let finite = |c: &SentCommand| c.c.u_v.iter().all(|v| v.is_finite());

    let (mut latched, mut held, mut hostile) = (Tally::default(), Tally::default(), Tally::default());
    let mut skipped = 0usize;
    // A driver reads its commands after it published its state, so a read can come after a command it was not
    // yet due to latch, which it then takes as the newest and drains without latching it (not on time there, the
    // contract's rule). State m then shows the previous hold where the command answering m - 2 was due, in one
    // of two ways, and the driver's report two ticks on tells which:
    // (a) it read at tick m - 1 only after our command answering m - 1 was out: that one overtook the one
    //     answering m - 2, and is gone, so state m + 1 shows the hold again;
    // (b) it read at tick m - 2 only after our command answering m - 2 was out (we answered its state at once,
    //     after a late wake of ours): that one is gone, and the one answering m - 1, if on time, is latched at
    //     tick m as usual, so state m + 1 shows it.
    // Such states are counted, not judged; a driver doing it often reads too late to latch at all. Where only
    // (a) is possible the command answering m - 1 is `discarded`; where both are, state m + 1 may show either.
    let mut discarded: BTreeSet<u64> = BTreeSet::new();
    let mut either_at: Option<u64> = None;
    let mut overtaken = 0usize;
    let mut hold_u = [0.0f64; 2];
    // Whether the driver's hold is known: a latch whose report (state m) we could not judge may or may not have
    // happened, so the hold is unknown until the next latch; a held state then shows it, and is not judged.
    let mut hold_known = true;
    let first_running = session.iter().find(|x| x.s.flags & state_flags::FROZEN == 0).map(|x| x.s.seq);
    let last = state_of.keys().next_back().copied().unwrap_or(0);
    for m in first_running.map_or(1, |f| f.max(report_lag))..=last {
        if first_running.is_none() {
            break;
        }
        // The command answering m - 2 is what the driver latches at tick m - 1 and reports applied in state m
        // (same-period: the one answering m - 1, applied within period m - 1).
        let j = m - report_lag;
        let cmd = by_answer
            .get(&j)
            .copied()
            .filter(|_| j + 1 >= first_running.unwrap_or(0))
            .filter(|_| !discarded.contains(&j));
        let (hold_before, known_before) = (hold_u, hold_known);
        let mut category = 'h';
        if let Some(c) = cmd {
            if on_time(c) && finite(c) {
                (hold_u, hold_known) = (c.c.u_v, true);
                category = 'l';
            } else if !finite(c) {
                category = 'x';
            }
        }
        // Case (a) or (b) above at state m - 1: a hold is as right as the latch here.
        if either_at == Some(m)
            && category == 'l'
            && known_before
            && state_of.get(&m).is_some_and(|x| x.s.applied_u_v == hold_before)
        {
            hold_u = hold_before;
            category = 'h';
        }
        let Some(x) = state_of.get(&m).copied() else {
            hold_known &= category != 'l';
            continue;
        };
        let prev = state_of.get(&(m - 1)).copied();
        // Unjudgeable: a repeated or bad seq around it, or its predecessor unseen (a stall on either side).
        let ambiguous = count[&m] > 1 || dup_or_bad.contains(&m) || dup_or_bad.contains(&(m - 1)) || prev.is_none();
        if x.s.flags & state_flags::SAFE_APPLIED != 0 {
            continue;
        }
        let got = x.s.applied_u_v;
        if ambiguous {
            hold_known &= category != 'l';
            skipped += 1;
            continue;
        }
        if !hold_known && got.iter().all(|v| v.is_finite()) {
            // Held or after a hostile command, with the hold unknown: the driver's report tells it.
            (hold_u, hold_known) = (got, true);
            skipped += 1;
            continue;
        }
        // Overtaking needs a read after the next command was out: next-period only (a same-period driver waits
        // for its own state's answer).
        if report_lag == 2
            && category == 'l'
            && got != hold_u
            && (got == hold_before || !known_before)
            && got.iter().all(|v| v.is_finite())
        {
            // (a): the driver read at tick m - 1, before sampling state m, after the command answering m - 1 was
            // out; (b): it read at tick m - 2, before sampling state m - 1, after the one answering m - 2 was.
            let a = by_answer.get(&(m - 1)).is_some_and(|next| next.c.t_publish_ns < x.s.t_sample_ns);
            let b = cmd.zip(prev).is_some_and(|(c, p)| c.c.t_publish_ns < p.s.t_sample_ns);
            if a || b {
                hold_u = got;
                if a && b {
                    either_at = Some(m + 1);
                } else if a {
                    discarded.insert(m - 1);
                }
                overtaken += 1;
                continue;
            }
        }
        let tally = match category {
            'l' => &mut latched,
            'x' => &mut hostile,
            _ => &mut held,
        };
        tally.evaluated += 1;
        let ok = got.iter().all(|v| v.is_finite()) && got == hold_u;
        if !ok {
            tally.failures += 1;
            if tally.bad.len() < SHOW {
                let why = match category {
                    'l' => format!("command of our cycle {} answering seq {j}", cmd.map_or(0, |c| c.c.cycle)),
                    'x' => format!("after a {} command answering seq {j}", v2(cmd.map_or([0.0; 2], |c| c.c.u_v))),
                    _ => format!("no command answered seq {j} in time"),
                };
                tally.bad.push(format!("seq {m}: applied {} where {} was due ({why})", v2(got), v2(hold_u)));
            }
        }
    }
    out.extend(latch_verdicts(plan, report_lag, &latched, &held, &hostile, skipped, overtaken));
    out.push(safe_clause(plan, rec, &session, t, report_lag, &count, &state_of, &dup_or_bad, &on_time, &finite));

    out.push(end_clause(plan, rec, t));
    out
}

/// How many states of one kind the latch model judged, and the wrong ones.
#[derive(Default)]
struct Tally {
    evaluated: usize,
    bad: Vec<String>,
    failures: usize,
}

/// The latch model's three clauses from its tallies: the command latched (same-period: applied within its
/// period), the previous command held, NaN/Inf rejected.
fn latch_verdicts(
    plan: &Plan,
    report_lag: u64,
    latched: &Tally,
    held: &Tally,
    hostile: &Tally,
    skipped: usize,
    overtaken: usize,
) -> Vec<Clause> {
    let verdict = |name: &'static str, t: &Tally, min: usize, what: &str| -> Clause {
        if t.failures > 0 {
            clause(name, false, format!("{} of {} states wrong, e.g. {}", t.failures, t.evaluated, t.bad.join("; ")))
        } else if t.evaluated < min {
            clause(
                name,
                false,
                format!("only {} states could be judged ({skipped} left out as ambiguous), {min} needed", t.evaluated),
            )
        } else {
            clause(name, true, format!("{} states {what} ({skipped} ambiguous ones left out)", t.evaluated))
        }
    };
    let mut latch_clause = match report_lag {
        1 => verdict(
            "command applied within its period",
            latched,
            100,
            "applied exactly the command answering seq - 1, sent before its deadline",
        ),
        _ => verdict("command latched at the next tick", latched, 100, "applied exactly the command answering seq - 2"),
    };
    if latch_clause.pass && overtaken > 0 {
        if overtaken * 10 > latched.evaluated {
            latch_clause = clause(
                latch_clause.name,
                false,
                format!(
                    "{overtaken} commands not latched because the driver read them only after the next one was out, \
                 against {} latched: it reads its commands too late",
                    latched.evaluated
                ),
            );
        } else {
            latch_clause.evidence.push_str(&format!(
                "; {overtaken} read by the driver only after the next command was out, so held as the contract says"
            ));
        }
    }
    let mut out = vec![latch_clause];
    let need_held = if plan.watchdog > 1 { 1 } else { 0 };
    out.push(verdict(
        "previous command held when one is missing",
        held,
        need_held,
        "without a command held the previous one",
    ));
    out.push(verdict(
        "NaN/Inf commands rejected",
        hostile,
        2,
        "after a NaN or Inf command applied finite, held voltages",
    ));
    out
}

/// Frozen until the first command (clause 1).
fn frozen_clause(session: &[&SeenState], first_cmd: Option<&SentCommand>) -> Clause {
    let before: Vec<&&SeenState> =
        session.iter().filter(|x| first_cmd.is_none_or(|c| x.t_recv_ns < c.c.t_publish_ns)).collect();
    let bad: Vec<String> = before
        .iter()
        .filter(|x| x.s.flags & state_flags::FROZEN == 0 || x.s.step != 0 || x.s.t_s != 0.0)
        .take(SHOW)
        .map(|x| format!("seq {} flags {:#x} step {} t_s {}", x.s.seq, x.s.flags, x.s.step, x.s.t_s))
        .collect();
    let running = session.iter().find(|x| x.s.flags & state_flags::FROZEN == 0);
    let pass = bad.is_empty() && running.is_some();
    let ev = if !bad.is_empty() {
        format!("states before the first command not frozen at step 0: {}", bad.join("; "))
    } else if let Some(r) = running {
        format!(
            "{} states before the first command, all FROZEN at step 0; running from seq {} (step {})",
            before.len(),
            r.s.seq,
            r.s.step
        )
    } else {
        "the driver never left FROZEN after the first command".to_string()
    };
    clause("frozen until the first command", pass, ev)
}

/// One state per tick with seq + 1 (clause 2; a jump is a driver stall only if its stamps moved as far), and
/// the seqs around a bad step, which the latch model leaves out.
fn seq_clause(session: &[&SeenState], t: u64) -> (Clause, BTreeSet<u64>) {
    let mut dup_or_bad: BTreeSet<u64> = BTreeSet::new();
    let mut bad = Vec::new();
    let (mut excused, mut bad_steps) = (0, 0);
    for w in session.windows(2) {
        let (a, b) = (&w[0].s, &w[1].s);
        if b.seq == a.seq + 1 {
            continue;
        }
        if b.seq > a.seq + 1 {
            // A stalled driver skips the ticks it missed (count-and-skip) and publishes the current one: the
            // jump is legitimate when its tick has begun by the time it was sampled. Our own stall can also
            // overflow the 2-sample buffer.
            let on_grid = b.t_sample_ns >= b.seq.saturating_mul(t);
            let lost_by_us = w[1].our_late_ns > t;
            if on_grid || lost_by_us {
                excused += 1;
                continue;
            }
        }
        dup_or_bad.insert(a.seq);
        dup_or_bad.insert(b.seq);
        bad_steps += 1;
        if bad.len() < SHOW {
            bad.push(format!(
                "our cycle {}: seq {} -> {} with stamps {} ns apart",
                w[1].cycle,
                a.seq,
                b.seq,
                b.t_sample_ns as i128 - a.t_sample_ns as i128
            ));
        }
    }
    let (lo, hi) = (session.first().map_or(0, |x| x.s.seq), session.last().map_or(0, |x| x.s.seq));
    let ev = if bad.is_empty() {
        format!(
            "{} states, seq {lo}..{hi}, each the previous + 1 ({excused} jumps across a stall, to a tick already begun)",
            session.len()
        )
    } else {
        // (Counted, not read off the seqs around them: a repeated seq is one seq for two states.)
        format!("{bad_steps} bad steps, e.g. {}", bad.join("; "))
    };
    (clause("one state per tick, seq + 1", bad.is_empty(), ev), dup_or_bad)
}

/// Stamps monotonic and on the grid (clause 3): sampled at or after t_seq, and (median) within its period.
fn stamps_clause(session: &[&SeenState], t: u64) -> Clause {
    let mut bad = Vec::new();
    let mut lags: Vec<u64> = Vec::new();
    for w in session.windows(2) {
        if w[1].s.t_sample_ns <= w[0].s.t_sample_ns && bad.len() < SHOW {
            bad.push(format!(
                "seq {} stamped {} ns, not after seq {} ({} ns)",
                w[1].s.seq, w[1].s.t_sample_ns, w[0].s.seq, w[0].s.t_sample_ns
            ));
        }
    }
    for x in session {
        let tick = x.s.seq.saturating_mul(t);
        if x.s.flags & state_flags::LOCKSTEP != 0 && bad.len() < SHOW {
            bad.push(format!("seq {} flagged LOCKSTEP in a clocked check", x.s.seq));
        }
        if x.s.t_sample_ns < tick {
            if bad.len() < SHOW {
                bad.push(format!(
                    "seq {} stamped {} ns, before its tick t_seq = {} ns",
                    x.s.seq, x.s.t_sample_ns, tick
                ));
            }
        } else {
            lags.push(x.s.t_sample_ns - tick);
        }
    }
    lags.sort_unstable();
    let pct =
        |q: f64| lags.get(((lags.len() as f64 * q) as usize).min(lags.len().saturating_sub(1))).copied().unwrap_or(0);
    let median = pct(0.5);
    if !lags.is_empty() && median >= t {
        bad.push(format!("median t_sample - t_seq = {median} ns >= one period: seq is not the grid index"));
    }
    let ev = if bad.is_empty() {
        format!(
            "strictly increasing; t_sample - t_seq: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
            median as f64 / 1e3,
            pct(0.99) as f64 / 1e3,
            lags.last().copied().unwrap_or(0) as f64 / 1e3
        )
    } else {
        bad.join("; ")
    };
    clause("stamps monotonic, on the grid", bad.is_empty(), ev)
}

/// Safe state after the watchdog window (clause 7). The driver counts its ticks without an on-time command from the
/// last command it latched, which need not be the last one we sent before the silence: a command published
/// after its latch tick (a late cycle of ours, or a state the driver published so late that we answered it a
/// period late) is, by the contract, a missing command to the driver and starts the count earlier. So the
/// window starts at the newest on-time, finite command before the silence that the driver latched, as its
/// state two ticks on reports (applied_u_v; where that state is unseen, the command is taken as latched).
/// The first SAFE_APPLIED state is then due at seq q + 2 + W, q the seq it answered: the driver latches at
/// q + 1 and its W-th tick without a command is q + 1 + W. A driver that counts only the ticks it ran (not
/// the ones it skipped in a stall, as plant-emu) flags it that many seqs later; one that published a seq on two
/// ticks (which the seq clause fails) may flag it that many seqs earlier.
#[allow(clippy::too_many_arguments)]
fn safe_clause(
    plan: &Plan,
    rec: &Recorded,
    session: &[&SeenState],
    t: u64,
    report_lag: u64,
    count: &BTreeMap<u64, usize>,
    state_of: &BTreeMap<u64, &SeenState>,
    dup_or_bad: &BTreeSet<u64>,
    on_time: &dyn Fn(&SentCommand) -> bool,
    finite: &dyn Fn(&SentCommand) -> bool,
) -> Clause {
    let latched_before = rec
        .commands
        .iter()
        .rev()
        .filter(|c| c.c.cycle < plan.silence_start && c.action == Action::Normal && on_time(c) && finite(c))
        .take(plan.watchdog.max(1) as usize)
        .find(|c| {
            let shown = c.c.answers_seq + report_lag;
            let clean = count.get(&shown) == Some(&1) && !dup_or_bad.contains(&shown);
            state_of.get(&shown).filter(|_| clean).is_none_or(|x| x.s.applied_u_v == c.c.u_v)
        });
    let last_sent = rec.commands.iter().rfind(|c| c.c.cycle < plan.silence_start && c.action == Action::Normal);
    let ev_pass = match latched_before {
        None => (false, "no command reached the driver on time before the silence".to_string()),
        Some(lb) => {
            let q = lb.c.answers_seq;
            // Next-period: latched at q + 1, the W-th tick without a command q + 1 + W, flagged in the state
            // after it; same-period: applied in period q, so one tick earlier.
            let due = q + report_lag + plan.watchdog;
            let last_p = last_sent.map_or(q, |c| c.c.answers_seq);
            let safe_u = if plan.safe_zero { [0.0; 2] } else { lb.c.u_v };
            let first_safe =
                session.iter().position(|x| x.s.seq > q + report_lag - 1 && x.s.flags & state_flags::SAFE_APPLIED != 0);
            // The safe episode of the silence: from its first SAFE_APPLIED state to the first one without.
            let episode: Vec<&SeenState> = first_safe.map_or(Vec::new(), |i| {
                session[i..].iter().take_while(|x| x.s.flags & state_flags::SAFE_APPLIED != 0).copied().collect()
            });
            // Ticks the driver may leave out of its count between its last latch and the safe state.
            let skipped_ticks: u64 = first_safe.map_or(0, |i| excused_ticks(session, q, session[i].s.seq, t));
            // A seq the driver published on two ticks (the seq clause fails it) is a tick its count has and the
            // seqs have not: the flag may come that many seqs sooner (one state per tick is judged there).
            let repeated = (q..due).filter(|s| count.get(s).is_some_and(|&n| n > 1)).count() as u64;
            let earliest = due.saturating_sub(repeated);
            let mut why = Vec::new();
            if skipped_ticks > 0 {
                why.push(format!("{skipped_ticks} ticks the driver skipped or woke late for"));
            }
            if repeated > 0 {
                why.push(format!("{repeated} seqs it published twice"));
            }
            let window = if why.is_empty() {
                format!("seq {due}")
            } else {
                format!("seq {earliest}..={} ({})", due + skipped_ticks, why.join(", "))
            };
            let basis = format!(
                "the last command latched before the silence answered seq {q} (our cycle {}){}, \
             plant.watchdog_periods = {}",
                lb.c.cycle,
                if last_p != q {
                    format!(
                        "; the later ones, up to the one answering seq {last_p}, were not latched (published after their latch tick, or read by the driver after the next one)"
                    )
                } else {
                    String::new()
                },
                plan.watchdog
            );
            let wrong = episode.iter().find(|x| x.s.applied_u_v != safe_u);
            match episode.first() {
                None => {
                    (false, format!("no state flagged SAFE_APPLIED after the silence; expected from {window}: {basis}"))
                }
                Some(f) if f.s.seq < earliest || f.s.seq > due + skipped_ticks => {
                    (false, format!("first SAFE_APPLIED state is seq {}, expected {window}: {basis}", f.s.seq))
                }
                Some(_) if wrong.is_some() => {
                    let w = wrong.unwrap();
                    (
                        false,
                        format!(
                            "seq {} is flagged SAFE_APPLIED but applied {} (plant.safe_command wants {})",
                            w.s.seq,
                            v2(w.s.applied_u_v),
                            v2(safe_u)
                        ),
                    )
                }
                Some(f) => (
                    true,
                    format!(
                        "seq {} onwards SAFE_APPLIED with {} applied ({} states), as due: {basis}",
                        f.s.seq,
                        v2(safe_u),
                        episode.len()
                    ),
                ),
            }
        }
    };
    clause("safe state after the watchdog window", ev_pass.0, ev_pass.1)
}

/// END_OF_RUN ends it (clause 8): no state sampled later than 10 periods after it.
fn end_clause(plan: &Plan, rec: &Recorded, t: u64) -> Clause {
    let pass;
    let ev;
    match rec.end_sent_ns {
        None => {
            pass = false;
            ev = "END_OF_RUN could not be sent".to_string();
        }
        Some(e) => {
            let late: Vec<&SeenState> = rec.states.iter().filter(|x| x.s.t_sample_ns > e + 10 * t).collect();
            pass = late.is_empty();
            ev = if pass {
                let last = rec.states.iter().map(|x| x.s.t_sample_ns).max().unwrap_or(0);
                format!(
                    "no state sampled later than {:.1} ms after END_OF_RUN (listened {} ms)",
                    last.saturating_sub(e) as f64 / 1e6,
                    plan.listen_after_end_ms()
                )
            } else {
                format!(
                    "{} states published more than 10 periods after END_OF_RUN, the last seq {}",
                    late.len(),
                    late.last().map_or(0, |x| x.s.seq)
                )
            };
        }
    }
    clause("END_OF_RUN ends it", pass, ev)
}

/// The records as two CSV files, for a look at what the judgement saw.
pub fn write_csv(dir: &Path, rec: &Recorded) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join("driver-check-states.csv"))?);
    writeln!(f, "our_cycle,t_recv_ns,seq,step,t_sample_ns,t_s,flags,applied_u_m,applied_u_c,plant_wake_ns")?;
    for x in &rec.states {
        let s = &x.s;
        writeln!(
            f,
            "{},{},{},{},{},{},{},{},{},{}",
            x.cycle,
            x.t_recv_ns,
            s.seq,
            s.step,
            s.t_sample_ns,
            s.t_s,
            s.flags,
            s.applied_u_v[0],
            s.applied_u_v[1],
            s.plant_wake_ns
        )?;
    }
    let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join("driver-check-commands.csv"))?);
    writeln!(f, "our_cycle,action,answers_seq,t_publish_ns,u_m,u_c,flags")?;
    for c in &rec.commands {
        writeln!(
            f,
            "{},{:?},{},{},{},{},{}",
            c.c.cycle, c.action, c.c.answers_seq, c.c.t_publish_ns, c.c.u_v[0], c.c.u_v[1], c.c.flags
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    //! The judge against a contract driver on a simulated clock: on time, late by more than half a period
    //! (so that we answer its states a period late), reading its commands late, and broken on purpose.

    use super::*;
    use ipc_types::command_flags;

    const T: u64 = 1_000_000;
    /// The grid tick of our cycle 0.
    const K0: u64 = 1000;

    /// How a simulated driver behaves at its tick k.
    struct Behaviour {
        /// Its lag behind t_k when it publishes state k, ns (wake-up plus work; below T).
        lag_ns: Box<dyn Fn(u64) -> u64>,
        /// From publishing state k to reading its commands, ns.
        read_delay_ns: Box<dyn Fn(u64) -> u64>,
        /// Its own watchdog window (the contract's is the plan's).
        watchdog: u64,
        safe_state: bool,
        /// A stall: tick s publishes `d` ns after t_s, and the ticks it overran are skipped.
        stall: Option<(u64, u64)>,
        /// Holds the previous voltages when it reads no command (the contract); false: applies 0 V then.
        holds: bool,
        /// When our cycle n runs, ns (default t_(K0+n) + T/2: our phase).
        our_cycle_ns: Box<dyn Fn(u64) -> u64>,
        /// The seq it publishes at tick k (default k; its own count of ticks stays k).
        seq_of: Box<dyn Fn(u64) -> u64>,
    }

    impl Behaviour {
        fn on_time() -> Behaviour {
            Behaviour {
                lag_ns: Box::new(|_| 80_000),
                read_delay_ns: Box::new(|_| 20_000),
                watchdog: 5,
                safe_state: true,
                stall: None,
                holds: true,
                our_cycle_ns: Box::new(|n| (K0 + n) * T + T / 2),
                seq_of: Box::new(|k| k),
            }
        }
    }

    #[derive(Default)]
    struct Driver {
        started: bool,
        first: Option<CommandSample>,
        u_hold: [f64; 2],
        without: u64,
        peer_lost: bool,
        steps: u64,
        ended: bool,
        drained: usize,
    }

    impl Driver {
        /// Drains what was published by `now`; the newest.
        fn newest(&mut self, sent: &[CommandSample], now: u64) -> Option<CommandSample> {
            let visible = self.drained + sent[self.drained..].iter().take_while(|c| c.t_publish_ns <= now).count();
            let newest = (visible > self.drained).then(|| sent[visible - 1]);
            self.drained = visible;
            newest
        }
    }

    fn finite_u(c: &CommandSample) -> bool {
        c.u_v.iter().all(|v| v.is_finite())
    }

    /// Plays the script of `mod.rs` against a driver behaving as told; what driver-check would record.
    fn session(b: &Behaviour) -> (Plan, Recorded) {
        let plan = Plan::new(5, true);
        #[derive(Clone, Copy, PartialEq, PartialOrd)]
        enum Ev {
            Publish(u64),
            Read(u64),
            Cycle(u64),
        }
        let mut events: Vec<(u64, u8, Ev)> = Vec::new();
        let last_tick = K0 + plan.total_cycles() + plan.listen_after_end_ms();
        let mut k = K0 - 20;
        let mut not_before = 0;
        while k < last_tick {
            let mut publish = (k * T + (b.lag_ns)(k)).max(not_before);
            if let Some((s, d)) = b.stall
                && s == k
            {
                publish = k * T + d;
            }
            let read = publish + (b.read_delay_ns)(k);
            events.push((publish, 0, Ev::Publish(k)));
            events.push((read, 1, Ev::Read(k)));
            // As turret-rt's ticker and the Python kit's: a release already past runs at once, the ones before it
            // are skipped.
            k = (k + 1).max(read / T);
            not_before = read + 50_000;
        }
        for n in 0..plan.total_cycles() {
            events.push(((b.our_cycle_ns)(n), 2, Ev::Cycle(n)));
        }
        events.sort_by(|a, b| a.partial_cmp(b).unwrap());

        let (mut d, mut rec) = (Driver::default(), Recorded { period_ns: T, ..Default::default() });
        let mut published: Vec<StateSample> = Vec::new();
        let mut sent: Vec<CommandSample> = Vec::new();
        let (mut seen, mut last_seen_seq) = (0usize, None::<u64>);
        for (now, _, ev) in events {
            match ev {
                Ev::Publish(k) if !d.ended => {
                    let on_time = |c: &CommandSample| c.answers_seq + 1 == k && c.t_publish_ns < k * T;
                    let applied = d.u_hold;
                    if !d.started
                        && let Some(c) = d.newest(&sent, now)
                    {
                        if c.flags & command_flags::END_OF_RUN != 0 {
                            d.ended = true;
                            continue;
                        }
                        if finite_u(&c) && on_time(&c) && c.flags & command_flags::SAFE_COMMAND == 0 {
                            d.started = true;
                            d.first = Some(c);
                        }
                    }
                    d.steps += u64::from(d.started);
                    let mut flags = 0;
                    if !d.started {
                        flags |= state_flags::FROZEN;
                    }
                    if d.peer_lost {
                        flags |= state_flags::SAFE_APPLIED;
                    }
                    published.push(StateSample {
                        seq: (b.seq_of)(k),
                        step: d.steps,
                        t_sample_ns: now,
                        t_s: d.steps as f64 * 1e-3,
                        applied_u_v: applied,
                        flags,
                        ..Default::default()
                    });
                }
                Ev::Read(k) if !d.ended && d.started => {
                    let on_time = |c: &CommandSample| c.answers_seq + 1 == k && c.t_publish_ns < k * T;
                    let taken = match d.first.take() {
                        Some(c) => Some(c),
                        None => d.newest(&sent, now),
                    };
                    let mut fresh = false;
                    if let Some(c) = taken {
                        d.ended = c.flags & command_flags::END_OF_RUN != 0;
                        if finite_u(&c) && on_time(&c) {
                            fresh = true;
                            d.u_hold = c.u_v;
                        }
                    }
                    if taken.is_none() && !b.holds {
                        d.u_hold = [0.0; 2];
                    }
                    if fresh {
                        (d.without, d.peer_lost) = (0, false);
                    } else if !d.peer_lost {
                        d.without += 1;
                        d.peer_lost = d.without >= b.watchdog;
                    }
                    if d.peer_lost && b.safe_state {
                        d.u_hold = [0.0; 2];
                    }
                }
                Ev::Cycle(n) => {
                    let before = rec.states.len();
                    for s in published[seen..].iter().take_while(|s| s.t_sample_ns <= now) {
                        rec.states.push(SeenState { s: *s, cycle: n, t_recv_ns: now, our_late_ns: 0 });
                        seen += 1;
                    }
                    let newest = rec.states[before..].iter().map(|x| x.s).max_by_key(|s| s.seq);
                    let Some(action) = plan.action(n) else { continue };
                    let (answers, t_state) = match newest {
                        Some(s) if last_seen_seq.is_none_or(|l| s.seq > l) => {
                            last_seen_seq = Some(s.seq);
                            (s.seq, s.t_sample_ns)
                        }
                        _ if action == Action::EndOfRun => (last_seen_seq.unwrap_or(0), 0),
                        _ => continue,
                    };
                    let mut c = CommandSample {
                        answers_seq: answers,
                        t_state_ns: t_state,
                        cycle: n,
                        u_v: super::super::test_voltage(n),
                        t_publish_ns: now + 2_000,
                        ..Default::default()
                    };
                    match action {
                        Action::Normal => {}
                        Action::Silent => continue,
                        Action::NaN => c.u_v = [f64::NAN, 0.25],
                        Action::Inf => c.u_v = [0.25, f64::INFINITY],
                        Action::EndOfRun => {
                            c.u_v = [0.0; 2];
                            c.flags = command_flags::END_OF_RUN | command_flags::SAFE_COMMAND;
                        }
                    }
                    sent.push(c);
                    rec.commands.push(SentCommand { c, action });
                }
                _ => {}
            }
        }
        for s in &published[seen..] {
            rec.states.push(SeenState { s: *s, cycle: plan.total_cycles(), t_recv_ns: s.t_sample_ns, our_late_ns: 0 });
        }
        rec.end_sent_ns = rec.commands.iter().find(|c| c.action == Action::EndOfRun).map(|c| c.c.t_publish_ns);
        (plan, rec)
    }

    /// The names of the clauses that failed, with the evidence of all of them for the message.
    fn failed(b: &Behaviour) -> (Vec<&'static str>, String) {
        let (plan, rec) = session(b);
        let clauses = judge(&plan, &rec);
        assert_eq!(clauses.len(), 8);
        let text = clauses.iter().map(|c| format!("{} {}: {}\n", c.pass, c.name, c.evidence)).collect();
        (clauses.iter().filter(|c| !c.pass).map(|c| c.name).collect(), text)
    }

    const SAFE: &str = "safe state after the watchdog window";

    #[test]
    fn a_driver_that_publishes_a_seq_twice_fails_the_seq_clause_only() {
        // As tests/python/broken_driver.py's skip-seq: one tick publishes the previous seq again (then the next
        // tick's own). On the tick that flags the safe state it makes the first SAFE_APPLIED seq one less than
        // due, which is the seq clause's fault, not the watchdog's (seen in the suite, 2026-12-24).
        let (_, rec) = session(&Behaviour::on_time());
        let flag = |x: &&SeenState| x.s.flags & state_flags::SAFE_APPLIED != 0;
        let due = rec.states.iter().find(flag).unwrap().s.seq;
        let b = Behaviour { seq_of: Box::new(move |k| if k == due { k - 1 } else { k }), ..Behaviour::on_time() };
        let (bad, text) = failed(&b);
        assert_eq!(bad, ["one state per tick, seq + 1"], "{text}");
        // The repeat is the bad step; the jump after it lands on a tick already begun (a stall's, excused).
        assert!(text.contains("false one state per tick, seq + 1: 1 bad steps"), "{text}");
        let (_, rec) = session(&b);
        assert_eq!(rec.states.iter().find(flag).unwrap().s.seq, due - 1, "the case must flag one seq early");
    }
    const LATCH: &str = "command latched at the next tick";

    #[test]
    fn a_driver_on_time_passes_every_clause() {
        let (bad, text) = failed(&Behaviour::on_time());
        assert!(bad.is_empty(), "{text}");
    }

    /// The case seen on the VM: the driver published the states before the silence later than half a period
    /// after their ticks, so our last two commands answered them a period late. By the contract those are
    /// missing commands to the driver, and it rightly applies its safe state two periods before the window
    /// measured from the last command sent.
    #[test]
    fn a_driver_late_before_the_silence_goes_safe_from_its_last_on_time_command_and_passes() {
        let silence = K0 + SILENCE_AT;
        for late_ticks in [1, 2, 3, 6] {
            let b = Behaviour {
                lag_ns: Box::new(move |k| if (silence - late_ticks..silence).contains(&k) { 650_000 } else { 80_000 }),
                ..Behaviour::on_time()
            };
            let (plan, rec) = session(&b);
            let last_sent = rec.commands.iter().rfind(|c| c.c.cycle < SILENCE_AT).unwrap();
            let late =
                rec.commands.iter().filter(|c| c.c.cycle < SILENCE_AT && c.c.t_publish_ns >= (c.c.answers_seq + 1) * T);
            assert_eq!(late.count() as u64, late_ticks - 1, "the scenario is not the one meant");
            let first_safe = rec.states.iter().find(|x| x.s.flags & state_flags::SAFE_APPLIED != 0).unwrap().s.seq;
            assert_eq!(first_safe + late_ticks - 1, last_sent.c.answers_seq + 2 + plan.watchdog);
            let (bad, text) = failed(&b);
            assert!(bad.is_empty(), "{late_ticks} late ticks:\n{text}");
        }
    }

    /// Seen on the VM: the driver stalled 9.4 ms in a tick, published that tick's state late, read its commands
    /// only after we had answered that state, and skipped the ticks it overran. It held, as the contract says.
    #[test]
    fn a_driver_stalled_in_a_tick_that_reads_after_our_answer_passes() {
        for read_ns in [20_000, 70_000] {
            let b = Behaviour {
                stall: Some((K0 + 700, 9_448_000)),
                read_delay_ns: Box::new(move |k| if k == K0 + 700 { read_ns } else { 20_000 }),
                ..Behaviour::on_time()
            };
            let (_, rec) = session(&b);
            assert!(rec.states.iter().all(|x| x.s.seq != K0 + 701), "ticks were not skipped");
            let (bad, text) = failed(&b);
            assert!(bad.is_empty(), "read {read_ns} ns after the stalled state:\n{text}");
        }
    }

    #[test]
    fn a_watchdog_one_period_short_or_long_fails_the_safe_state_clause_only() {
        for watchdog in [4, 6] {
            let b = Behaviour { watchdog, ..Behaviour::on_time() };
            let (bad, text) = failed(&b);
            assert_eq!(bad, [SAFE], "watchdog {watchdog}:\n{text}");
            assert!(text.contains("expected seq"), "{text}");
        }
        // Also when the driver is late before the silence (the window then starts earlier, not anywhere).
        let silence = K0 + SILENCE_AT;
        for watchdog in [4, 6] {
            let b = Behaviour {
                lag_ns: Box::new(move |k| if (silence - 3..silence).contains(&k) { 650_000 } else { 80_000 }),
                watchdog,
                ..Behaviour::on_time()
            };
            assert_eq!(failed(&b).0, [SAFE], "late, watchdog {watchdog}:\n{}", failed(&b).1);
        }
    }

    #[test]
    fn a_driver_that_flags_but_never_applies_the_safe_state_fails_that_clause_only() {
        let b = Behaviour { safe_state: false, ..Behaviour::on_time() };
        let (bad, text) = failed(&b);
        assert_eq!(bad, [SAFE], "{text}");
        assert!(text.contains("flagged SAFE_APPLIED but applied"), "{text}");
    }

    const HELD: &str = "previous command held when one is missing";

    /// The flake seen on the VM (seq 6896473), which this rule answers: our cycle woke late, answered the state
    /// before the late one at once, then the driver's newest state 24 us after the driver published it; the driver read
    /// its commands after that answer, so it took the command answering its current state as the newest (not
    /// on time there), drained it and held twice. The command answering the next state was on time and it
    /// latched that one: its report two ticks on shows it. The judge had taken the double hold for the other
    /// overtaking (the driver reading after our next command) and wanted a third hold.
    /// A session in which we wake late once: the state of tick j - 1 is answered after t_j (late), the state
    /// of j at once, 10 us after the driver published it; then back on our phase, one tick behind the script's
    /// numbering. Returns the behaviour (of a driver that holds or not) and j.
    fn late_answer(holds: bool) -> (Behaviour, u64) {
        let n0 = 200;
        let j = K0 + n0 + 1;
        let b = Behaviour {
            holds,
            our_cycle_ns: Box::new(move |n| match n {
                n if n < n0 => (K0 + n) * T + T / 2,
                n if n == n0 => j * T + 10_000,
                n if n == n0 + 1 => j * T + 90_000,
                n => (K0 + n - 1) * T + T / 2,
            }),
            ..Behaviour::on_time()
        };
        (b, j)
    }

    #[test]
    fn a_driver_that_read_our_late_answer_to_its_current_state_holds_then_latches_the_next_and_passes() {
        let (b, j) = late_answer(true);
        let (_, rec) = session(&b);
        let answering = |s: u64| rec.commands.iter().find(|c| c.c.answers_seq == s).unwrap();
        let applied = |s: u64| rec.states.iter().find(|x| x.s.seq == s).unwrap().s.applied_u_v;
        // The scenario meant: the answer to j - 1 late, the answer to j on time but published before the driver
        // read at tick j (80 + 20 us after t_j), the driver holding twice, then latching the answer to j + 1.
        assert!(answering(j - 1).c.t_publish_ns >= j * T);
        assert!(answering(j).c.t_publish_ns < j * T + 100_000);
        assert_eq!(applied(j + 1), applied(j));
        assert_eq!(applied(j + 2), applied(j));
        assert_eq!(applied(j + 3), answering(j + 1).c.u_v);
        let (bad, text) = failed(&b);
        assert!(bad.is_empty(), "{text}");
    }

    /// The held clause still fails a driver that applies 0 V instead of holding when no command came.
    #[test]
    fn a_driver_that_does_not_hold_fails_the_held_clause_only() {
        let (bad, text) = failed(&Behaviour { holds: false, ..Behaviour::on_time() });
        assert_eq!(bad, [HELD], "{text}");
        // Also when the late answer above is in the session (its missing hold then shows as a missed latch too).
        let (b, _) = late_answer(false);
        let (bad, text) = failed(&b);
        assert!(bad.contains(&HELD) && bad.iter().all(|c| [HELD, LATCH].contains(c)), "{text}");
    }

    /// A driver that, now and then, reads its commands only after our next one is out holds (the newest
    /// answers the wrong state): that is the contract's rule, and passes; one that always does fails.
    #[test]
    fn a_driver_reading_after_the_next_command_passes_now_and_then_and_fails_always() {
        let b = Behaviour {
            read_delay_ns: Box::new(|k| if k % 100 == 7 { 480_000 } else { 20_000 }),
            ..Behaviour::on_time()
        };
        let (bad, text) = failed(&b);
        assert!(bad.is_empty(), "{text}");
        assert!(text.contains("read by the driver only after the next command was out"), "{text}");

        let b = Behaviour { read_delay_ns: Box::new(|_| 480_000), ..Behaviour::on_time() };
        let (bad, text) = failed(&b);
        assert!(bad.contains(&LATCH), "{text}");
    }
}
