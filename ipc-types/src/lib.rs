#![warn(missing_docs)]
//! Zero-copy samples exchanged between `controller` and `plant-emu`, their service names and QoS.
//!
//! - [`StateSample`]: what the plant publishes at every tick t_k (the joint state, the road excitation as an
//!   IMU gives it, what it applies, and its own timing);
//! - [`CommandSample`]: the controller's answer to one state;
//! - [`state_service_name`] / [`command_service_name`]: `<prefix>/state`, `<prefix>/command`;
//! - [`open_service`]: the ONE place the publish-subscribe QoS and the contract attributes are set, called by
//!   both sides, which then verifies what it opened (a service someone else created first is refused unless its
//!   QoS, payload type and attributes are exactly the contract's);
//! - [`create_publisher`]: refuses a second publisher on a service with a message naming it;
//! - [`live`]: the controller's live-change service `<prefix>/live` (`turret set`);
//! - [`peer`]: the process publishing on a service (pid and liveness, for the peer-death watcher);
//! - [`layout`]: every payload field's offset, size and C type, the one table the C header and the Python kit
//!   are checked against.
//!
//! The wire contract in words: docs/driver-contract.md.

pub mod layout;
pub mod live;
pub mod peer;

use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use iceoryx2::service::static_config::publish_subscribe::StaticConfig as PubSubConfig;
use std::fmt;

mod receive;
pub use receive::{Drained, drain_newest};
/// Version of the driver contract (docs/driver-contract.md): the meaning of fields, flags and timing. A driver
/// written against another contract version is refused at open (service attribute `turret.contract_version`).
pub const CONTRACT_VERSION: u32 = 2;
/// The timing a service runs (service attribute `turret.timing`, contract version 2): the command answering
/// state k is latched at t_(k+1).
pub const TIMING_NEXT_PERIOD: &str = "next-period";
/// `turret.timing` of a same-period run: the command answering state k is awaited and applied within period k.
pub const TIMING_SAME_PERIOD: &str = "same-period";
/// Version of the payload layout (field order, types, offsets). It is part of both payload type names, so
/// iceoryx2 itself refuses a peer built with another layout; `layout::tests` pins every offset to it.
pub const LAYOUT_VERSION: u32 = 1;
/// The units of every payload field, as the service attribute `turret.units` states them.
pub const UNITS: &str = "angles rad, rates rad/s, accelerations rad/s^2, voltages V, t_s s, *_ns ns CLOCK_MONOTONIC";

/// The iceoryx2 service flavour of every turret service (inter-process, shared memory).
pub type Svc = ipc::Service;

pub use turret_signals::Measurement;
/// State flag bits ([`StateSample::flags`]) and command flag bits ([`CommandSample::flags`]).
pub use turret_signals::{command_flags, state_flags};

/// One sample of the plant, published at tick `seq`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("turret::StateSample.v1")]
#[repr(C)]
pub struct StateSample {
    /// Tick index k of the grid (run mode) or the step (lock-step); strictly increasing per plant.
    pub seq: u64,
    /// Model periods integrated since t = 0.
    pub step: u64,
    /// When the sample was taken, CLOCK_MONOTONIC ns (lock-step: model time in ns).
    pub t_sample_ns: u64,
    /// Model time of the sample, s (the plant's own step * T, passed on bit for bit).
    pub t_s: f64,
    /// Joint angles [theta_1, theta_2] (turret, barrel), rad.
    pub theta_rad: [f64; 2],
    /// Joint rates, rad/s.
    pub theta_dot_rad_s: [f64; 2],
    /// Road excitation theta_bar of both axes, rad (as an IMU gives it).
    pub theta_bar_rad: [f64; 2],
    /// Its first derivative, rad/s.
    pub theta_bar_dot_rad_s: [f64; 2],
    /// Its second derivative, rad/s^2.
    pub theta_bar_ddot_rad_s2: [f64; 2],
    /// Voltages [u_m, u_c] applied over the period that ended with this sample.
    pub applied_u_v: [f64; 2],
    /// The plant's wake-up latency of this tick, ns.
    pub plant_wake_ns: u64,
    /// Round trip of the previous command as the plant saw it (its publish stamp - its state's sample stamp).
    pub round_trip_ns: u64,
    /// State flag bits ([`state_flags`]).
    pub flags: u32,
    /// Zero: pads the payload to a multiple of 8 bytes (the fixed layout of docs/driver-contract.md).
    pub reserved: u32,
}

impl StateSample {
    /// The wire sample of measurement `m` at tick `seq`, model step `step`; the other fields (stamps, applied
    /// voltages, timing, flags) zero. The ONE conversion from a [`Measurement`] to the wire.
    #[inline]
    pub fn new(seq: u64, step: u64, m: &Measurement) -> StateSample {
        StateSample {
            seq,
            step,
            t_s: m.t_s,
            theta_rad: m.theta_rad,
            theta_dot_rad_s: m.theta_dot_rad_s,
            theta_bar_rad: m.theta_bar_rad,
            theta_bar_dot_rad_s: m.theta_bar_dot_rad_s,
            theta_bar_ddot_rad_s2: m.theta_bar_ddot_rad_s2,
            ..StateSample::default()
        }
    }

    /// What the controller sees of this sample: the ONE conversion from the wire to a [`Measurement`].
    #[inline]
    pub fn measurement(&self) -> Measurement {
        Measurement {
            t_s: self.t_s,
            theta_rad: self.theta_rad,
            theta_dot_rad_s: self.theta_dot_rad_s,
            theta_bar_rad: self.theta_bar_rad,
            theta_bar_dot_rad_s: self.theta_bar_dot_rad_s,
            theta_bar_ddot_rad_s2: self.theta_bar_ddot_rad_s2,
        }
    }
}

/// The controller's answer to one state.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("turret::CommandSample.v1")]
#[repr(C)]
pub struct CommandSample {
    /// `seq` of the state this command answers.
    pub answers_seq: u64,
    /// `t_sample_ns` of that state.
    pub t_state_ns: u64,
    /// When the command was published, CLOCK_MONOTONIC ns.
    pub t_publish_ns: u64,
    /// Controller cycle index.
    pub cycle: u64,
    /// Voltages [u_m, u_c] to apply.
    pub u_v: [f64; 2],
    /// The adaptive gain alpha-hat after this cycle's update (dimensionless), for monitoring.
    pub alpha_hat: f64,
    /// Command flag bits ([`command_flags`]).
    pub flags: u32,
    /// The law's per-cycle flags (turret_telemetry::flags), for monitoring.
    pub law_flags: u32,
}

/// `<prefix>/state`.
pub fn state_service_name(prefix: &str) -> String {
    format!("{prefix}/state")
}

/// `<prefix>/command`.
pub fn command_service_name(prefix: &str) -> String {
    format!("{prefix}/command")
}

/// Subscriber buffer: the newest sample is what counts; two let one arrive while the previous is read.
pub const SUBSCRIBER_BUFFER: usize = 2;
/// Controller, plant, plus one monitor/test subscriber per service.
pub const MAX_SUBSCRIBERS: usize = 2;
/// Both processes plus a monitor or a refused second instance.
pub const MAX_NODES: usize = 4;

/// The payload types of the contract: their iceoryx2 type name (with the layout version) and field table.
pub trait Payload: fmt::Debug + ZeroCopySend + Copy + 'static {
    /// The iceoryx2 type name, `turret::<Type>.v<LAYOUT_VERSION>`.
    const TYPE_NAME: &'static str;
    /// Every field with offset, size and C type.
    const FIELDS: &'static [layout::Field];
}

impl Payload for StateSample {
    const TYPE_NAME: &'static str = "turret::StateSample.v1";
    const FIELDS: &'static [layout::Field] = layout::STATE_FIELDS;
}

impl Payload for CommandSample {
    const TYPE_NAME: &'static str = "turret::CommandSample.v1";
    const FIELDS: &'static [layout::Field] = layout::COMMAND_FIELDS;
}

/// The QoS of every turret service, the ONE definition both sides use to create and then to verify.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Publishers the service allows (the one-writer rule: 1).
    pub max_publishers: usize,
    /// Subscribers it allows.
    pub max_subscribers: usize,
    /// Nodes that may open it.
    pub max_nodes: usize,
    /// Samples a subscriber's buffer holds before the oldest is overwritten.
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber may hold borrowed at once.
    pub subscriber_max_borrowed_samples: usize,
    /// Samples a late subscriber is handed on connecting (0: none).
    pub history_size: usize,
    /// A full subscriber buffer loses its oldest sample instead of blocking the publisher.
    pub safe_overflow: bool,
}

/// One publisher (the one-writer rule), small buffers, safe overflow (a slow reader loses old samples, never
/// blocks the writer), no history (a late joiner must not act on an old sample).
pub const QOS: Qos = Qos {
    max_publishers: 1,
    max_subscribers: MAX_SUBSCRIBERS,
    max_nodes: MAX_NODES,
    subscriber_max_buffer_size: SUBSCRIBER_BUFFER,
    subscriber_max_borrowed_samples: SUBSCRIBER_BUFFER,
    history_size: 0,
    safe_overflow: true,
};

/// The service attributes every turret service carries (`iox2 service details <name>` shows them):
/// contract version, payload layout, period, timing and units. A service lacking one, or with another value, is
/// refused: a version-1 driver (no `turret.timing`, version `1`) is refused naming `turret.contract_version`.
pub fn attributes(type_name: &str, period_ns: u64, timing: &str) -> [(&'static str, String); 5] {
    [
        ("turret.contract_version", CONTRACT_VERSION.to_string()),
        ("turret.payload", type_name.to_string()),
        ("turret.period_ns", period_ns.to_string()),
        ("turret.timing", timing.to_string()),
        ("turret.units", UNITS.to_string()),
    ]
}

/// What went wrong setting up a port, naming the service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IpcError {
    /// The service name is not one iceoryx2 accepts.
    BadName {
        /// The service.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// iceoryx2 could not open or create the service.
    Service {
        /// The service.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The service exists but is not the contract's: someone else created it with another QoS, payload type or
    /// attributes. Running on it would lift a rule (e.g. one publisher) or read garbage: refused.
    Foreign {
        /// The service.
        service: String,
        /// The setting that differs (a QoS limit, the payload type, an attribute).
        setting: String,
        /// The contract's value.
        expected: String,
        /// The service's value.
        found: String,
    },
    /// A live publisher already owns the service (only one allowed).
    PublisherTaken {
        /// The service.
        service: String,
    },
    /// iceoryx2 could not create the publisher or subscriber.
    Port {
        /// The service.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// iceoryx2 could not create the node.
    Node {
        /// iceoryx2's reason.
        reason: String,
    },
}

impl IpcError {
    /// The exit code of a process that stops on this error: 2 (a refusal) for a foreign service, else 1.
    pub fn exit_code(&self) -> u8 {
        match self {
            IpcError::Foreign { .. } => 2,
            _ => 1,
        }
    }
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IpcError::BadName { service, reason } => write!(f, "invalid service name `{service}`: {reason}"),
            IpcError::Service { service, reason } => write!(f, "cannot open service `{service}`: {reason}"),
            IpcError::Foreign { service, setting, expected, found } => write!(
                f,
                "refusing service `{service}`: its {setting} is {found}, the turret contract needs {expected} (it \
                 was created by a process that does not follow docs/driver-contract.md; stop it, or use another \
                 service prefix)"
            ),
            IpcError::PublisherTaken { service } => write!(
                f,
                "service `{service}` already has its one publisher: another instance is running with the same \
                 service prefix (only one publisher is allowed per service)"
            ),
            IpcError::Port { service, reason } => write!(f, "cannot create a port on service `{service}`: {reason}"),
            IpcError::Node { reason } => write!(f, "cannot create the iceoryx2 node: {reason}"),
        }
    }
}

impl std::error::Error for IpcError {}

/// A node that leaves SIGINT/SIGTERM to the process (the shells own the stop flag).
pub fn create_node(name: &str) -> Result<Node<Svc>, IpcError> {
    create_node_in(name, "")
}

/// As [`create_node`], with iceoryx2's state under `root_dir` (empty = iceoryx2's default, /tmp/iceoryx2).
/// A non-root user cannot use a /tmp/iceoryx2 that root created (mode 0750), hence `rt.ipc_root_dir`.
pub fn create_node_in(name: &str, root_dir: &str) -> Result<Node<Svc>, IpcError> {
    // Our stderr lines carry the process name; iceoryx2's own warnings (e.g. "no config file") would not.
    set_log_level(LogLevel::Fatal);
    let node_name = NodeName::new(name).map_err(|e| IpcError::Node { reason: format!("node name `{name}`: {e:?}") })?;
    let mut config = iceoryx2::config::Config::global_config().clone();
    if !root_dir.is_empty() {
        let path = iceoryx2::prelude::Path::new(root_dir.as_bytes())
            .map_err(|e| IpcError::Node { reason: format!("rt.ipc_root_dir `{root_dir}`: {e:?}") })?;
        config.global.set_root_path(&path);
    }
    NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| {
            let root = config.global.root_path().to_string();
            // The usual cause (a root-created, 0750 iceoryx2 directory) and its fix, in the one message.
            let writable = writable_dir(std::path::Path::new(root.trim_end_matches('/')));
            let hint = if writable {
                String::new()
            } else {
                format!(
                    "; {root} is not a directory this user can write: set rt.ipc_root_dir to one it owns (turret run \
                     picks a per-user one when rt.ipc_root_dir is empty)"
                )
            };
            IpcError::Node { reason: format!("{e:?} (iceoryx2 directory {root}){hint}") }
        })
}

/// Whether iceoryx2 can work in `dir`: a directory (or one that can be created) where this user can create
/// files, in it and in its subdirectories (`nodes/`, `services/` may be another user's). Probed with a file.
fn writable_dir(dir: &std::path::Path) -> bool {
    let probe = |d: &std::path::Path| {
        let p = d.join(format!(".turret-probe-{}", std::process::id()));
        let ok = std::fs::File::create(&p).is_ok();
        let _ = std::fs::remove_file(&p);
        ok
    };
    match std::fs::symlink_metadata(dir) {
        Ok(m) if m.is_dir() => {
            probe(dir)
                && std::fs::read_dir(dir)
                    .is_ok_and(|es| es.flatten().filter(|e| e.path().is_dir()).all(|e| probe(&e.path())))
        }
        Ok(_) => false,
        Err(_) => dir.parent().is_some_and(|p| p.is_dir() && probe(p)),
    }
}

/// Removes the resources of every dead node (a crashed peer or an earlier instance killed with -9).
/// Returns (cleaned, failed).
pub fn cleanup_dead_nodes(node: &Node<Svc>) -> (u64, u64) {
    let state = node.try_cleanup_dead_nodes();
    (state.cleanups, state.failed_cleanups)
}

pub(crate) fn foreign(service: &str, setting: &str, expected: impl fmt::Display, found: impl fmt::Display) -> IpcError {
    IpcError::Foreign {
        service: service.to_string(),
        setting: setting.to_string(),
        expected: expected.to_string(),
        found: found.to_string(),
    }
}

/// Compares a service's static QoS with [`QOS`], naming the first setting that differs.
pub fn verify_qos(service: &str, found: &PubSubConfig) -> Result<(), IpcError> {
    let checks: [(&str, usize, usize); 6] = [
        ("max_publishers", QOS.max_publishers, found.max_publishers()),
        ("max_subscribers", QOS.max_subscribers, found.max_subscribers()),
        ("max_nodes", QOS.max_nodes, found.max_nodes()),
        ("subscriber_max_buffer_size", QOS.subscriber_max_buffer_size, found.subscriber_max_buffer_size()),
        (
            "subscriber_max_borrowed_samples",
            QOS.subscriber_max_borrowed_samples,
            found.subscriber_max_borrowed_samples(),
        ),
        ("history_size", QOS.history_size, found.history_size()),
    ];
    for (setting, want, got) in checks {
        if want != got {
            return Err(foreign(service, &format!("QoS {setting}"), want, got));
        }
    }
    if found.has_safe_overflow() != QOS.safe_overflow {
        return Err(foreign(service, "QoS safe_overflow", QOS.safe_overflow, found.has_safe_overflow()));
    }
    Ok(())
}

/// Compares a service's payload type and attributes with the contract's, naming the first that differs.
fn verify_static<T: Payload>(
    service: &str,
    found: &iceoryx2::service::static_config::StaticConfig,
    period_ns: u64,
    timing: &str,
) -> Result<(), IpcError> {
    let MessagingPattern::PublishSubscribe(ps) = found.messaging_pattern() else {
        return Err(foreign(
            service,
            "messaging pattern",
            "publish-subscribe",
            format!("{:?}", found.messaging_pattern()),
        ));
    };
    let payload = ps.message_type_details().payload;
    let (name, size, align) = (payload.type_name().to_string(), payload.size(), payload.alignment());
    let (want_size, want_align) = (std::mem::size_of::<T>(), std::mem::align_of::<T>());
    if name != T::TYPE_NAME || size != want_size || align != want_align {
        return Err(foreign(
            service,
            "payload type",
            format!("{} (size {want_size}, alignment {want_align})", T::TYPE_NAME),
            format!("{name} (size {size}, alignment {align})"),
        ));
    }
    let user_header = ps.message_type_details().user_header;
    if user_header.size() != 0 {
        return Err(foreign(
            service,
            "user header",
            "none (size 0)",
            format!("{} (size {})", user_header.type_name(), user_header.size()),
        ));
    }
    verify_qos(service, ps)?;
    verify_attributes(service, found.attributes(), T::TYPE_NAME, period_ns, timing)
}

fn verify_attributes(
    service: &str,
    found: &AttributeSet,
    type_name: &str,
    period_ns: u64,
    timing: &str,
) -> Result<(), IpcError> {
    for (key, want) in attributes(type_name, period_ns, timing) {
        let values: Vec<String> =
            found.iter().filter(|a| a.key().as_bytes() == key.as_bytes()).map(|a| a.value().to_string()).collect();
        if values != [want.clone()] {
            let got = if values.is_empty() { "missing".to_string() } else { format!("`{}`", values.join("`, `")) };
            return Err(foreign(service, &format!("attribute `{key}`"), format!("`{want}`"), got));
        }
    }
    Ok(())
}

/// When iceoryx2 refused to open an existing service, reads its static configuration to say which setting
/// differs; None when it cannot be read (then iceoryx2's own error is reported).
fn explain_refusal<T: Payload>(
    node: &Node<Svc>,
    service_name: &ServiceName,
    name: &str,
    period_ns: u64,
    timing: &str,
) -> Option<IpcError> {
    let details = <Svc as iceoryx2::service::Service>::details(
        service_name,
        node.config(),
        iceoryx2::service::messaging_pattern::MessagingPattern::PublishSubscribe,
    )
    .ok()??;
    verify_static::<T>(name, &details.static_details, period_ns, timing).err()
}

/// The service name and the verifier requiring each of `attributes` (key, value), for opening a turret
/// service; a name or attribute iceoryx2 cannot take is an error naming the service.
pub(crate) fn name_and_verifier(
    name: &str,
    attributes: &[(&'static str, String)],
) -> Result<(ServiceName, AttributeVerifier), IpcError> {
    let service_name = ServiceName::new(name)
        .map_err(|e| IpcError::BadName { service: name.to_string(), reason: format!("{e:?}") })?;
    let mut verifier = AttributeVerifier::new();
    for (key, value) in attributes {
        let bad = |e: String| IpcError::Service { service: name.to_string(), reason: format!("attribute {key}: {e}") };
        let k = AttributeKey::try_from(*key).map_err(|e| bad(format!("{e:?}")))?;
        let v = AttributeValue::try_from(value.as_str()).map_err(|e| bad(format!("{e:?}")))?;
        verifier = verifier.require(&k, &v).map_err(|e| bad(format!("{e:?}")))?;
    }
    Ok((service_name, verifier))
}

/// Opens (or creates) the publish-subscribe service `name` with THE QoS of every turret service ([`QOS`]) and
/// the contract attributes ([`attributes`]), then verifies that what it opened is exactly that: a service that
/// another process created first with other settings (e.g. iceoryx2's defaults of 2 publishers) is refused with
/// [`IpcError::Foreign`] naming the setting, so it cannot lift the one-publisher rule.
pub fn open_service<T: Payload>(
    node: &Node<Svc>,
    name: &str,
    period_ns: u64,
) -> Result<PubSubFactory<Svc, T, ()>, IpcError> {
    open_service_timed(node, name, period_ns, TIMING_NEXT_PERIOD)
}

/// [`open_service`] for a run of `timing` ([`TIMING_NEXT_PERIOD`] or [`TIMING_SAME_PERIOD`]): a service of the
/// other timing is refused naming `turret.timing`, so the two sides of a pair never run different timings.
pub fn open_service_timed<T: Payload>(
    node: &Node<Svc>,
    name: &str,
    period_ns: u64,
    timing: &str,
) -> Result<PubSubFactory<Svc, T, ()>, IpcError> {
    let (service_name, verifier) = name_and_verifier(name, &attributes(T::TYPE_NAME, period_ns, timing))?;
    let opened = node
        .service_builder(&service_name)
        .publish_subscribe::<T>()
        .max_publishers(QOS.max_publishers)
        .max_subscribers(QOS.max_subscribers)
        .max_nodes(QOS.max_nodes)
        .subscriber_max_buffer_size(QOS.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(QOS.subscriber_max_borrowed_samples)
        .history_size(QOS.history_size)
        .enable_safe_overflow(QOS.safe_overflow)
        .open_or_create_with_attributes(&verifier);
    let service = match opened {
        Ok(s) => s,
        Err(e) => {
            return Err(explain_refusal::<T>(node, &service_name, name, period_ns, timing)
                .unwrap_or_else(|| IpcError::Service { service: name.to_string(), reason: format!("{e:?}") }));
        }
    };
    // iceoryx2 opens a service whose limits are at least those requested: 2 publishers satisfy a request for
    // 1. The contract needs them equal.
    verify_qos(name, service.static_config())?;
    verify_attributes(name, service.attributes(), T::TYPE_NAME, period_ns, timing)?;
    Ok(service)
}

/// The one publisher of service `name`; a second one is refused with [`IpcError::PublisherTaken`].
pub fn create_publisher<T: Payload>(
    service: &PubSubFactory<Svc, T, ()>,
    name: &str,
) -> Result<Publisher<Svc, T, ()>, IpcError> {
    service.publisher_builder().max_loaned_samples(1).create().map_err(|e| match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => IpcError::PublisherTaken { service: name.to_string() },
        other => IpcError::Port { service: name.to_string(), reason: format!("{other:?}") },
    })
}

/// A subscriber of service `name` with the contract's buffer.
pub fn create_subscriber<T: Payload>(
    service: &PubSubFactory<Svc, T, ()>,
    name: &str,
) -> Result<Subscriber<Svc, T, ()>, IpcError> {
    service
        .subscriber_builder()
        .buffer_size(SUBSCRIBER_BUFFER)
        .create()
        .map_err(|e| IpcError::Port { service: name.to_string(), reason: format!("{e:?}") })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_measurement_crosses_the_wire_unchanged() {
        let m = Measurement::from_fields(&[0.25, 1.0, -2.0, 3.0, -4.0, 0.5, -0.5, 0.125, -0.125, 7.0, -7.0]);
        let s = StateSample::new(9, 4, &m);
        assert_eq!((s.seq, s.step, s.t_sample_ns, s.flags, s.applied_u_v), (9, 4, 0, 0, [0.0; 2]));
        assert_eq!(s.measurement(), m);
    }

    #[test]
    fn names() {
        assert_eq!(state_service_name("t1"), "t1/state");
        assert_eq!(command_service_name("t1"), "t1/command");
    }

    #[test]
    fn samples_are_pointer_free_and_padded_explicitly() {
        assert_eq!(std::mem::size_of::<StateSample>() % 8, 0);
        assert_eq!(std::mem::size_of::<CommandSample>(), 8 * 7 + 8);
    }

    const PERIOD: u64 = 1_000_000;

    fn foreign_prefix(test: &str) -> String {
        format!("ipc-types-{test}-{}", std::process::id())
    }

    #[test]
    fn a_foreign_service_with_default_qos_is_refused_naming_the_setting() {
        // A process that creates <prefix>/command first with iceoryx2's defaults (2 publishers, 8 subscribers).
        let name = command_service_name(&foreign_prefix("qos"));
        let node = create_node("ipc_types_foreign").unwrap();
        let sn = ServiceName::new(&name).unwrap();
        let _foreign = node.service_builder(&sn).publish_subscribe::<CommandSample>().create().unwrap();
        let err = open_service::<CommandSample>(&node, &name, PERIOD).unwrap_err();
        match &err {
            IpcError::Foreign { service, setting, expected, found } => {
                assert_eq!(service, &name);
                assert_eq!(setting, "QoS max_publishers");
                assert_eq!((expected.as_str(), found.as_str()), ("1", "2"));
            }
            other => panic!("expected a Foreign refusal, got {other:?}"),
        }
        assert_eq!(err.exit_code(), 2);
        let msg = err.to_string();
        assert!(msg.contains(&name) && msg.contains("max_publishers"), "{msg}");
    }

    /// A state service builder with exactly the contract's QoS, as a foreign process (or an old driver) would
    /// set it up.
    fn contract_qos(
        node: &Node<Svc>,
        sn: &ServiceName,
    ) -> iceoryx2::service::builder::publish_subscribe::Builder<StateSample, (), Svc> {
        node.service_builder(sn)
            .publish_subscribe::<StateSample>()
            .max_publishers(1)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(SUBSCRIBER_BUFFER)
            .history_size(0)
            .enable_safe_overflow(true)
    }

    #[test]
    fn a_foreign_service_with_the_contract_qos_but_no_attributes_is_refused() {
        let name = state_service_name(&foreign_prefix("attrs"));
        let node = create_node("ipc_types_foreign_attrs").unwrap();
        let sn = ServiceName::new(&name).unwrap();
        let _foreign = contract_qos(&node, &sn).create().unwrap();
        let err = open_service::<StateSample>(&node, &name, PERIOD).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, IpcError::Foreign { .. }), "{err:?}");
        assert!(msg.contains(&name) && msg.contains("attribute `turret.contract_version`"), "{msg}");
    }

    #[test]
    fn another_timing_is_refused_naming_the_attribute() {
        let name = state_service_name(&foreign_prefix("timing"));
        let node = create_node("ipc_types_timing").unwrap();
        let _ours = open_service_timed::<StateSample>(&node, &name, PERIOD, TIMING_NEXT_PERIOD).unwrap();
        let err = open_service_timed::<StateSample>(&node, &name, PERIOD, TIMING_SAME_PERIOD).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("attribute `turret.timing`") && msg.contains("same-period"), "{msg}");
        assert_eq!(err.exit_code(), 2);
    }

    #[test]
    fn a_version_1_driver_is_refused_naming_the_contract_version() {
        // A version-1 driver's attributes: its version and no `turret.timing`.
        let name = state_service_name(&foreign_prefix("v1"));
        let node = create_node("ipc_types_v1").unwrap();
        let v1: Vec<(&'static str, String)> = attributes(StateSample::TYPE_NAME, PERIOD, TIMING_NEXT_PERIOD)
            .into_iter()
            .filter(|(k, _)| *k != "turret.timing")
            .map(|(k, v)| if k == "turret.contract_version" { (k, "1".to_string()) } else { (k, v) })
            .collect();
        let (sn, _) = name_and_verifier(&name, &v1).unwrap();
        let mut spec = iceoryx2::service::attribute::AttributeSpecifier::new();
        for (k, v) in &v1 {
            spec = spec
                .define(&AttributeKey::try_from(*k).unwrap(), &AttributeValue::try_from(v.as_str()).unwrap())
                .unwrap();
        }
        let _driver = contract_qos(&node, &sn).create_with_attributes(&spec).unwrap();
        let err = open_service::<StateSample>(&node, &name, PERIOD).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("attribute `turret.contract_version`") && msg.contains("`2`"), "{msg}");
    }

    #[test]
    fn another_period_is_refused_naming_the_attribute() {
        let name = state_service_name(&foreign_prefix("period"));
        let node = create_node("ipc_types_period").unwrap();
        let _ours = open_service::<StateSample>(&node, &name, PERIOD).unwrap();
        let err = open_service::<StateSample>(&node, &name, 2 * PERIOD).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("attribute `turret.period_ns`") && msg.contains("2000000"), "{msg}");
    }

    /// A same-sized payload of another layout version (what a stale or foreign driver would bring).
    #[derive(Debug, Clone, Copy, ZeroCopySend)]
    #[type_name("turret::StateSample.v0")]
    #[repr(C)]
    struct OldState {
        words: [u64; 19],
    }

    #[test]
    fn a_payload_of_another_layout_version_is_refused_naming_both_types() {
        assert_eq!(std::mem::size_of::<OldState>(), std::mem::size_of::<StateSample>());
        let name = state_service_name(&foreign_prefix("layout"));
        let node = create_node("ipc_types_layout").unwrap();
        let sn = ServiceName::new(&name).unwrap();
        let _foreign = node.service_builder(&sn).publish_subscribe::<OldState>().create().unwrap();
        let err = open_service::<StateSample>(&node, &name, PERIOD).unwrap_err();
        match &err {
            IpcError::Foreign { service, setting, expected, found } => {
                assert_eq!(service, &name);
                assert_eq!(setting, "payload type");
                assert!(expected.starts_with("turret::StateSample.v1 (size 152"), "{expected}");
                assert!(found.starts_with("turret::StateSample.v0 (size 152"), "{found}");
            }
            other => panic!("expected a Foreign refusal, got {other:?}"),
        }
    }

    #[test]
    fn second_publisher_is_refused_naming_the_service() {
        let prefix = format!("ipc-types-test-{}", std::process::id());
        let name = command_service_name(&prefix);
        let node = create_node("ipc_types_test").unwrap();
        let service = open_service::<CommandSample>(&node, &name, PERIOD).unwrap();
        let first = create_publisher(&service, &name).unwrap();
        let node2 = create_node("ipc_types_test_2").unwrap();
        let service2 = open_service::<CommandSample>(&node2, &name, PERIOD).unwrap();
        let err = create_publisher(&service2, &name).unwrap_err();
        assert_eq!(err, IpcError::PublisherTaken { service: name.clone() });
        let msg = err.to_string();
        assert!(msg.contains(&name), "{msg}");
        // The first one still works and a subscriber on the other node receives.
        let sub = create_subscriber(&service2, &name).unwrap();
        let sample = first.loan_uninit().unwrap().write_payload(CommandSample { answers_seq: 7, ..Default::default() });
        sample.send().unwrap();
        let got = sub.receive().unwrap().expect("sample");
        assert_eq!(got.answers_seq, 7);
    }
}
