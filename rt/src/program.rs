//! The one start-up and shut-down sequence of both real-time processes: [`run`] takes the skeleton's steps
//! ([`crate::process`], in the order of its doc comment) around what a process adds, the [`RtProcess`] it is
//! given: its outputs, what it builds on its ports, its loop and its end. The two `main.rs` keep only those.

use crate::cli::Fail;
use crate::hlog::HlogStorage;
use crate::life::Role;
use crate::peer::PeerWatch;
use crate::process::{Identity, Ports, RunEnd, Shell};
use crate::ring::Producer;
use crate::writer::{Sink, Written};
use anyhow::Context;
use ipc_types::Payload;
use std::path::Path;
use turret_config::RtConfig;
use turret_telemetry::{Counter, FaultEvent};

/// Where and how a process runs: what the skeleton's steps need of it.
#[derive(Debug)]
pub struct Place<'a> {
    /// Who it is.
    pub id: Identity,
    /// `--lockstep`: no clocks, no RT settings, no peer-death watcher.
    pub lockstep: bool,
    /// The output directory.
    pub out: &'a Path,
    /// The CPU and SCHED_FIFO priority of its loop thread.
    pub cpu: usize,
    /// The loop thread's SCHED_FIFO priority.
    pub priority: u8,
    /// The RT settings asked for, the IPC root and service prefix.
    pub rt: &'a RtConfig,
    /// The service it publishes on, and the peer's it subscribes to.
    pub pub_name: String,
    /// The peer's service.
    pub sub_name: String,
    /// Its role in the life segment.
    pub role: Role,
    /// The writer thread's name.
    pub writer_thread: &'static str,
    /// The peer watcher thread's name.
    pub peer_thread: &'static str,
}

/// What a process reports at its end: the status file's content besides what the skeleton adds, and the exit
/// code.
#[derive(Debug)]
pub struct Ending {
    /// Where the run ended.
    pub end: RunEnd,
    /// Its own faults and events (the writer's list, the write errors).
    pub faults: Vec<FaultEvent>,
    /// Its own counters, in the order the status lists them.
    pub counters: Vec<(Counter, u64)>,
    /// The exit code.
    pub code: u8,
}

/// One real-time process on the shell. [`run`] calls these in order; each is the process's own part of the
/// step it is named after.
pub trait RtProcess {
    /// The one fixed record its loop puts into the ring per cycle.
    type Record: Copy + Send + 'static;
    /// Its writer thread's sink.
    type Sink: Sink<Self::Record> + 'static;
    /// What it publishes.
    type Pub: Payload;
    /// What its peer publishes.
    type Sub: Payload;
    /// How its loop ended.
    type LoopEnd;

    /// Where and how it runs.
    fn place(&self) -> Place<'_>;
    /// Step 2: its outputs (the sink and the interval logs), created before the writer thread.
    fn outputs(&mut self) -> Result<(Self::Sink, HlogStorage), Fail>;
    /// Step 2, with the writer running: its other non-RT threads (they too keep SCHED_OTHER). None by default.
    fn spawn_helpers(&mut self) -> Result<(), Fail> {
        Ok(())
    }
    /// Step 4, the ports open and the peer watched (run mode): what it builds on them (its cycle, a first
    /// state). An error stops the writer and ends the run.
    fn connect(&mut self, ports: &Ports<Self::Pub, Self::Sub>, peer: Option<&PeerWatch>) -> Result<(), Fail>;
    /// Step 6: the loop, on the calling (RT) thread inside the locked pool: no allocation, lock, print or panic.
    fn run_loop(&mut self, ports: &Ports<Self::Pub, Self::Sub>, producer: &mut Producer<Self::Record>)
    -> Self::LoopEnd;
    /// After the loop, out of the pool, before the writer ends: what it tells its peer and itself of the end.
    fn after_loop(&mut self, ports: &Ports<Self::Pub, Self::Sub>, end: &mut Self::LoopEnd);
    /// Step 7: its part of the status file from what the writer collected (`written`'s fault counters are the
    /// skeleton's), and its exit code.
    fn ending(
        &mut self,
        shell: &Shell,
        end: Self::LoopEnd,
        written: Written<<Self::Sink as Sink<Self::Record>>::Output>,
    ) -> Ending;
    /// After the status file is written: what it says on stderr of the run's end.
    fn after_status(&self) {}
}

/// Runs process `p`: [`Shell::prepare`]; `p`'s outputs and the writer thread, then its helpers;
/// [`Shell::enter_rt`]; [`Ports::open`]; [`Shell::watch_peer`]; `p`'s connection; [`Shell::enter_pool`] and
/// `p`'s loop; `p`'s end of the loop; the writer's end; the status file ([`Shell::write_status`]); the ports'
/// and the watcher's end, then [`Shell::release_life`]. Returns the exit code.
pub fn run<P: RtProcess>(mut p: P) -> Result<u8, Fail> {
    let (id, lockstep, writer_thread) = {
        let place = p.place();
        (place.id, place.lockstep, place.writer_thread)
    };
    let mut shell = Shell::prepare(id, p.place().out, lockstep)?;

    // Outputs and the writer thread, spawned before the RT set-up so it keeps SCHED_OTHER and all CPUs.
    let (sink, hlogs) = p.outputs()?;
    let mut writer =
        crate::writer::spawn::<P::Record, _>(writer_thread, sink, hlogs).context("cannot start the writer thread")?;
    p.spawn_helpers()?;

    let entered = {
        let place = p.place();
        shell.enter_rt(place.cpu, place.priority, place.rt)
    };
    if let Err(refusal) = entered {
        drop(p);
        return Err(writer.stop_with(refusal));
    }

    // Ports after the RT set-up, so --require-rt refuses before touching shared memory.
    let ports = {
        let place = p.place();
        Ports::<P::Pub, P::Sub>::open(&id, place.rt, place.pub_name, place.sub_name)?
    };
    // Our life lock for the peer to watch; the peer's death seen from its process (its life lock, else a pidfd
    // of its publisher's), off the RT thread.
    let mut peer_watch = {
        let place = p.place();
        shell.watch_peer(&ports, place.peer_thread, place.role, place.rt)?
    };
    if let Err(e) = p.connect(&ports, peer_watch.as_ref()) {
        return Err(writer.stop_with(e));
    }

    let producer = &mut writer.producer;
    // The loop allocates from the locked TLSF pool (iceoryx2's per-loan Rc), nothing else.
    let rt_alloc = shell.enter_pool();
    let mut end = p.run_loop(&ports, producer);
    drop(rt_alloc);
    p.after_loop(&ports, &mut end);

    let mut written = writer.finish()?;
    let fault_counters = std::mem::take(&mut written.fault_counters);
    let Ending { end, faults, counters, code } = p.ending(&shell, end, written);
    shell.write_status(end, faults, counters, fault_counters, peer_watch.as_mut())?;
    p.after_status();
    drop(peer_watch);
    drop(ports);
    shell.release_life();
    Ok(code)
}
