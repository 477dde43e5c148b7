//! Zero-copy samples exchanged between `controller` and `plant-emu`, their service names and QoS.
//!
//! - [`StateSample`]: what the plant publishes at every tick t_k (the joint state, the road excitation as an
//!   IMU gives it, what it applies, and its own timing);
//! - [`CommandSample`]: the controller's answer to one state;
//! - [`state_service_name`] / [`command_service_name`]: `<prefix>/state`, `<prefix>/command`;
//! - [`open_service`]: the ONE place the publish-subscribe QoS is set, called by both sides;
//! - [`create_publisher`]: refuses a second publisher on a service with a message naming it;
//! - [`Grid`]: the shared time grid t_k = k T on CLOCK_MONOTONIC.

use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt;

mod receive;
pub use receive::{Drained, drain_newest};

/// The iceoryx2 service flavour of every turret service (inter-process, shared memory).
pub type Svc = ipc::Service;

/// State flag bits ([`StateSample::flags`]).
pub mod state_flags {
    /// The model clock is frozen at step 0: no command has arrived yet.
    pub const FROZEN: u32 = 1 << 0;
    /// `round_trip_ns` holds the round trip of the previous command.
    pub const ROUND_TRIP_VALID: u32 = 1 << 1;
    /// The plant is applying its safe command (its watchdog fired).
    pub const SAFE_APPLIED: u32 = 1 << 2;
    /// Lock-step mode: no clocks, timestamps are model time.
    pub const LOCKSTEP: u32 = 1 << 3;
}

/// Command flag bits ([`CommandSample::flags`]).
pub mod command_flags {
    /// The controller's run is over; the plant stops cleanly.
    pub const END_OF_RUN: u32 = 1 << 0;
    /// This is the safe command (0 V), not the law's output.
    pub const SAFE_COMMAND: u32 = 1 << 1;
}

/// One sample of the plant, published at tick `seq`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("turret::StateSample")]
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
    pub theta_rad: [f64; 2],
    pub theta_dot_rad_s: [f64; 2],
    pub theta_bar_rad: [f64; 2],
    pub theta_bar_dot_rad_s: [f64; 2],
    pub theta_bar_ddot_rad_s2: [f64; 2],
    /// Voltages [u_m, u_c] applied over the period that ended with this sample.
    pub applied_u_v: [f64; 2],
    /// The plant's wake-up latency of this tick, ns.
    pub plant_wake_ns: u64,
    /// Round trip of the previous command as the plant saw it (its publish stamp - its state's sample stamp).
    pub round_trip_ns: u64,
    pub flags: u32,
    pub reserved: u32,
}

/// The controller's answer to one state.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("turret::CommandSample")]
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
    pub alpha_hat: f64,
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

/// What went wrong setting up a port, naming the service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IpcError {
    BadName {
        service: String,
        reason: String,
    },
    Service {
        service: String,
        reason: String,
    },
    /// A live publisher already owns the service (only one allowed).
    PublisherTaken {
        service: String,
    },
    Port {
        service: String,
        reason: String,
    },
    Node {
        reason: String,
    },
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IpcError::BadName { service, reason } => write!(f, "invalid service name `{service}`: {reason}"),
            IpcError::Service { service, reason } => write!(f, "cannot open service `{service}`: {reason}"),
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

/// Opens (or creates) the publish-subscribe service `name` with THE QoS of every turret service: one
/// publisher, small buffers, safe overflow (a slow reader loses old samples, never blocks the writer), no
/// history (a late joiner must not act on an old sample).
pub fn open_service<T: fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
) -> Result<PubSubFactory<Svc, T, ()>, IpcError> {
    let service_name = ServiceName::new(name)
        .map_err(|e| IpcError::BadName { service: name.to_string(), reason: format!("{e:?}") })?;
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .max_publishers(1)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .subscriber_max_borrowed_samples(SUBSCRIBER_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::Service { service: name.to_string(), reason: format!("{e:?}") })
}

/// The one publisher of service `name`; a second one is refused with [`IpcError::PublisherTaken`].
pub fn create_publisher<T: fmt::Debug + ZeroCopySend + 'static>(
    service: &PubSubFactory<Svc, T, ()>,
    name: &str,
) -> Result<Publisher<Svc, T, ()>, IpcError> {
    service.publisher_builder().max_loaned_samples(1).create().map_err(|e| match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => IpcError::PublisherTaken { service: name.to_string() },
        other => IpcError::Port { service: name.to_string(), reason: format!("{other:?}") },
    })
}

pub fn create_subscriber<T: fmt::Debug + ZeroCopySend + 'static>(
    service: &PubSubFactory<Svc, T, ()>,
    name: &str,
) -> Result<Subscriber<Svc, T, ()>, IpcError> {
    service
        .subscriber_builder()
        .buffer_size(SUBSCRIBER_BUFFER)
        .create()
        .map_err(|e| IpcError::Port { service: name.to_string(), reason: format!("{e:?}") })
}

/// The shared time grid: tick k at t_k = k T on CLOCK_MONOTONIC, no handshake needed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grid {
    pub period_ns: u64,
}

impl Grid {
    pub fn new(period_ns: u64) -> Self {
        assert!(period_ns > 0, "period must be positive");
        Self { period_ns }
    }

    /// t_k, ns.
    pub fn t_k(&self, k: u64) -> u64 {
        k.saturating_mul(self.period_ns)
    }

    /// The tick whose period [t_k, t_{k+1}) contains `t_ns`.
    pub fn tick_of(&self, t_ns: u64) -> u64 {
        t_ns / self.period_ns
    }

    /// Release instant of tick k with an offset `phase_ns` after t_k.
    pub fn release(&self, k: u64, phase_ns: u64) -> u64 {
        self.t_k(k).saturating_add(phase_ns)
    }

    /// First tick whose release (t_k + phase) is strictly after `t_ns`.
    pub fn next_release_tick(&self, t_ns: u64, phase_ns: u64) -> u64 {
        if t_ns < phase_ns {
            return 0;
        }
        (t_ns - phase_ns) / self.period_ns + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_ticks() {
        let g = Grid::new(1_000_000);
        assert_eq!(g.t_k(3), 3_000_000);
        assert_eq!(g.tick_of(3_999_999), 3);
        assert_eq!(g.tick_of(4_000_000), 4);
        assert_eq!(g.release(3, 500_000), 3_500_000);
        assert_eq!(g.next_release_tick(3_500_000, 500_000), 4);
        assert_eq!(g.next_release_tick(3_499_999, 500_000), 3);
        assert_eq!(g.next_release_tick(0, 500_000), 0);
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

    #[test]
    fn second_publisher_is_refused_naming_the_service() {
        let prefix = format!("ipc-types-test-{}", std::process::id());
        let name = command_service_name(&prefix);
        let node = create_node("ipc_types_test").unwrap();
        let service = open_service::<CommandSample>(&node, &name).unwrap();
        let first = create_publisher(&service, &name).unwrap();
        let node2 = create_node("ipc_types_test_2").unwrap();
        let service2 = open_service::<CommandSample>(&node2, &name).unwrap();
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
