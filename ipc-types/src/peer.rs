//! Who publishes on a service, from iceoryx2's own records: the publisher's node id carries the pid of the
//! process that created it, and iceoryx2's dead-node detection tells whether that node is still alive. The
//! peer-death watcher (turret_rt::peer) uses this; it works whatever the publishing process is.

use crate::Svc;
use iceoryx2::node::{Node, NodeState};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt::Debug;
use std::sync::Arc;

/// The publisher of one service (turret services allow exactly one).
#[derive(Debug)]
pub struct ServicePublisher<T: Debug + ZeroCopySend + 'static> {
    service: Arc<PubSubFactory<Svc, T, ()>>,
    config: iceoryx2::config::Config,
    last: Option<iceoryx2::identifiers::UniqueNodeId>,
}

impl<T: Debug + ZeroCopySend + 'static> ServicePublisher<T> {
    /// Watches `service`'s publisher, with `node`'s iceoryx2 configuration (its root directory) for the
    /// liveness checks.
    pub fn new(service: Arc<PubSubFactory<Svc, T, ()>>, node: &Node<Svc>) -> Self {
        Self { service, config: node.config().clone(), last: None }
    }

    /// (node id, pid) of the publisher registered now, None when there is none.
    pub fn publisher(&mut self) -> Option<(u128, i32)> {
        let mut found = None;
        self.service.dynamic_config().list_publishers(|p| {
            found = Some(p.node_id);
            CallbackProgression::Stop
        });
        let id = found?;
        let pid = id.pid::<Svc>().ok()?.value();
        self.last = Some(id);
        Some((id.value(), pid))
    }

    /// Whether the node `node` (one [`publisher`](Self::publisher) returned last) is alive by iceoryx2's
    /// dead-node detection; None when it cannot be told.
    pub fn node_alive(&mut self, node: u128) -> Option<bool> {
        let id = self.last.filter(|id| id.value() == node)?;
        match Node::<Svc>::state_of(&self.config, id) {
            Ok(Some(NodeState::Alive(_))) => Some(true),
            Ok(Some(NodeState::Dead(_))) | Ok(None) => Some(false),
            _ => None,
        }
    }
}
