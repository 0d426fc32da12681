//! The domain's node table: every node iceoryx2 lists, by name, with its state and pids.

use std::collections::HashMap;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::stack::Stack;
use crate::StackError;

use super::*;

/// The nodes of the domain, by name: the ids of the alive ones, and whether a dead one
/// of that name is there.
#[derive(Debug, Default, Clone)]
pub struct NodeTable {
    pub(super) alive: HashMap<String, Vec<u128>>,
    pub(super) pids: HashMap<String, Vec<i32>>,
    pub(super) dead: HashMap<String, u32>,
}

pub(super) fn node_key(id: &iceoryx2::identifiers::UniqueNodeId) -> u128 {
    id.value()
}

impl NodeTable {
    /// Lists the nodes of `stack`'s domain.
    pub fn read(stack: &Stack) -> Result<Self, StackError> {
        Self::read_config(&stack.config)
    }

    /// Lists the nodes of the domain that `config` names.
    pub fn read_config(config: &iceoryx2::config::Config) -> Result<Self, StackError> {
        let mut table = Self::default();
        Node::<ipc::Service>::list(config, |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(details) = view.details() {
                        let name = details.name().as_str().to_owned();
                        table.pids.entry(name.clone()).or_default().push(details.process_id().value());
                        table.alive.entry(name).or_default().push(node_key(view.id()));
                    }
                }
                NodeState::Dead(view) => {
                    if let Some(details) = view.details() {
                        *table.dead.entry(details.name().as_str().to_owned()).or_default() += 1;
                    }
                }
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        })
        .map_err(StackError::on("listing the nodes of the domain"))?;
        Ok(table)
    }

    pub fn state(&self, name: &str) -> PeerState {
        if self.alive.get(name).is_some_and(|v| !v.is_empty()) {
            PeerState::Alive
        } else if self.dead.contains_key(name) {
            PeerState::Dead
        } else {
            PeerState::Absent
        }
    }

    /// Alive nodes of all names (the stack's own and outside readers).
    pub fn alive_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.alive.keys().cloned().collect();
        v.sort();
        v
    }

    /// Process ids of the alive nodes named `name`.
    pub fn pids(&self, name: &str) -> &[i32] {
        self.pids.get(name).map_or(&[], Vec::as_slice)
    }

    pub(super) fn owns(&self, name: &str, node: u128) -> bool {
        self.alive.get(name).is_some_and(|ids| ids.contains(&node))
    }
}
