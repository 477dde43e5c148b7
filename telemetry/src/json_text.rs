//! The per-cycle channel messages written as JSON text directly into a reused buffer: the text serde_json
//! writes for them, byte for byte (the tests compare), without its per-field machinery. `turret export` writes
//! three of these per cycle, 10.8 M for a one-hour run (zstd compression takes most of the rest of its time).
//!
//! Floats are formatted as serde_json formats them (zmij's shortest round-trip digits, a non-finite value as
//! `null`), integers with itoa.

use crate::channels::{LoopMsg, PlantMsg, TimingMsg};

/// Appends JSON members to a buffer; the first one opens the object.
struct Obj<'a> {
    out: &'a mut Vec<u8>,
    first: bool,
}

impl<'a> Obj<'a> {
    fn new(out: &'a mut Vec<u8>) -> Self {
        out.push(b'{');
        Obj { out, first: true }
    }

    /// `"name":` (names are plain ASCII identifiers: no escaping needed).
    fn key(&mut self, name: &str) {
        if !self.first {
            self.out.push(b',');
        }
        self.first = false;
        self.out.push(b'"');
        self.out.extend_from_slice(name.as_bytes());
        self.out.extend_from_slice(b"\":");
    }

    fn f64(&mut self, name: &str, v: f64) {
        self.key(name);
        if v.is_finite() {
            let mut b = zmij::Buffer::new();
            self.out.extend_from_slice(b.format_finite(v).as_bytes());
        } else {
            self.out.extend_from_slice(b"null");
        }
    }

    /// An absent value is an absent key (not `null`): the Foxglove app's schema reader takes one type per
    /// field, so a nullable field is declared `number`, left out of `required`, and omitted when absent.
    fn opt_f64(&mut self, name: &str, v: Option<f64>) {
        if let Some(v) = v {
            self.f64(name, v);
        }
    }

    fn u64(&mut self, name: &str, v: u64) {
        self.key(name);
        let mut b = itoa::Buffer::new();
        self.out.extend_from_slice(b.format(v).as_bytes());
    }

    /// As [`Self::opt_f64`]: an absent value is an absent key.
    fn opt_u64(&mut self, name: &str, v: Option<u64>) {
        if let Some(v) = v {
            self.u64(name, v);
        }
    }

    fn bool(&mut self, name: &str, v: bool) {
        self.key(name);
        self.out.extend_from_slice(if v { b"true" } else { b"false" });
    }

    fn end(self) {
        self.out.push(b'}');
    }
}

impl LoopMsg {
    /// Appends the message as JSON (what `serde_json::to_writer` writes) to `out`.
    pub fn write_json(&self, out: &mut Vec<u8>) {
        let mut o = Obj::new(out);
        o.f64("t_s", self.t_s);
        o.u64("cycle", self.cycle);
        o.f64("e1_rad", self.e1_rad);
        o.f64("e1dot_rad_s", self.e1dot_rad_s);
        o.f64("e2_rad", self.e2_rad);
        o.f64("e2dot_rad_s", self.e2dot_rad_s);
        o.f64("theta_hat1_rad", self.theta_hat1_rad);
        o.f64("theta_hat2_rad", self.theta_hat2_rad);
        o.opt_f64("theta_d1_rad", self.theta_d1_rad);
        o.opt_f64("theta_d2_rad", self.theta_d2_rad);
        o.f64("u_m_v", self.u_m_v);
        o.f64("u_c_v", self.u_c_v);
        o.f64("alpha_hat", self.alpha_hat);
        o.u64("flags", u64::from(self.flags));
        o.bool("deadline_miss", self.deadline_miss);
        o.bool("stale_input", self.stale_input);
        o.bool("rejected_state", self.rejected_state);
        o.bool("safe_command", self.safe_command);
        o.bool("gain_capped", self.gain_capped);
        o.bool("saturated", self.saturated);
        o.bool("alpha_clamped", self.alpha_clamped);
        o.bool("overrun_skipped", self.overrun_skipped);
        o.end();
    }
}

impl TimingMsg {
    /// Appends the message as JSON (what `serde_json::to_writer` writes) to `out`.
    pub fn write_json(&self, out: &mut Vec<u8>) {
        let mut o = Obj::new(out);
        o.f64("t_s", self.t_s);
        o.u64("cycle", self.cycle);
        o.opt_u64("wake_latency_ns", self.wake_latency_ns);
        o.opt_u64("compute_ns", self.compute_ns);
        o.opt_u64("response_ns", self.response_ns);
        o.opt_u64("state_age_ns", self.state_age_ns);
        o.opt_u64("round_trip_ns", self.round_trip_ns);
        o.opt_u64("plant_wake_ns", self.plant_wake_ns);
        o.end();
    }
}

impl PlantMsg {
    /// Appends the message as JSON (what `serde_json::to_writer` writes) to `out`.
    pub fn write_json(&self, out: &mut Vec<u8>) {
        let mut o = Obj::new(out);
        o.f64("t_s", self.t_s);
        o.u64("cycle", self.cycle);
        o.f64("theta1_rad", self.theta1_rad);
        o.f64("theta2_rad", self.theta2_rad);
        o.f64("theta1_dot_rad_s", self.theta1_dot_rad_s);
        o.f64("theta2_dot_rad_s", self.theta2_dot_rad_s);
        o.f64("theta_bar1_rad", self.theta_bar1_rad);
        o.f64("theta_bar2_rad", self.theta_bar2_rad);
        o.f64("theta_hat1_rad", self.theta_hat1_rad);
        o.f64("theta_hat2_rad", self.theta_hat2_rad);
        o.opt_u64("plant_wake_ns", self.plant_wake_ns);
        o.opt_u64("round_trip_ns", self.round_trip_ns);
        o.end();
    }
}

#[cfg(test)]
mod tests {
    use crate::channels::{LoopMsg, PlantMsg, ProfileSample, TimingMsg};
    use crate::{TraceRow, flags};

    /// A deterministic spread of awkward doubles: signs, zeros, subnormals, huge, tiny, integers, non-finite.
    fn values() -> Vec<f64> {
        let mut v = vec![
            0.0,
            -0.0,
            1.0,
            -1.5,
            0.1,
            1e-300,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            f64::MIN,
            1e21,
            1e22,
            123456789012345680.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            std::f64::consts::PI,
        ];
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..2000 {
            // xorshift: arbitrary bit patterns, so every exponent and mantissa shape appears.
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            v.push(f64::from_bits(x));
        }
        v
    }

    #[test]
    fn the_text_is_serde_json_s_byte_for_byte() {
        let vals = values();
        let ints = [0u64, 1, 999, 1_000_000_007, u64::MAX];
        let mut buf = Vec::new();
        for (i, w) in vals.windows(12).enumerate() {
            let opt = |k: usize| (i % (k + 2) != 0).then_some(ints[(i + k) % ints.len()]);
            let row = TraceRow {
                t_s: w[0],
                x: [w[1], w[2], w[3], w[4]],
                theta_hat_rad: [w[5], w[6]],
                u_v: [w[7], w[8]],
                alpha_hat: w[9],
                cycle: ints[i % ints.len()],
                flags: (i as u32).wrapping_mul(2_654_435_761) & (flags::EVENTS | flags::GAIN_CAPPED | 0x300),
                wake_latency_ns: opt(0),
                compute_ns: opt(1),
                response_ns: opt(2),
                state_age_ns: opt(3),
                round_trip_ns: opt(4),
                plant_wake_ns: opt(5),
                ..Default::default()
            };
            let p = ProfileSample {
                theta_d_rad: [w[10], w[11]],
                theta_d_dot_rad_s: [w[2], w[9]],
                theta_bar_rad: [w[11], w[3]],
                theta_bar_dot_rad_s: [w[4], w[8]],
            };
            let theta_d = (i % 3 != 0).then_some(p.theta_d_rad);
            let l = LoopMsg::from_row(&row, theta_d);
            buf.clear();
            l.write_json(&mut buf);
            assert_eq!(std::str::from_utf8(&buf).unwrap(), serde_json::to_string(&l).unwrap());
            let t = TimingMsg::from_row(&row);
            buf.clear();
            t.write_json(&mut buf);
            assert_eq!(std::str::from_utf8(&buf).unwrap(), serde_json::to_string(&t).unwrap());
            let pl = PlantMsg::from_row(&row, &p);
            buf.clear();
            pl.write_json(&mut buf);
            assert_eq!(std::str::from_utf8(&buf).unwrap(), serde_json::to_string(&pl).unwrap());
        }
    }
}
