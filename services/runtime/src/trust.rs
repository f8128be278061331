//! Which publishers a reader takes samples from.
//!
//! Every process of a user can open a dapf service and publish on it; iceoryx2 does not
//! stop it. A reader therefore checks who sent each sample: iceoryx2 names the publisher
//! (`publisher_id` in the sample header), the service's dynamic configuration names the
//! publisher's node, and the node id carries the process id. The process's parent decides:
//! the stages take inputs only from their siblings (processes the same supervisor started)
//! and from themselves, the stages take `config/live` only from their parent (the
//! supervisor), and the supervisor takes heartbeats only from its children. A sample from
//! any other process is refused and counted with the rejected samples.
//!
//! The verdict is cached per publisher: a new publisher costs one look-up of the service's
//! publishers and one read of `/proc/<pid>/stat`; every later sample costs a comparison.

use iceoryx2::identifiers::{UniqueNodeId, UniquePublisherId};
use iceoryx2::prelude::*;

/// The node that created `publisher`, from the port factory `service`'s list of
/// publishers; `None` when it is not (or no longer) listed. A macro because the port
/// factories of messages and frames share no trait that lists publishers.
macro_rules! publisher_node {
    ($service:expr, $publisher:expr) => {{
        let mut node = None;
        $service.dynamic_config().list_publishers(|details| {
            if details.publisher_id == $publisher {
                node = Some(details.node_id);
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        node
    }};
}
pub(crate) use publisher_node;

/// Whose samples a reader takes, besides its own process's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trust {
    /// Anyone's (a monitoring tool).
    Any,
    /// Those of processes with the same parent as this one: a stage's inputs from the
    /// other stages of its supervisor.
    Siblings,
    /// Those of this process's parent: a stage's `config/live` from its supervisor.
    Parent,
    /// Those of this process's children: the supervisor's heartbeats.
    Children,
}

/// Publishers remembered with their verdict; a new one replaces the oldest.
const CACHE: usize = 8;

/// The per-reader state of a [`Trust`] policy.
#[derive(Debug)]
pub(crate) struct Gate {
    trust: Trust,
    own_pid: i32,
    parent_pid: i32,
    known: [Option<(UniquePublisherId, bool)>; CACHE],
    next: usize,
}

impl Gate {
    pub(crate) fn new(trust: Trust) -> Self {
        Self {
            trust,
            own_pid: std::process::id() as i32,
            parent_pid: nix::unistd::getppid().as_raw(),
            known: [None; CACHE],
            next: 0,
        }
    }

    /// Whether a sample of `publisher` on `service` is to be taken; `node` finds the
    /// publisher's node (see [`publisher_node`]) the first time it is seen.
    pub(crate) fn admits(
        &mut self,
        service: &str,
        publisher: UniquePublisherId,
        node: impl FnOnce() -> Option<UniqueNodeId>,
    ) -> bool {
        if self.trust == Trust::Any {
            return true;
        }
        if let Some((_, verdict)) = self.known.iter().flatten().find(|(id, _)| *id == publisher) {
            return *verdict;
        }
        let pid = node().and_then(|n| n.pid::<ipc::Service>().ok().map(|p| p.value()));
        let verdict = pid.is_some_and(|pid| self.admits_pid(pid));
        if !verdict {
            tracing::warn!(
                service,
                publisher_pid = pid,
                trust = ?self.trust,
                "refusing the samples of a publisher this process does not trust"
            );
        }
        self.known[self.next] = Some((publisher, verdict));
        self.next = (self.next + 1) % CACHE;
        verdict
    }

    /// Whether the process `pid` is trusted; a process always trusts itself (a lockstep
    /// test runs several ports in one process).
    fn admits_pid(&self, pid: i32) -> bool {
        pid == self.own_pid
            || match self.trust {
                Trust::Any => true,
                Trust::Parent => pid == self.parent_pid,
                Trust::Siblings => self.parent_pid > 1 && parent_of(pid) == Some(self.parent_pid),
                Trust::Children => parent_of(pid) == Some(self.own_pid),
            }
    }
}

/// The parent of process `pid`, from `/proc/<pid>/stat` (the field after the command
/// name, which may itself hold spaces and parentheses).
fn parent_of(pid: i32) -> Option<i32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after_name = &stat[stat.rfind(')')? + 1..];
    after_name.split_whitespace().nth(1)?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parent_of_this_process_is_read_from_proc() {
        assert_eq!(
            parent_of(std::process::id() as i32),
            Some(nix::unistd::getppid().as_raw())
        );
        assert_eq!(parent_of(i32::MAX), None);
    }

    #[test]
    fn siblings_parents_and_children_are_told_apart() {
        let gate = |trust| Gate::new(trust);
        let own = std::process::id() as i32;
        let parent = nix::unistd::getppid().as_raw();
        assert!(gate(Trust::Siblings).admits_pid(own));
        assert!(gate(Trust::Parent).admits_pid(parent));
        assert!(gate(Trust::Parent).admits_pid(own));
        assert!(gate(Trust::Children).admits_pid(own));
        assert!(!gate(Trust::Parent).admits_pid(1));
        assert!(!gate(Trust::Children).admits_pid(parent));
        let mut child = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .unwrap();
        let child_pid = child.id() as i32;
        assert!(gate(Trust::Children).admits_pid(child_pid));
        assert!(!gate(Trust::Siblings).admits_pid(child_pid));
        child.kill().unwrap();
        child.wait().unwrap();
    }
}
