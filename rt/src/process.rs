//! The RT-process skeleton both binaries run on (docs/design.md section 4, "Process conventions"): everything
//! of a run but the process's own cycle. In the order [`crate::run`] takes it (around the process's
//! [`crate::RtProcess`] methods):
//! 1. [`Shell::prepare`]: the output directory, the status file's reserved room, the stop handler;
//! 2. the process's outputs and its writer thread ([`crate::writer::spawn`]), before the RT set-up so the writer
//!    keeps SCHED_OTHER and every CPU;
//! 3. [`Shell::enter_rt`]: the RT settings (none in lock-step) and the `--require-rt` refusal, before any shared
//!    memory is touched;
//! 4. [`Ports::open`]: the iceoryx2 node, the dead nodes' clean-up, one publisher and one subscriber;
//!    [`Shell::watch_peer`]: this process's life lock and the peer-death watcher (run mode);
//! 5. [`Shell::enter_pool`]: the locked allocation pool, entered for the loop;
//! 6. the process's loop;
//! 7. [`Shell::write_error_faults`] and [`Shell::write_status`]: the status file, with the faults and counters
//!    every process reports; [`Shell::release_life`]: the orderly end, last.

use crate::cli::{Fail, fail};
use crate::life::{LifeHold, LifeSegment, Role};
use crate::peer::PeerWatch;
use crate::setup::RtRequest;
use crate::signal;
use anyhow::Context;
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use ipc_types::{Payload, Svc};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use turret_config::RtConfig;
use turret_telemetry::{Counter, FaultEvent, FaultKind, ProcessStatus, RtSettings};

/// Who a process is, in its outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// The program's name, the prefix of its every stderr line (`controller`, `plant-emu`).
    pub name: &'static str,
    /// Its name in the status file and the file's name, `<process>-status.json` (`controller`, `plant`).
    pub process: &'static str,
    /// Its iceoryx2 node name.
    pub node: &'static str,
}

/// Where a run ended, for the faults that the status file adds at the end.
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    /// Cycles run (the controller's commands, the plant's integrated periods).
    pub cycles: u64,
    /// The run's time at its end, s: the time of a stop by signal.
    pub t_s: f64,
    /// The time the process-wide faults (clock reads, the RT pool) are reported at, s.
    pub process_faults_t_s: f64,
    /// The exit reason's text (`turret_telemetry::ExitReason`).
    pub exit: String,
}

/// The skeleton's state over one run: who, in which mode, the RT settings in force.
#[derive(Debug)]
pub struct Shell {
    /// Who the process is.
    pub id: Identity,
    /// `--lockstep`: no clocks, no RT settings, no peer-death watcher.
    pub lockstep: bool,
    /// The output directory.
    pub out: PathBuf,
    /// The RT settings in force ([`crate::setup::none`] until [`Shell::enter_rt`]).
    pub rt: RtSettings,
    /// Why the locked pool could not be had, if so ([`crate::pool::install_default`]).
    pool_warning: Option<String>,
    /// This process's role in the life segment, held by the thread that runs the loop ([`Shell::watch_peer`]).
    life: Option<LifeHold>,
    /// Why the life segment could not be used, if so: the peer then sees our death, and we its, by pidfd only.
    life_warning: Option<String>,
}

impl Shell {
    /// Creates the output directory `out`, sets the status file's room aside (a full disk still gets a status)
    /// and installs the SIGINT/SIGTERM stop handler.
    pub fn prepare(id: Identity, out: &Path, lockstep: bool) -> Result<Shell, Fail> {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create output directory {}", out.display()))?;
        crate::cli::reserve_status(out, id.process)
            .with_context(|| format!("cannot set the status file's room aside in {}", out.display()))?;
        signal::install_stop_handler().map_err(|e| fail(1, e))?;
        Ok(Shell {
            id,
            lockstep,
            out: out.to_path_buf(),
            rt: crate::setup::none(),
            pool_warning: None,
            life: None,
            life_warning: None,
        })
    }

    /// The RT settings of the calling thread on `cpu` at SCHED_FIFO `priority`, with `rt`'s mlockall and
    /// cpu_dma_latency; in lock-step none, only a 1 ns timer slack so the polling hand-over is quick. Each
    /// setting that failed is said on stderr; with `rt.require_rt` any failure is a refusal (exit 2). On a
    /// refusal stop the writer ([`crate::writer::Writer::stop_with`]).
    pub fn enter_rt(&mut self, cpu: usize, priority: u8, rt: &RtConfig) -> Result<(), Fail> {
        if self.lockstep {
            let _ = nix::sys::prctl::set_timerslack(1);
            self.rt = crate::setup::none();
            return Ok(());
        }
        let guard = crate::setup::apply(&RtRequest {
            cpu,
            priority,
            mlockall: rt.mlockall,
            cpu_dma_latency: rt.cpu_dma_latency,
        });
        let s = crate::setup::record(&guard.settings);
        for f in &s.failures {
            eprintln!("{}: {f}", self.id.name);
        }
        if rt.require_rt && !s.failures.is_empty() {
            return Err(fail(2, "refusing to run without the RT settings above (--require-rt / rt.require_rt)"));
        }
        // Keep the guard (and /dev/cpu_dma_latency) for the whole run.
        std::mem::forget(guard);
        self.rt = s;
        Ok(())
    }

    /// Takes this process's `role` in the life segment of `rt`'s service prefix on the calling thread (the one
    /// that runs the loop, until [`Shell::release_life`] or the process's end), so that the peer sees our death
    /// at its start; then the peer-death watcher of the publisher on `ports`' subscribed service, on its own
    /// non-RT thread `thread_name`, by the peer's slot of the same segment where it holds one and by its pidfd.
    /// None in lock-step (the peer's silence there is the lock-step wait's business). A segment that cannot be
    /// used is said on stderr and in the status (`life_lock`); deaths are then seen by pidfd only.
    pub fn watch_peer<P: Payload, S: Payload>(
        &mut self,
        ports: &Ports<P, S>,
        thread_name: &str,
        role: Role,
        rt: &RtConfig,
    ) -> Result<Option<PeerWatch>, Fail> {
        if self.lockstep {
            return Ok(None);
        }
        let path = crate::life::segment_path(&rt.ipc_root_dir, &rt.service_prefix);
        // The watcher thread needs a mapping of its own: the hold is bound to this thread.
        let watched = LifeHold::acquire(&path, role).and_then(|hold| {
            self.life = Some(hold);
            LifeSegment::open(&path).map(|seg| (seg, role.other()))
        });
        let life = match watched {
            Ok(w) => Some(w),
            Err(e) => {
                let w = format!(
                    "life segment {} unusable for the {} role: {e}; deaths are seen by pidfd only (slower)",
                    path.display(),
                    role.name()
                );
                eprintln!("{}: {w}", self.id.name);
                self.life_warning = Some(w);
                None
            }
        };
        let dir = PublisherDirectory(ipc_types::peer::ServicePublisher::new(ports.sub_service.clone(), &ports.node));
        Ok(Some(PeerWatch::spawn_with_life(thread_name, dir, life).context("cannot start the peer watcher")?))
    }

    /// The orderly end of a run: gives this process's life-segment role back, so the peer reads the end that
    /// follows as an exit, not a crash (it then learns of it by pidfd). Without it the process's end releases
    /// the role as a death (an error exit is one, for the peer).
    pub fn release_life(&mut self) {
        if let Some(h) = self.life.take() {
            h.release();
        }
    }

    /// The locked TLSF pool for the loop (iceoryx2's per-loan Rc is its only use), entered on the calling thread
    /// until the scope is dropped. A pool that could not be had is said on stderr and reported in the status.
    pub fn enter_pool(&mut self) -> crate::pool::RtScope {
        self.pool_warning = crate::pool::install_default();
        if let Some(w) = &self.pool_warning {
            eprintln!("{}: {w}", self.id.name);
        }
        crate::pool::RtScope::enter()
    }

    /// One `write_error` fault per failed output (the run went on without it: an output is never
    /// worth the run), each said on stderr;
    /// `detail` adds what the process lost with that output.
    pub fn write_error_faults(
        &self,
        errors: &[String],
        cycle: u64,
        detail: impl Fn(&str) -> String,
    ) -> Vec<FaultEvent> {
        errors
            .iter()
            .map(|e| {
                eprintln!("{}: writing an output failed, the run went on without it: {e}", self.id.name);
                FaultEvent { t_s: 0.0, cycle, kind: FaultKind::WriteError.into(), detail: detail(e) }
            })
            .collect()
    }

    /// Writes `<process>-status.json`: `faults` (the process's own, then the write errors) followed by the stop
    /// signal, the process-wide faults, the RT settings that failed and a failed peer watcher; `counters` (the
    /// process's own) followed by the clock and pool counters and the fault list's `fault_counters`.
    pub fn write_status(
        &self,
        end: RunEnd,
        mut faults: Vec<FaultEvent>,
        counters: impl IntoIterator<Item = (Counter, u64)>,
        fault_counters: Vec<(String, u64)>,
        peer_watch: Option<&mut PeerWatch>,
    ) -> Result<(), Fail> {
        if let Some(sig) = signal::stop_signal() {
            faults.push(FaultEvent {
                t_s: end.t_s,
                cycle: end.cycles,
                kind: FaultKind::Signal.into(),
                detail: format!("stopped by {}", signal::signal_name(sig)),
            });
        }
        let process_faults =
            crate::process_faults().into_iter().chain(self.pool_warning.clone().map(|w| (FaultKind::RtSetting, w)));
        for (kind, detail) in process_faults {
            faults.push(FaultEvent { t_s: end.process_faults_t_s, cycle: end.cycles, kind: kind.into(), detail });
        }
        for f in &self.rt.failures {
            faults.push(FaultEvent { t_s: 0.0, cycle: 0, kind: FaultKind::RtSetting.into(), detail: f.clone() });
        }
        if let Some(w) = &self.life_warning {
            faults.push(FaultEvent { t_s: 0.0, cycle: 0, kind: FaultKind::LifeLock.into(), detail: w.clone() });
        }
        let mut deaths_by_lock = None;
        if let Some(detail) = peer_watch.and_then(|w| {
            w.stop();
            deaths_by_lock = Some(w.deaths_by_lock());
            w.fault()
        }) {
            faults.push(FaultEvent { t_s: 0.0, cycle: end.cycles, kind: FaultKind::PeerWatch.into(), detail });
        }
        let status = ProcessStatus {
            process: self.id.process.into(),
            mode: if self.lockstep { "lockstep" } else { "run" }.into(),
            rt: self.rt.clone(),
            cycles: end.cycles,
            counters: counters
                .into_iter()
                .chain([(Counter::ClockReadErrors, crate::clock_read_errors().0)])
                .chain(deaths_by_lock.map(|n| (Counter::PeerDeathsByLock, n)))
                .chain(crate::pool::status_counters())
                .map(|(k, v)| (k.as_str().to_string(), v))
                .chain(fault_counters)
                .collect(),
            faults,
            exit: end.exit,
        };
        crate::cli::write_status(&self.out, &status)
            .with_context(|| format!("cannot write the status file in {}", self.out.display()))?;
        Ok(())
    }
}

/// The exit reason of a run stopped by SIGINT/SIGTERM, None otherwise.
pub fn signal_exit() -> Option<String> {
    signal::stop_signal().map(|sig| format!("signal {}", signal::signal_name(sig)))
}

/// The peer watcher's directory ([`crate::peer::PeerDirectory`]) over iceoryx2: the process publishing on the
/// watched service, and its node's liveness by iceoryx2's own check.
#[derive(Debug)]
pub struct PublisherDirectory<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
    pub ipc_types::peer::ServicePublisher<T>,
);

impl<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static> crate::peer::PeerDirectory
    for PublisherDirectory<T>
{
    fn publisher(&mut self) -> Option<crate::peer::PeerProcess> {
        self.0.publisher().map(|(node, pid)| crate::peer::PeerProcess { node, pid })
    }
    fn node_alive(&mut self, node: u128) -> Option<bool> {
        self.0.node_alive(node)
    }
}

/// A process's iceoryx2 ports: one publisher (the one allowed on its service) and one subscriber of the peer's.
/// The field order is the drop order: the ports, then their services, then the node.
#[derive(Debug)]
pub struct Ports<P: Payload, S: Payload> {
    /// The subscriber of the peer's service.
    pub subscriber: Subscriber<Svc, S, ()>,
    /// The publisher of this process's service.
    pub publisher: Publisher<Svc, P, ()>,
    /// The peer's service (shared with the peer-death watcher).
    pub sub_service: Arc<PortFactory<Svc, S, ()>>,
    /// This process's service.
    pub pub_service: PortFactory<Svc, P, ()>,
    /// The node both services belong to.
    pub node: Node<Svc>,
    /// The published service's name.
    pub pub_name: String,
    /// The subscribed service's name.
    pub sub_name: String,
}

impl<P: Payload, S: Payload> Ports<P, S> {
    /// Creates the node under `rt.ipc_root_dir`, cleans the resources dead nodes left (a crashed earlier
    /// instance or peer), then opens and verifies service `pub_name` with its one publisher and `sub_name` with
    /// a subscriber. A foreign pre-created service is refused with its own exit code (2).
    pub fn open(id: &Identity, rt: &RtConfig, pub_name: String, sub_name: String) -> Result<Self, Fail> {
        let node = ipc_types::create_node_in(id.node, &rt.ipc_root_dir).map_err(|e| fail(1, e.to_string()))?;
        let (cleaned, failed) = ipc_types::cleanup_dead_nodes(&node);
        if cleaned > 0 {
            eprintln!("{}: cleaned the stale resources of {cleaned} dead iceoryx2 node(s)", id.name);
        }
        if failed > 0 {
            eprintln!("{}: could not clean the resources of {failed} dead iceoryx2 node(s)", id.name);
        }
        let pub_service = ipc_types::open_service_timed::<P>(&node, &pub_name, rt.period_ns, rt.timing_name())
            .map_err(|e| fail(e.exit_code(), e.to_string()))?;
        let publisher = ipc_types::create_publisher(&pub_service, &pub_name).map_err(|e| fail(1, e.to_string()))?;
        let sub_service = ipc_types::open_service_timed::<S>(&node, &sub_name, rt.period_ns, rt.timing_name())
            .map(Arc::new)
            .map_err(|e| fail(e.exit_code(), e.to_string()))?;
        let subscriber = ipc_types::create_subscriber(&sub_service, &sub_name).map_err(|e| fail(1, e.to_string()))?;
        Ok(Ports { subscriber, publisher, sub_service, pub_service, node, pub_name, sub_name })
    }
}
