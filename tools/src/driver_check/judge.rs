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
const NAN_AT: u64 = 400;
const INF_AT: u64 = 450;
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
            NAN_AT => Action::NaN,
            INF_AT => Action::Inf,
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
/// ran on time, after an on-time one: rt/src/watchdog.rs).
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

    // 1. Frozen until the first command.
    {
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
        out.push(clause("frozen until the first command", pass, ev));
    }

    // 2. One state per tick with seq + 1 (a jump is a driver stall only if its stamps moved as far).
    let mut dup_or_bad: BTreeSet<u64> = BTreeSet::new();
    {
        let mut bad = Vec::new();
        let mut excused = 0;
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
            format!("{} bad steps, e.g. {}", dup_or_bad.len() / 2, bad.join("; "))
        };
        out.push(clause("one state per tick, seq + 1", bad.is_empty(), ev));
    }

    // 3. Stamps monotonic and on the grid: sampled at or after t_seq, and (median) within its period.
    {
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
        for x in &session {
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
        let pct = |q: f64| {
            lags.get(((lags.len() as f64 * q) as usize).min(lags.len().saturating_sub(1))).copied().unwrap_or(0)
        };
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
        out.push(clause("stamps monotonic, on the grid", bad.is_empty(), ev));
    }

    // The latch model.
    let by_answer: BTreeMap<u64, &SentCommand> = rec.commands.iter().map(|c| (c.c.answers_seq, c)).collect();
    let mut count: BTreeMap<u64, usize> = BTreeMap::new();
    for x in &session {
        *count.entry(x.s.seq).or_default() += 1;
    }
    let state_of: BTreeMap<u64, &SeenState> = session.iter().map(|x| (x.s.seq, *x)).collect();
    let on_time = |c: &SentCommand| c.c.t_publish_ns < (c.c.answers_seq + 1).saturating_mul(t);
    let finite = |c: &SentCommand| c.c.u_v.iter().all(|v| v.is_finite());

    #[derive(Default)]
    struct Tally {
        evaluated: usize,
        bad: Vec<String>,
        failures: usize,
    }
    let (mut latched, mut held, mut hostile) = (Tally::default(), Tally::default(), Tally::default());
    let mut skipped = 0usize;
    let mut hold_u = [0.0f64; 2];
    let first_running = session.iter().find(|x| x.s.flags & state_flags::FROZEN == 0).map(|x| x.s.seq);
    let last = state_of.keys().next_back().copied().unwrap_or(0);
    for m in first_running.map_or(1, |f| f.max(2))..=last {
        if first_running.is_none() {
            break;
        }
        // The command answering m - 2 is what the driver latches at tick m - 1 and reports applied in state m.
        let j = m - 2;
        let cmd = by_answer.get(&j).copied().filter(|_| j + 1 >= first_running.unwrap_or(0));
        let mut category = 'h';
        if let Some(c) = cmd {
            if on_time(c) && finite(c) {
                hold_u = c.c.u_v;
                category = 'l';
            } else if !finite(c) {
                category = 'x';
            }
        }
        let Some(x) = state_of.get(&m).copied() else { continue };
        let prev = state_of.get(&(m - 1)).copied();
        // Unjudgeable: a repeated or bad seq around it, its predecessor unseen, or a driver that read its
        // commands at tick m-1 only after our next command was out (it then sees that one as the newest).
        let ambiguous = count[&m] > 1
            || dup_or_bad.contains(&m)
            || dup_or_bad.contains(&(m - 1))
            || prev.is_none()
            || prev.zip(by_answer.get(&(m - 1))).is_some_and(|(p, next)| p.s.t_sample_ns >= next.c.t_publish_ns);
        if x.s.flags & state_flags::SAFE_APPLIED != 0 {
            continue;
        }
        if ambiguous {
            skipped += 1;
            continue;
        }
        let tally = match category {
            'l' => &mut latched,
            'x' => &mut hostile,
            _ => &mut held,
        };
        tally.evaluated += 1;
        let got = x.s.applied_u_v;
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
    out.push(verdict(
        "command latched at the next tick",
        &latched,
        100,
        "applied exactly the command answering seq - 2",
    ));
    let need_held = if plan.watchdog > 1 { 1 } else { 0 };
    out.push(verdict(
        "previous command held when one is missing",
        &held,
        need_held,
        "without a command held the previous one",
    ));
    out.push(verdict(
        "NaN/Inf commands rejected",
        &hostile,
        2,
        "after a NaN or Inf command applied finite, held voltages",
    ));

    // 7. Safe state after the watchdog window.
    {
        let last_before = rec.commands.iter().rfind(|c| c.c.cycle < plan.silence_start && c.action == Action::Normal);
        let ev_pass;
        if let Some(lb) = last_before {
            let p = lb.c.answers_seq;
            let due = p + 2 + plan.watchdog;
            let safe_u = if plan.safe_zero { [0.0; 2] } else { lb.c.u_v };
            let first_safe = session.iter().find(|x| x.s.seq > p + 1 && x.s.flags & state_flags::SAFE_APPLIED != 0);
            let after_safe: Vec<&&SeenState> =
                session.iter().filter(|x| x.s.flags & state_flags::SAFE_APPLIED != 0 && x.s.seq > p + 1).collect();
            let wrong = after_safe.iter().find(|x| x.s.applied_u_v != safe_u);
            ev_pass = match first_safe {
                None => (
                    false,
                    format!(
                        "no state flagged SAFE_APPLIED after the last command (answering seq {p}); expected from seq {due}"
                    ),
                ),
                Some(f) if f.s.seq + 1 < due || f.s.seq > due + 1 + excused_ticks(&session, p + 1, f.s.seq, t) => (
                    false,
                    format!(
                        "first SAFE_APPLIED state is seq {}, expected seq {due} (last command answered seq {p}, plant.watchdog_periods = {})",
                        f.s.seq, plan.watchdog
                    ),
                ),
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
                        "last command answered seq {p}; seq {} onwards SAFE_APPLIED with {} applied ({} states)",
                        f.s.seq,
                        v2(safe_u),
                        after_safe.len()
                    ),
                ),
            };
        } else {
            ev_pass = (false, "no command was sent before the silence".to_string());
        }
        out.push(clause("safe state after the watchdog window", ev_pass.0, ev_pass.1));
    }

    // 8. END_OF_RUN ends it.
    {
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
        out.push(clause("END_OF_RUN ends it", pass, ev));
    }
    out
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
