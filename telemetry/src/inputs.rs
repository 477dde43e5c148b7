//! `inputs.bin`: what the controller's law consumed each cycle, complete enough to recompute every command
//! (`turret replay`). A versioned header, then fixed-size little-endian records, each with its own CRC-32, so
//! a damaged file is named by record index and a truncated one by its length. Layout: docs/input-record.md.
//!
//! Cycle records are `Copy` and pointer-free: the RT thread fills one per cycle into the same ring as the
//! trace row, and the writer thread encodes it. A change record holds the text of a live change set; it is
//! written before the first cycle record that names its id.
//!
//! With rotation (`run.trace_rotate_kib` / `_s`, the trace's keys) the record is written as segments
//! `inputs-000000.bin`, ... ([`InputsFile`]), cut at the trace's segment boundaries, each a whole file of its
//! own (header with its first cycle, the configuration, the live changes applied before it), and
//! `run.trace_keep_segments` deletes the oldest; [`read_run_inputs`] reads them back as one record.

use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// The file's first 8 bytes (docs/input-record.md).
pub const MAGIC: [u8; 8] = *b"TURRETIN";
/// The record layout version written (3: the header holds the file's first cycle, so a segment of a rotated
/// record starts past 0).
pub const VERSION: u32 = 4;
/// Version 1 lacks the watchdog bits of [`input`]; its runs counted every stale period, which is what a
/// version-2 record with those bits clear means, so it is read as well.
pub const OLDEST_READABLE: u32 = 1;
/// Bytes of the header.
pub const HEADER_SIZE: usize = 64;
/// Bytes of every record after it (CRC-32 in the last 4).
pub const RECORD_SIZE: usize = 160;
/// Bytes of change text per change record.
pub const CHANGE_CHUNK: usize = 132;

/// Record kind: one control cycle ([`CycleRecord`]).
pub const KIND_CYCLE: u8 = 1;
/// Record kind: a chunk of a change set's text ([`ChangeText`]).
pub const KIND_CHANGE: u8 = 2;
/// The effective configuration of the run (`Config::to_toml_string`), written once after the header, so
/// replay can name the keys in which a run directory's config.toml differs from what was run.
pub const KIND_CONFIG: u8 = 3;
/// Record kind 4 (version 4): who asked for a live change and what became of it, applied or refused.
pub const KIND_REQUEST: u8 = 4;
/// Bytes of a request record's text (a refusal's reason, cut at a character boundary).
pub const REQUEST_TEXT: usize = 116;

/// What arrived for a cycle.
pub mod input {
    /// No new state: a stale cycle (or a watchdog period).
    pub const NONE: u8 = 0;
    /// A new state; the cycle's own rules (sequence, law checks) decide what happens to it.
    pub const STATE: u8 = 1;
    /// A new state stamped after the instant the controller polled: refused on a clock the replay does not
    /// have, so the verdict is recorded as an input.
    pub const FUTURE_STATE: u8 = 2;
    /// A new state the plant flagged DIVERGED (its last finite state): answered with the safe command, the law
    /// not run, and the run ends.
    pub const DIVERGED_STATE: u8 = 3;
    /// The low bits hold the kind above; the high bits are the watchdog's other two inputs (version 2).
    pub const KIND_MASK: u8 = 0x0f;
    /// The controller's own period was late or skipped, so it is no evidence of the plant's silence.
    pub const OWNER_LATE: u8 = 0x40;
    /// The death watcher reported the plant's process gone this cycle.
    pub const PEER_DEAD: u8 = 0x80;
}

/// What the cycle did with its state: the one verdict type of the controller's cycle, `turret replay` and
/// `turret sim`. [`Verdict::code`] is its byte in inputs.bin (docs/input-record.md); [`verdict`] names the codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Verdict {
    /// The law ran on the state and its command was published.
    LawOk = 0,
    /// Rejected: the state holds NaN/Inf.
    NonFiniteMeasurement = 1,
    /// Rejected: an angle out of range.
    AngleOutOfRange = 2,
    /// Rejected: a rate out of range.
    RateOutOfRange = 3,
    /// The law's command was not finite: withheld, the safe command published.
    NonFiniteCommand = 4,
    /// Rejected: a sequence number not newer than the last one.
    OldSeq = 5,
    /// Rejected: stamped after the instant the controller polled.
    FutureStamp = 6,
    /// No new state (a stale cycle).
    NoState = 7,
    /// The plant diverged (a state flagged DIVERGED): the safe command published, the law not run.
    PlantDiverged = 8,
}

impl Verdict {
    /// Every verdict, in the order of their codes.
    pub const ALL: [Verdict; 9] = [
        Verdict::LawOk,
        Verdict::NonFiniteMeasurement,
        Verdict::AngleOutOfRange,
        Verdict::RateOutOfRange,
        Verdict::NonFiniteCommand,
        Verdict::OldSeq,
        Verdict::FutureStamp,
        Verdict::NoState,
        Verdict::PlantDiverged,
    ];

    /// Its byte in inputs.bin.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The verdict of inputs.bin byte `code`, None for a code no cycle writes.
    pub fn from_code(code: u8) -> Option<Verdict> {
        Verdict::ALL.get(usize::from(code)).copied()
    }

    /// The verdict in words, for replay's reports.
    pub const fn name(self) -> &'static str {
        match self {
            Verdict::LawOk => "law ok",
            Verdict::NonFiniteMeasurement => "rejected: NaN/Inf",
            Verdict::AngleOutOfRange => "rejected: angle out of range",
            Verdict::RateOutOfRange => "rejected: rate out of range",
            Verdict::NonFiniteCommand => "non-finite command withheld",
            Verdict::OldSeq => "rejected: old sequence number",
            Verdict::FutureStamp => "rejected: future stamp",
            Verdict::NoState => "no state",
            Verdict::PlantDiverged => "plant diverged: safe command",
        }
    }
}

/// The verdicts' codes in inputs.bin ([`Verdict::code`]), as a [`CycleRecord`] holds them.
pub mod verdict {
    use super::Verdict;
    /// [`Verdict::LawOk`].
    pub const LAW_OK: u8 = Verdict::LawOk.code();
    /// [`Verdict::NonFiniteMeasurement`].
    pub const NON_FINITE_MEASUREMENT: u8 = Verdict::NonFiniteMeasurement.code();
    /// [`Verdict::AngleOutOfRange`].
    pub const ANGLE_OUT_OF_RANGE: u8 = Verdict::AngleOutOfRange.code();
    /// [`Verdict::RateOutOfRange`].
    pub const RATE_OUT_OF_RANGE: u8 = Verdict::RateOutOfRange.code();
    /// [`Verdict::NonFiniteCommand`].
    pub const NON_FINITE_COMMAND: u8 = Verdict::NonFiniteCommand.code();
    /// [`Verdict::OldSeq`].
    pub const OLD_SEQ: u8 = Verdict::OldSeq.code();
    /// [`Verdict::FutureStamp`].
    pub const FUTURE_STAMP: u8 = Verdict::FutureStamp.code();
    /// [`Verdict::NoState`].
    pub const NO_STATE: u8 = Verdict::NoState.code();
    /// [`Verdict::PlantDiverged`].
    pub const PLANT_DIVERGED: u8 = Verdict::PlantDiverged.code();

    /// Verdict code `v` in words, for replay's reports (`unknown verdict` for a code no cycle writes).
    pub fn name(v: u8) -> &'static str {
        Verdict::from_code(v).map_or("unknown verdict", Verdict::name)
    }
}

/// One control cycle: its inputs (the state's measurement and sequence number, alpha-hat at the start, the
/// changes applied at its boundary) and its outputs (verdict, command, alpha-hat at the end, flags).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleRecord {
    /// Controller cycle index.
    pub cycle: u64,
    /// [`input`] kind.
    pub input: u8,
    /// The cycle's [`Verdict`], by its code ([`verdict`]; a damaged file may hold another).
    pub verdict: u8,
    /// Trace [`crate::flags`] of the cycle.
    pub flags: u32,
    /// Sequence number of the state (0 without one).
    pub seq: u64,
    /// Id of the live change set applied at the start of this cycle, 0 for none.
    pub change_id: u32,
    /// 1 + index of the configuration's scheduled change set applied at the start of this cycle, 0 for none.
    pub schedule_set: u32,
    /// t_s, theta_rad[2], theta_dot_rad_s[2], theta_bar_rad[2], theta_bar_dot_rad_s[2],
    /// theta_bar_ddot_rad_s2[2] of the state (zeros without one).
    pub measurement: [f64; 11],
    /// alpha-hat before the cycle's update (dimensionless).
    pub alpha_hat_start: f64,
    /// The command of the cycle (published, or held by the plant on a stale cycle).
    pub u_v: [f64; 2],
    /// alpha-hat after it.
    pub alpha_hat_end: f64,
}

/// The text of a live change set (one `key = value` per line) and the cycle it took effect at.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChangeText {
    /// The change set's id (the cycle records' `change_id`).
    pub change_id: u32,
    /// The cycle at whose start it took effect.
    pub cycle: u64,
    /// One `key = value` per line.
    pub text: String,
}

/// What became of a live change request (kind-4 record, byte 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestOutcome {
    /// Applied at `cycle` as change set `change_id` (its text is the kind-2 records of that id).
    Applied = 1,
    /// Refused: nothing changed; `reason` says why (not authorized, not a live key, ...).
    Refused = 2,
}

/// A live change request's requester and outcome: the process that sent it as it claimed (pid, uid) and
/// what /proc said of that process when the controller checked (docs/authorization.md).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RequestRecord {
    /// Applied or refused.
    pub outcome: RequestOutcome,
    /// Applied: the cycle it took effect at; refused: the cycle the controller had reached.
    pub cycle: u64,
    /// The change set's id when applied, 0 when refused.
    pub change_id: u32,
    /// The pid the request claimed.
    pub pid: u32,
    /// The effective uid the request claimed.
    pub uid: u32,
    /// The effective uid /proc/PID gave, None when it could not be read (no such process, hidden).
    pub os_uid: Option<u32>,
    /// The process's parent as /proc gave it, None when not read.
    pub os_ppid: Option<u32>,
    /// The refusal's reason, at most [`REQUEST_TEXT`] bytes (the status's event has it whole).
    pub reason: String,
}

impl RequestRecord {
    fn encode(&self) -> [u8; RECORD_SIZE] {
        let mut b = [0u8; RECORD_SIZE];
        b[0] = KIND_REQUEST;
        b[1] = self.outcome as u8;
        let mut n = self.reason.len().min(REQUEST_TEXT);
        while !self.reason.is_char_boundary(n) {
            n -= 1;
        }
        put_u32(&mut b, 4, n as u32);
        put_u64(&mut b, 8, self.cycle);
        put_u32(&mut b, 16, self.change_id);
        put_u32(&mut b, 20, self.pid);
        put_u32(&mut b, 24, self.uid);
        put_u32(&mut b, 28, self.os_uid.unwrap_or(u32::MAX));
        put_u32(&mut b, 32, self.os_ppid.unwrap_or(0));
        b[40..40 + n].copy_from_slice(&self.reason.as_bytes()[..n]);
        seal(&mut b);
        b
    }

    fn decode(b: &[u8]) -> Result<RequestRecord, String> {
        let outcome = match b[1] {
            1 => RequestOutcome::Applied,
            2 => RequestOutcome::Refused,
            o => return Err(format!("request record outcome {o} (1 applied, 2 refused)")),
        };
        let n = get_u32(b, 4) as usize;
        if n > REQUEST_TEXT {
            return Err(format!("request record text length {n} > {REQUEST_TEXT}"));
        }
        let reason = std::str::from_utf8(&b[40..40 + n]).map_err(|_| "request record text is not UTF-8")?;
        let os_uid = get_u32(b, 28);
        let os_ppid = get_u32(b, 32);
        Ok(RequestRecord {
            outcome,
            cycle: get_u64(b, 8),
            change_id: get_u32(b, 16),
            pid: get_u32(b, 20),
            uid: get_u32(b, 24),
            os_uid: (os_uid != u32::MAX).then_some(os_uid),
            os_ppid: (os_ppid != 0).then_some(os_ppid),
            reason: reason.to_string(),
        })
    }
}

/// The header of an input record file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// The layout version it was written with.
    pub version: u32,
    /// The control period T of the run, ns.
    pub period_ns: u64,
    /// Who wrote it: `sim`, `run`, `lockstep`.
    pub source: String,
    /// The first cycle of the file: 0, or where a segment of a rotated record starts (version 3; 0 before).
    pub first_cycle: u64,
}

/// A damaged or unreadable input record file, named by what and where.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputsError {
    /// Record index (0 = the first after the header); None for the header or the file as a whole.
    pub record: Option<u64>,
    /// What is wrong, in words.
    pub what: String,
}

impl std::fmt::Display for InputsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.record {
            Some(r) => {
                write!(f, "record {r} (byte offset {}): {}", HEADER_SIZE as u64 + r * RECORD_SIZE as u64, self.what)
            }
            None => write!(f, "header: {}", self.what),
        }
    }
}

impl std::error::Error for InputsError {}

fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn put_f64(b: &mut [u8], at: usize, v: f64) {
    put_u64(b, at, v.to_bits());
}
fn get_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}
fn get_u64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}
fn get_f64(b: &[u8], at: usize) -> f64 {
    f64::from_bits(get_u64(b, at))
}

fn seal(b: &mut [u8]) {
    let n = b.len() - 4;
    let crc = crc32fast::hash(&b[..n]);
    put_u32(b, n, crc);
}

fn sealed(b: &[u8]) -> bool {
    let n = b.len() - 4;
    crc32fast::hash(&b[..n]) == get_u32(b, n)
}

impl CycleRecord {
    /// The record as its fixed bytes, CRC-sealed (docs/input-record.md).
    pub fn encode(&self) -> [u8; RECORD_SIZE] {
        let mut b = [0u8; RECORD_SIZE];
        b[0] = KIND_CYCLE;
        b[1] = self.input;
        b[2] = self.verdict;
        put_u32(&mut b, 4, self.flags);
        put_u64(&mut b, 8, self.cycle);
        put_u64(&mut b, 16, self.seq);
        put_u32(&mut b, 24, self.change_id);
        put_u32(&mut b, 28, self.schedule_set);
        for (i, v) in self.measurement.iter().enumerate() {
            put_f64(&mut b, 32 + 8 * i, *v);
        }
        put_f64(&mut b, 120, self.alpha_hat_start);
        put_f64(&mut b, 128, self.u_v[0]);
        put_f64(&mut b, 136, self.u_v[1]);
        put_f64(&mut b, 144, self.alpha_hat_end);
        seal(&mut b);
        b
    }

    fn decode(b: &[u8]) -> CycleRecord {
        let mut measurement = [0.0; 11];
        for (i, v) in measurement.iter_mut().enumerate() {
            *v = get_f64(b, 32 + 8 * i);
        }
        CycleRecord {
            cycle: get_u64(b, 8),
            input: b[1],
            verdict: b[2],
            flags: get_u32(b, 4),
            seq: get_u64(b, 16),
            change_id: get_u32(b, 24),
            schedule_set: get_u32(b, 28),
            measurement,
            alpha_hat_start: get_f64(b, 120),
            u_v: [get_f64(b, 128), get_f64(b, 136)],
            alpha_hat_end: get_f64(b, 144),
        }
    }
}

/// Writes the header, then records as they come (buffer `W` yourself).
#[derive(Debug)]
pub struct InputsWriter<W: Write> {
    out: W,
    records: u64,
}

impl<W: Write> InputsWriter<W> {
    /// Writes the header of a run with period `period_ns` written by `source` (`sim`, `run`, `lockstep`).
    pub fn new(out: W, period_ns: u64, source: &str) -> io::Result<Self> {
        Self::starting_at(out, period_ns, source, 0)
    }

    /// The header of a file whose first cycle record is `first_cycle` (a later segment of a rotated record).
    pub fn starting_at(mut out: W, period_ns: u64, source: &str, first_cycle: u64) -> io::Result<Self> {
        let mut h = [0u8; HEADER_SIZE];
        h[..8].copy_from_slice(&MAGIC);
        put_u32(&mut h, 8, VERSION);
        put_u32(&mut h, 12, RECORD_SIZE as u32);
        put_u64(&mut h, 16, period_ns);
        put_u64(&mut h, 24, first_cycle);
        let src = source.as_bytes();
        let n = src.len().min(28);
        h[32..32 + n].copy_from_slice(&src[..n]);
        seal(&mut h);
        out.write_all(&h)?;
        Ok(InputsWriter { out, records: 0 })
    }

    /// One cycle's record.
    pub fn cycle(&mut self, r: &CycleRecord) -> io::Result<()> {
        self.records += 1;
        self.out.write_all(&r.encode())
    }

    /// A change set's text, in as many records as it needs.
    pub fn change(&mut self, c: &ChangeText) -> io::Result<()> {
        self.text(KIND_CHANGE, c)
    }

    /// A live change request's requester and outcome (after the applied set's kind-2 records).
    pub fn request(&mut self, r: &RequestRecord) -> io::Result<()> {
        self.records += 1;
        self.out.write_all(&r.encode())
    }

    /// The run's effective configuration (once, before the first cycle).
    pub fn config(&mut self, toml: &str) -> io::Result<()> {
        self.text(KIND_CONFIG, &ChangeText { change_id: 0, cycle: 0, text: toml.to_string() })
    }

    fn text(&mut self, kind: u8, c: &ChangeText) -> io::Result<()> {
        let bytes = c.text.as_bytes();
        let chunks: Vec<&[u8]> = if bytes.is_empty() { vec![&[][..]] } else { bytes.chunks(CHANGE_CHUNK).collect() };
        let n = chunks.len() as u16;
        for (i, chunk) in chunks.iter().enumerate() {
            let mut b = [0u8; RECORD_SIZE];
            b[0] = kind;
            put_u32(&mut b, 4, chunk.len() as u32);
            put_u64(&mut b, 8, c.cycle);
            put_u32(&mut b, 16, c.change_id);
            b[20..22].copy_from_slice(&(i as u16).to_le_bytes());
            b[22..24].copy_from_slice(&n.to_le_bytes());
            b[24..24 + chunk.len()].copy_from_slice(chunk);
            seal(&mut b);
            self.records += 1;
            self.out.write_all(&b)?;
        }
        Ok(())
    }

    /// Flushes `W`.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Records written after the header.
    pub fn records(&self) -> u64 {
        self.records
    }
}

/// A whole input record file, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Inputs {
    /// The file's header.
    pub header: Header,
    /// Its cycle records, in order.
    pub cycles: Vec<CycleRecord>,
    /// Its change sets' texts, reassembled.
    pub changes: Vec<ChangeText>,
    /// Its live change requests, applied and refused, in the order written (version 4).
    pub requests: Vec<RequestRecord>,
    /// The configuration the run was started with, as recorded.
    pub config: Option<String>,
    /// Record index of each cycle record (for naming it).
    pub cycle_record_index: Vec<u64>,
}

/// Decodes and checks a file: magic, version, record size, every CRC, change chunks in order, cycles
/// consecutive from the header's first cycle (a gap means lost records: replay cannot recompute past it).
pub fn read_inputs(bytes: &[u8]) -> Result<Inputs, InputsError> {
    let head = |what: String| InputsError { record: None, what };
    if bytes.len() < HEADER_SIZE {
        return Err(head(format!("file is {} bytes, shorter than the {HEADER_SIZE}-byte header", bytes.len())));
    }
    let h = &bytes[..HEADER_SIZE];
    if h[..8] != MAGIC {
        return Err(head("bad magic: damaged, or not an input record file".into()));
    }
    if !sealed(h) {
        return Err(head("CRC mismatch: the header is damaged".into()));
    }
    let version = get_u32(h, 8);
    if !(OLDEST_READABLE..=VERSION).contains(&version) {
        return Err(head(format!("version {version}, this build reads versions {OLDEST_READABLE} to {VERSION}")));
    }
    let size = get_u32(h, 12) as usize;
    if size != RECORD_SIZE {
        return Err(head(format!("record size {size}, expected {RECORD_SIZE}")));
    }
    let source = String::from_utf8_lossy(&h[32..60]).trim_end_matches('\0').to_string();
    // Versions 1 and 2 kept these bytes 0: their files start at cycle 0.
    let first_cycle = if version >= 3 { get_u64(h, 24) } else { 0 };
    let header = Header { version, period_ns: get_u64(h, 16), source, first_cycle };
    let body = &bytes[HEADER_SIZE..];
    if !body.len().is_multiple_of(RECORD_SIZE) {
        return Err(InputsError {
            record: Some((body.len() / RECORD_SIZE) as u64),
            what: format!("truncated: {} trailing bytes of a {RECORD_SIZE}-byte record", body.len() % RECORD_SIZE),
        });
    }
    let mut out = Inputs {
        header,
        cycles: Vec::new(),
        changes: Vec::new(),
        requests: Vec::new(),
        config: None,
        cycle_record_index: Vec::new(),
    };
    let mut partial: Option<(u8, ChangeText, u16, u16, Vec<u8>)> = None;
    for (i, b) in body.chunks(RECORD_SIZE).enumerate() {
        let bad = |what: String| InputsError { record: Some(i as u64), what };
        if !sealed(b) {
            return Err(bad("CRC mismatch: the record is damaged".into()));
        }
        match b[0] {
            KIND_CYCLE => {
                if partial.is_some() {
                    return Err(bad("a change record set is incomplete before this cycle record".into()));
                }
                let r = CycleRecord::decode(b);
                let expected = out.header.first_cycle + out.cycles.len() as u64;
                if r.cycle != expected {
                    return Err(bad(format!(
                        "cycle {} where cycle {expected} was due: records were lost, replay cannot go past them",
                        r.cycle
                    )));
                }
                out.cycles.push(r);
                out.cycle_record_index.push(i as u64);
            }
            kind @ (KIND_CHANGE | KIND_CONFIG) => {
                let len = get_u32(b, 4) as usize;
                if len > CHANGE_CHUNK {
                    return Err(bad(format!("change chunk length {len} > {CHANGE_CHUNK}")));
                }
                let id = get_u32(b, 16);
                let chunk = u16::from_le_bytes([b[20], b[21]]);
                let n = u16::from_le_bytes([b[22], b[23]]);
                let (k, mut c, next, total, mut text) = match partial.take() {
                    Some(p) => p,
                    None => {
                        let c = ChangeText { change_id: id, cycle: get_u64(b, 8), text: String::new() };
                        (kind, c, 0, n, Vec::new())
                    }
                };
                if k != kind || c.change_id != id || chunk != next || n != total || chunk >= n {
                    return Err(bad(format!("text record {id} chunk {chunk}/{n} out of order")));
                }
                text.extend_from_slice(&b[24..24 + len]);
                if chunk + 1 == n {
                    c.text = String::from_utf8(text).map_err(|_| bad("text record is not UTF-8".into()))?;
                    if kind == KIND_CONFIG {
                        out.config = Some(c.text);
                    } else {
                        out.changes.push(c);
                    }
                } else {
                    partial = Some((k, c, next + 1, total, text));
                }
            }
            KIND_REQUEST if out.header.version >= 4 => {
                if partial.is_some() {
                    return Err(bad("a change record set is incomplete before this request record".into()));
                }
                out.requests.push(RequestRecord::decode(b).map_err(bad)?);
            }
            k => return Err(bad(format!("unknown record kind {k}"))),
        }
    }
    if partial.is_some() {
        return Err(InputsError {
            record: Some((body.len() / RECORD_SIZE) as u64),
            what: "the file ends inside a change record set".into(),
        });
    }
    Ok(out)
}

/// Records of `c`'s text (at least one, for an empty text).
fn text_records(c: &ChangeText) -> u64 {
    c.text.len().div_ceil(CHANGE_CHUNK).max(1) as u64
}

/// A run's input record on disk: one `inputs.bin`, or with rotation (the trace's keys, [`crate::TraceOptions`])
/// segments `inputs-000000.bin`, ... beside it. Every segment is a whole input file: its header names its first
/// cycle, then the run's configuration, the text of every live change applied before that cycle (so the file
/// says which settings were in force), then its own records. The segments are cut where the caller says
/// ([`start_segment`](Self::start_segment): at the trace's cuts) or where this file's own bound is due
/// ([`due`](Self::due)); `keep_segments` deletes the oldest as a new one starts.
#[derive(Debug)]
pub struct InputsFile {
    path: PathBuf,
    period_ns: u64,
    source: String,
    config: String,
    opts: crate::TraceOptions,
    w: InputsWriter<io::BufWriter<std::fs::File>>,
    index: u64,
    cycles_in_segment: u64,
    /// The `rotate_s` span of the current segment's cycles.
    span: Option<i64>,
    /// The live changes applied so far (rotated records only: each new segment repeats them).
    applied: Vec<ChangeText>,
}

impl InputsFile {
    /// The record of a run at `path` (`<run dir>/inputs.bin`), its header and configuration written. An earlier
    /// record there, in either layout, is removed first.
    pub fn create(
        path: &Path,
        period_ns: u64,
        source: &str,
        config_toml: &str,
        opts: crate::TraceOptions,
    ) -> io::Result<Self> {
        crate::segments::remove_trace(path)?;
        let first = if opts.rotates() { crate::segments::segment_path(path, 0) } else { path.to_path_buf() };
        let w = Self::open(&first, period_ns, source, 0, config_toml, &[])?;
        Ok(InputsFile {
            path: path.to_path_buf(),
            period_ns,
            source: source.to_string(),
            config: config_toml.to_string(),
            opts,
            w,
            index: 0,
            cycles_in_segment: 0,
            span: None,
            applied: Vec::new(),
        })
    }

    fn open(
        p: &Path,
        period_ns: u64,
        source: &str,
        first_cycle: u64,
        config: &str,
        applied: &[ChangeText],
    ) -> io::Result<InputsWriter<io::BufWriter<std::fs::File>>> {
        let named = |e: io::Error| io::Error::new(e.kind(), format!("{}: {e}", p.display()));
        let f = std::fs::File::create(p).map_err(named)?;
        let mut w =
            InputsWriter::starting_at(io::BufWriter::with_capacity(1 << 16, f), period_ns, source, first_cycle)?;
        w.config(config)?;
        for c in applied {
            w.change(c)?;
        }
        Ok(w)
    }

    /// Whether the record is written as segments.
    pub fn rotates(&self) -> bool {
        self.opts.rotates()
    }

    /// The index of the segment being written (0 without rotation).
    pub fn index(&self) -> u64 {
        self.index
    }

    fn span_of(&self, t_s: f64) -> Option<i64> {
        // As the trace's: model time, a saturating cast (a NaN time stays in its span).
        (self.opts.rotate_s > 0.0).then(|| (t_s / self.opts.rotate_s).floor() as i64)
    }

    /// Whether the next cycle (model time `t_s`, with `change`'s text before it) must start a new segment: the
    /// current one would grow past `rotate_bytes`, or `t_s` is in a new `rotate_s` span. A segment holds at
    /// least one cycle.
    pub fn due(&self, t_s: f64, change: Option<&ChangeText>) -> bool {
        if !self.opts.rotates() || self.cycles_in_segment == 0 {
            return false;
        }
        let records = 1 + change.map_or(0, text_records);
        let bytes = HEADER_SIZE as u64 + (self.w.records() + records) * RECORD_SIZE as u64;
        let too_big = self.opts.rotate_bytes > 0 && bytes > self.opts.rotate_bytes;
        let new_span = self.span.is_some() && self.span_of(t_s) != self.span;
        too_big || new_span
    }

    /// Closes the current segment (flushed whole) and starts segment `index` at cycle `first_cycle`, deleting
    /// the one that falls out of the `keep_segments` newest. On an error the record is to be given up.
    pub fn start_segment(&mut self, index: u64, first_cycle: u64) -> io::Result<()> {
        self.w.flush()?;
        let p = crate::segments::segment_path(&self.path, index);
        let w = Self::open(&p, self.period_ns, &self.source, first_cycle, &self.config, &self.applied)?;
        // The old segment was flushed above: dropping its writer only closes the file.
        drop(std::mem::replace(&mut self.w, w));
        let previous = std::mem::replace(&mut self.index, index);
        self.cycles_in_segment = 0;
        crate::segments::delete_beyond_keep(&self.path, previous, index, self.opts.keep_segments)
    }

    /// The segment the next cycle starts, if it starts one: the trace's current segment index when the trace
    /// was cut past this record's (its own bound, or `own_due` forced it), else the next one when `own_due`
    /// (no trace to follow).
    pub fn cut_to(&self, own_due: bool, trace_index: Option<u64>) -> Option<u64> {
        match trace_index {
            Some(t) if t > self.index => Some(t),
            _ if own_due => Some(self.index + 1),
            _ => None,
        }
    }

    /// A live change set's text (before the first cycle record naming it).
    pub fn change(&mut self, c: &ChangeText) -> io::Result<()> {
        if self.opts.rotates() {
            self.applied.push(c.clone());
        }
        self.w.change(c)
    }

    /// A live change request's requester and outcome (not repeated in later segments: it is a past event,
    /// not a setting in force).
    pub fn request(&mut self, r: &RequestRecord) -> io::Result<()> {
        self.w.request(r)
    }

    /// One cycle's record; `t_s` is its model time (the trace row's), for `rotate_s`.
    pub fn cycle(&mut self, r: &CycleRecord, t_s: f64) -> io::Result<()> {
        self.cycles_in_segment += 1;
        self.span = self.span_of(t_s);
        self.w.cycle(r)
    }

    /// Writes out the buffered records.
    pub fn flush(&mut self) -> io::Result<()> {
        self.w.flush()
    }
}

/// One file of a run's record as read: its name, first cycle and number of cycles.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputsSpan {
    /// `inputs.bin` or `inputs-000003.bin`.
    pub name: String,
    /// Its first cycle.
    pub first_cycle: u64,
    /// Its cycle records.
    pub cycles: u64,
}

/// Why a run's record cannot be read as one from cycle 0.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunInputsError {
    /// Neither `inputs.bin` nor a segment of it is there.
    NotFound,
    /// A file cannot be read.
    Unreadable {
        /// Its name.
        file: String,
        /// The error in words.
        what: String,
    },
    /// A file is damaged ([`read_inputs`]'s error).
    Damaged {
        /// Its name.
        file: String,
        /// What and where.
        error: InputsError,
    },
    /// Cycles `from..=to` are in no file.
    Missing {
        /// First cycle missing.
        from: u64,
        /// Last cycle missing.
        to: u64,
        /// Indices of the segments gone (first, last).
        segments: (u64, u64),
        /// They were the first ones, as `run.trace_keep_segments` deletes them (else a hole between two left).
        oldest: bool,
        /// The file found after them.
        first_left: String,
    },
}

impl std::fmt::Display for RunInputsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunInputsError::NotFound => write!(f, "no inputs.bin and no inputs-NNNNNN.bin segment"),
            RunInputsError::Unreadable { file, what } => write!(f, "{file}: cannot read: {what}"),
            RunInputsError::Damaged { file, error } => write!(f, "{file}: {error}"),
            RunInputsError::Missing { from, to, segments: (a, b), oldest, first_left } => {
                let segs = if a == b { format!("segment {a:06}") } else { format!("segments {a:06} to {b:06}") };
                if *oldest {
                    write!(
                        f,
                        "the record of cycles {from} to {to} is missing: its {segs} (inputs-*.bin) were deleted as \
                         the oldest (run.trace_keep_segments); the first left, {first_left}, starts at cycle {}",
                        to + 1
                    )
                } else {
                    write!(f, "the record of cycles {from} to {to} is missing: {segs} not found before {first_left}")
                }
            }
        }
    }
}

impl std::error::Error for RunInputsError {}

/// Reads the record of the run at `path` (`<run dir>/inputs.bin`): that file, or its segments in order as one
/// record (each checked as [`read_inputs`] does, their cycles consecutive from 0, the live changes each repeats
/// from earlier segments taken once). Also returns every file's span, so a cycle can be named by its file
/// ([`Inputs::cycle_record_index`] is the record index within it).
pub fn read_run_inputs(path: &Path) -> Result<(Inputs, Vec<InputsSpan>), RunInputsError> {
    let files: Vec<(Option<u64>, PathBuf)> = if path.is_file() {
        vec![(None, path.to_path_buf())]
    } else {
        let segs = crate::segments::segments(path)
            .map_err(|e| RunInputsError::Unreadable { file: path.display().to_string(), what: e.to_string() })?;
        segs.into_iter().map(|(i, p)| (Some(i), p)).collect()
    };
    if files.is_empty() {
        return Err(RunInputsError::NotFound);
    }
    let mut all: Option<Inputs> = None;
    let mut spans = Vec::new();
    let mut last_index: Option<u64> = None;
    for (index, p) in files {
        let name = p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned());
        let bytes =
            std::fs::read(&p).map_err(|e| RunInputsError::Unreadable { file: name.clone(), what: e.to_string() })?;
        let one = read_inputs(&bytes).map_err(|error| RunInputsError::Damaged { file: name.clone(), error })?;
        let next = all.as_ref().map_or(0, |a| a.header.first_cycle + a.cycles.len() as u64);
        if one.header.first_cycle != next {
            let oldest = all.is_none();
            let from_index = last_index.map_or(0, |i| i + 1);
            let to_index = index.map_or(from_index, |i| i.saturating_sub(1).max(from_index));
            return Err(RunInputsError::Missing {
                from: next,
                to: one.header.first_cycle.saturating_sub(1),
                segments: (from_index, to_index),
                oldest,
                first_left: name,
            });
        }
        spans.push(InputsSpan { name, first_cycle: one.header.first_cycle, cycles: one.cycles.len() as u64 });
        last_index = index;
        match all.as_mut() {
            None => all = Some(one),
            Some(a) => {
                a.cycles.extend(one.cycles);
                a.cycle_record_index.extend(one.cycle_record_index);
                a.requests.extend(one.requests);
                for c in one.changes {
                    if !a.changes.iter().any(|x| x.change_id == c.change_id && x.cycle == c.cycle) {
                        a.changes.push(c);
                    }
                }
            }
        }
    }
    Ok((all.unwrap_or_else(|| unreachable!("files is not empty")), spans))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(cycle: u64) -> CycleRecord {
        CycleRecord {
            cycle,
            input: input::STATE,
            verdict: verdict::LAW_OK,
            flags: 0x10,
            seq: cycle + 1,
            change_id: 0,
            schedule_set: 0,
            measurement: [cycle as f64 * 1e-3, 10.0, 9.0, -0.1, 0.2, 0.0, 0.1, 0.3, -0.2, 0.0, 1.5],
            alpha_hat_start: 0.25,
            u_v: [-1.5e8, 3.0],
            alpha_hat_end: 0.5,
        }
    }

    fn file() -> Vec<u8> {
        let mut w = InputsWriter::new(Vec::new(), 1_000_000, "sim").unwrap();
        w.config("[controller]\ngamma = 100.0\n").unwrap();
        w.cycle(&sample(0)).unwrap();
        let text = "controller.gamma = 50.0\n".repeat(10);
        w.change(&ChangeText { change_id: 1, cycle: 1, text }).unwrap();
        w.cycle(&CycleRecord { change_id: 1, ..sample(1) }).unwrap();
        w.out
    }

    #[test]
    fn round_trip() {
        let inputs = read_inputs(&file()).unwrap();
        assert_eq!(
            inputs.header,
            Header { version: VERSION, period_ns: 1_000_000, source: "sim".into(), first_cycle: 0 }
        );
        assert_eq!(inputs.cycles, vec![sample(0), CycleRecord { change_id: 1, ..sample(1) }]);
        assert_eq!(inputs.changes.len(), 1);
        assert_eq!(inputs.changes[0].text, "controller.gamma = 50.0\n".repeat(10));
        assert_eq!(inputs.cycle_record_index, vec![1, 4]);
        assert_eq!(inputs.config.as_deref(), Some("[controller]\ngamma = 100.0\n"));
    }

    #[test]
    fn request_records_round_trip_and_a_long_reason_is_cut_whole() {
        let mut w = InputsWriter::new(Vec::new(), 1_000_000, "run").unwrap();
        let applied = RequestRecord {
            outcome: RequestOutcome::Applied,
            cycle: 7,
            change_id: 1,
            pid: 4242,
            uid: 1000,
            os_uid: Some(1000),
            os_ppid: Some(4200),
            reason: String::new(),
        };
        let refused = RequestRecord {
            outcome: RequestOutcome::Refused,
            change_id: 0,
            os_uid: None,
            os_ppid: None,
            reason: "é".repeat(REQUEST_TEXT),
            ..applied.clone()
        };
        w.cycle(&sample(0)).unwrap();
        w.request(&applied).unwrap();
        w.request(&refused).unwrap();
        w.cycle(&sample(1)).unwrap();
        let inputs = read_inputs(&w.out).unwrap();
        assert_eq!(inputs.cycles.len(), 2);
        assert_eq!(inputs.requests[0], applied);
        let got = &inputs.requests[1];
        assert_eq!((got.outcome, got.os_uid, got.os_ppid), (RequestOutcome::Refused, None, None));
        assert!(got.reason.len() <= REQUEST_TEXT && got.reason.chars().all(|c| c == 'é'), "{}", got.reason);
        // A version-3 reader's file has no kind 4: one in a version-3 file is damage, named.
        let mut old = w.out.clone();
        put_u32(&mut old, 8, 3);
        seal(&mut old[..HEADER_SIZE]);
        let e = read_inputs(&old).unwrap_err();
        assert!(e.record == Some(1) && e.what.contains("unknown record kind 4"), "{e}");
    }

    #[test]
    fn segments_read_back_as_one_record_and_a_deleted_oldest_is_named() {
        let dir = std::env::temp_dir().join(format!("turret-inputs-seg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("inputs.bin");
        std::fs::write(&path, "an earlier run's").unwrap();
        let record = |keep: u64| {
            let opts = crate::TraceOptions { rotate_s: 1.0, keep_segments: keep, ..Default::default() };
            let mut f = InputsFile::create(&path, 1_000_000, "sim", "[run]\n", opts).unwrap();
            let mut want = Vec::new();
            for k in 0..35u64 {
                let t_s = k as f64 / 10.0 + 0.05;
                let change =
                    (k == 12).then(|| ChangeText { change_id: 1, cycle: k, text: "controller.gamma = 5.0\n".into() });
                let own = f.due(t_s, change.as_ref());
                if let Some(i) = f.cut_to(own, None) {
                    f.start_segment(i, k).unwrap();
                }
                if let Some(c) = &change {
                    f.change(c).unwrap();
                }
                let r = CycleRecord { change_id: if k == 12 { 1 } else { 0 }, ..sample(k) };
                f.cycle(&r, t_s).unwrap();
                want.push(r);
            }
            f.flush().unwrap();
            want
        };
        let want = record(0);
        assert!(!path.exists(), "a rotated record writes segments only");
        let (all, spans) = read_run_inputs(&path).unwrap();
        assert_eq!(all.cycles, want);
        assert_eq!(
            spans.iter().map(|s| (s.first_cycle, s.cycles)).collect::<Vec<_>>(),
            [(0, 10), (10, 10), (20, 10), (30, 5)]
        );
        assert_eq!(all.changes.len(), 1, "a change repeated by later segments is read once");
        // Every segment on its own: its first cycle, the configuration, the changes before it.
        let third = read_inputs(&std::fs::read(crate::segments::segment_path(&path, 2)).unwrap()).unwrap();
        assert_eq!((third.header.first_cycle, third.config.as_deref()), (20, Some("[run]\n")));
        assert_eq!(third.changes[0].cycle, 12);
        // Keep 2: the oldest are deleted, and the reader names the cycles gone.
        record(2);
        let e = read_run_inputs(&path).unwrap_err();
        assert!(matches!(e, RunInputsError::Missing { from: 0, to: 19, segments: (0, 1), oldest: true, .. }), "{e}");
        assert!(e.to_string().contains("cycles 0 to 19 is missing"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn every_flipped_bit_is_named() {
        let good = file();
        for byte in [3, 40, HEADER_SIZE + 100, HEADER_SIZE + RECORD_SIZE + 30, HEADER_SIZE + 3 * RECORD_SIZE + 5] {
            let mut bad = good.clone();
            bad[byte] ^= 0x04;
            let e = read_inputs(&bad).unwrap_err();
            let expected = (byte >= HEADER_SIZE).then(|| ((byte - HEADER_SIZE) / RECORD_SIZE) as u64);
            assert_eq!(e.record, expected, "byte {byte}: {e}");
            assert!(e.to_string().contains("damaged"), "{e}");
        }
        let e = read_inputs(&good[..good.len() - 7]).unwrap_err();
        assert!(e.record == Some(4) && e.what.contains("truncated"), "{e}");
    }
}
