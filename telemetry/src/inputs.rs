//! `inputs.bin`: what the controller's law consumed each cycle, complete enough to recompute every command
//! (`turret replay`). A versioned header, then fixed-size little-endian records, each with its own CRC-32, so
//! a damaged file is named by record index and a truncated one by its length. Layout: docs/input-record.md.
//!
//! Cycle records are `Copy` and pointer-free: the RT thread fills one per cycle into the same ring as the
//! trace row, and the writer thread encodes it. A change record holds the text of a live change set; it is
//! written before the first cycle record that names its id.

use std::io::{self, Write};

/// The file's first 8 bytes (docs/input-record.md).
pub const MAGIC: [u8; 8] = *b"TURRETIN";
/// The record layout version written.
pub const VERSION: u32 = 2;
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

/// What arrived for a cycle.
pub mod input {
    /// No new state: a stale cycle (or a watchdog period).
    pub const NONE: u8 = 0;
    /// A new state; the cycle's own rules (sequence, law checks) decide what happens to it.
    pub const STATE: u8 = 1;
    /// A new state stamped after the instant the controller polled: refused on a clock the replay does not
    /// have, so the verdict is recorded as an input.
    pub const FUTURE_STATE: u8 = 2;
    /// The low bits hold the kind above; the high bits are the watchdog's other two inputs (version 2).
    pub const KIND_MASK: u8 = 0x0f;
    /// The controller's own period was late or skipped, so it is no evidence of the plant's silence.
    pub const OWNER_LATE: u8 = 0x40;
    /// The death watcher reported the plant's process gone this cycle.
    pub const PEER_DEAD: u8 = 0x80;
}

/// What the cycle did with it.
pub mod verdict {
    /// The law ran on the state and its command was published.
    pub const LAW_OK: u8 = 0;
    /// Rejected: the state holds NaN/Inf.
    pub const NON_FINITE_MEASUREMENT: u8 = 1;
    /// Rejected: an angle out of range.
    pub const ANGLE_OUT_OF_RANGE: u8 = 2;
    /// Rejected: a rate out of range.
    pub const RATE_OUT_OF_RANGE: u8 = 3;
    /// The law's command was not finite: withheld, the safe command published.
    pub const NON_FINITE_COMMAND: u8 = 4;
    /// Rejected: a sequence number not newer than the last one.
    pub const OLD_SEQ: u8 = 5;
    /// Rejected: stamped after the instant the controller polled.
    pub const FUTURE_STAMP: u8 = 6;
    /// No new state (a stale cycle).
    pub const NO_STATE: u8 = 7;

    /// The verdict in words, for replay's reports.
    pub fn name(v: u8) -> &'static str {
        match v {
            LAW_OK => "law ok",
            NON_FINITE_MEASUREMENT => "rejected: NaN/Inf",
            ANGLE_OUT_OF_RANGE => "rejected: angle out of range",
            RATE_OUT_OF_RANGE => "rejected: rate out of range",
            NON_FINITE_COMMAND => "non-finite command withheld",
            OLD_SEQ => "rejected: old sequence number",
            FUTURE_STAMP => "rejected: future stamp",
            NO_STATE => "no state",
            _ => "unknown verdict",
        }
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
    /// [`verdict`] of the cycle.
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

/// The header of an input record file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// The layout version it was written with.
    pub version: u32,
    /// The control period T of the run, ns.
    pub period_ns: u64,
    /// Who wrote it: `sim`, `run`, `lockstep`.
    pub source: String,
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
    pub fn new(mut out: W, period_ns: u64, source: &str) -> io::Result<Self> {
        let mut h = [0u8; HEADER_SIZE];
        h[..8].copy_from_slice(&MAGIC);
        put_u32(&mut h, 8, VERSION);
        put_u32(&mut h, 12, RECORD_SIZE as u32);
        put_u64(&mut h, 16, period_ns);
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
    /// The configuration the run was started with, as recorded.
    pub config: Option<String>,
    /// Record index of each cycle record (for naming it).
    pub cycle_record_index: Vec<u64>,
}

/// Decodes and checks a file: magic, version, record size, every CRC, change chunks in order, cycles
/// consecutive from 0 (a gap means lost records: replay cannot recompute past it).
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
    let header = Header { version, period_ns: get_u64(h, 16), source };
    let body = &bytes[HEADER_SIZE..];
    if !body.len().is_multiple_of(RECORD_SIZE) {
        return Err(InputsError {
            record: Some((body.len() / RECORD_SIZE) as u64),
            what: format!("truncated: {} trailing bytes of a {RECORD_SIZE}-byte record", body.len() % RECORD_SIZE),
        });
    }
    let mut out =
        Inputs { header, cycles: Vec::new(), changes: Vec::new(), config: None, cycle_record_index: Vec::new() };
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
                let expected = out.cycles.len() as u64;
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
        assert_eq!(inputs.header, Header { version: VERSION, period_ns: 1_000_000, source: "sim".into() });
        assert_eq!(inputs.cycles, vec![sample(0), CycleRecord { change_id: 1, ..sample(1) }]);
        assert_eq!(inputs.changes.len(), 1);
        assert_eq!(inputs.changes[0].text, "controller.gamma = 50.0\n".repeat(10));
        assert_eq!(inputs.cycle_record_index, vec![1, 4]);
        assert_eq!(inputs.config.as_deref(), Some("[controller]\ngamma = 100.0\n"));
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
