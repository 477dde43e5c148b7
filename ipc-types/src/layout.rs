//! The payload layout as data: every field's name, byte offset, size and C type, computed from the Rust
//! structs. The C header (drivers/c/turret_contract.h) and the Python kit (drivers/python/turret_driver) are
//! tested against these tables; [`tests`] pins them to [`crate::LAYOUT_VERSION`].

use crate::{CommandSample, StateSample};
use std::mem::{offset_of, size_of};

/// One field of a payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    /// The field's name, as in the Rust struct and the C header.
    pub name: &'static str,
    /// Its offset from the start of the payload, bytes.
    pub offset: usize,
    /// Its size, bytes.
    pub size: usize,
    /// The C declaration's type and array suffix, e.g. ("double", "[2]").
    pub c_type: &'static str,
    /// The array suffix of the C declaration, "" for a scalar.
    pub c_array: &'static str,
}

macro_rules! field {
    ($t:ty, $f:ident, $c:literal, $arr:literal) => {
        Field {
            name: stringify!($f),
            offset: offset_of!($t, $f),
            size: {
                let probe: $t = <$t>::ZERO;
                size_of_val_const(&probe.$f)
            },
            c_type: $c,
            c_array: $arr,
        }
    };
}

const fn size_of_val_const<T>(_: &T) -> usize {
    size_of::<T>()
}

impl StateSample {
    const ZERO: StateSample = StateSample {
        seq: 0,
        step: 0,
        t_sample_ns: 0,
        t_s: 0.0,
        theta_rad: [0.0; 2],
        theta_dot_rad_s: [0.0; 2],
        theta_bar_rad: [0.0; 2],
        theta_bar_dot_rad_s: [0.0; 2],
        theta_bar_ddot_rad_s2: [0.0; 2],
        applied_u_v: [0.0; 2],
        plant_wake_ns: 0,
        round_trip_ns: 0,
        flags: 0,
        reserved: 0,
    };
}

impl CommandSample {
    const ZERO: CommandSample = CommandSample {
        answers_seq: 0,
        t_state_ns: 0,
        t_publish_ns: 0,
        cycle: 0,
        u_v: [0.0; 2],
        alpha_hat: 0.0,
        flags: 0,
        law_flags: 0,
    };
}

/// [`StateSample`], in declaration order.
pub const STATE_FIELDS: &[Field] = &[
    field!(StateSample, seq, "uint64_t", ""),
    field!(StateSample, step, "uint64_t", ""),
    field!(StateSample, t_sample_ns, "uint64_t", ""),
    field!(StateSample, t_s, "double", ""),
    field!(StateSample, theta_rad, "double", "[2]"),
    field!(StateSample, theta_dot_rad_s, "double", "[2]"),
    field!(StateSample, theta_bar_rad, "double", "[2]"),
    field!(StateSample, theta_bar_dot_rad_s, "double", "[2]"),
    field!(StateSample, theta_bar_ddot_rad_s2, "double", "[2]"),
    field!(StateSample, applied_u_v, "double", "[2]"),
    field!(StateSample, plant_wake_ns, "uint64_t", ""),
    field!(StateSample, round_trip_ns, "uint64_t", ""),
    field!(StateSample, flags, "uint32_t", ""),
    field!(StateSample, reserved, "uint32_t", ""),
];

/// [`CommandSample`], in declaration order.
pub const COMMAND_FIELDS: &[Field] = &[
    field!(CommandSample, answers_seq, "uint64_t", ""),
    field!(CommandSample, t_state_ns, "uint64_t", ""),
    field!(CommandSample, t_publish_ns, "uint64_t", ""),
    field!(CommandSample, cycle, "uint64_t", ""),
    field!(CommandSample, u_v, "double", "[2]"),
    field!(CommandSample, alpha_hat, "double", ""),
    field!(CommandSample, flags, "uint32_t", ""),
    field!(CommandSample, law_flags, "uint32_t", ""),
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{LAYOUT_VERSION, Payload};

    /// The layout of each version, as (field, offset, size), for the state then the command payload. Changing a
    /// payload changes these numbers: then add the new layout as the next version here, bump LAYOUT_VERSION and
    /// the type names (`.v<N>`), docs/driver-contract.md, the C header and the Python kit. Never edit an entry
    /// in place: a peer built with the old layout would open the service and read garbage.
    type Pinned = (&'static [(&'static str, usize, usize)], &'static [(&'static str, usize, usize)]);
    const PINNED: &[(u32, Pinned)] = &[(
        1,
        (
            &[
                ("seq", 0, 8),
                ("step", 8, 8),
                ("t_sample_ns", 16, 8),
                ("t_s", 24, 8),
                ("theta_rad", 32, 16),
                ("theta_dot_rad_s", 48, 16),
                ("theta_bar_rad", 64, 16),
                ("theta_bar_dot_rad_s", 80, 16),
                ("theta_bar_ddot_rad_s2", 96, 16),
                ("applied_u_v", 112, 16),
                ("plant_wake_ns", 128, 8),
                ("round_trip_ns", 136, 8),
                ("flags", 144, 4),
                ("reserved", 148, 4),
            ],
            &[
                ("answers_seq", 0, 8),
                ("t_state_ns", 8, 8),
                ("t_publish_ns", 16, 8),
                ("cycle", 24, 8),
                ("u_v", 32, 16),
                ("alpha_hat", 48, 8),
                ("flags", 56, 4),
                ("law_flags", 60, 4),
            ],
        ),
    )];

    fn actual(fields: &[Field]) -> Vec<(&'static str, usize, usize)> {
        fields.iter().map(|f| (f.name, f.offset, f.size)).collect()
    }

    #[test]
    fn every_offset_is_pinned_to_the_layout_version() {
        let (_, (state, command)) = PINNED
            .iter()
            .find(|(v, _)| *v == LAYOUT_VERSION)
            .unwrap_or_else(|| panic!("LAYOUT_VERSION {LAYOUT_VERSION} has no pinned layout: add it to PINNED"));
        assert_eq!(actual(STATE_FIELDS), state.to_vec(), "StateSample layout changed without a layout version bump");
        assert_eq!(actual(COMMAND_FIELDS), command.to_vec(), "CommandSample layout changed without a version bump");
        assert_eq!(size_of::<StateSample>(), 152);
        assert_eq!(size_of::<CommandSample>(), 64);
        // The field tables cover every byte: no hidden padding a foreign compiler could place differently.
        for (fields, size) in [(STATE_FIELDS, size_of::<StateSample>()), (COMMAND_FIELDS, size_of::<CommandSample>())] {
            let mut end = 0;
            for f in fields {
                assert_eq!(f.offset, end, "padding before field {}", f.name);
                end = f.offset + f.size;
            }
            assert_eq!(end, size, "trailing padding");
        }
    }

    #[test]
    fn layouts_of_different_versions_differ() {
        for (i, (va, a)) in PINNED.iter().enumerate() {
            for (vb, b) in &PINNED[i + 1..] {
                assert_ne!(a, b, "versions {va} and {vb} pin the same layout: a version bump needs a layout change");
            }
        }
    }

    #[test]
    fn type_names_carry_the_layout_version() {
        let suffix = format!(".v{LAYOUT_VERSION}");
        for name in [StateSample::TYPE_NAME, CommandSample::TYPE_NAME] {
            assert!(name.ends_with(&suffix), "{name} lacks {suffix}");
        }
        // The name iceoryx2 checks is the derive's #[type_name]: it must be the same string.
        let node = crate::create_node("layout_test").unwrap();
        let name = format!("ipc-types-layout-{}/state", std::process::id());
        let service = crate::open_service::<StateSample>(&node, &name, 1_000_000).unwrap();
        use iceoryx2::prelude::PortFactory as _;
        let found = service.static_config().message_type_details().payload.type_name().to_string();
        assert_eq!(found, StateSample::TYPE_NAME, "#[type_name] of StateSample differs from Payload::TYPE_NAME");
        let name = format!("ipc-types-layout-{}/command", std::process::id());
        let service = crate::open_service::<CommandSample>(&node, &name, 1_000_000).unwrap();
        let found = service.static_config().message_type_details().payload.type_name().to_string();
        assert_eq!(found, CommandSample::TYPE_NAME, "#[type_name] of CommandSample differs from Payload::TYPE_NAME");
    }
}
