//! The setpoints received ahead of need, indexed by tick. Fixed-size: filling
//! and looking up never allocate.

use ipc_types::{Setpoint, SETPOINT_BUFFER};
use trajectory::Setpoint as Sp;

pub struct SetpointRing {
    slots: [Option<Setpoint>; SETPOINT_BUFFER],
    /// The newest setpoint handed to the loop (held when the next one is missing).
    last_used: Option<Setpoint>,
}

impl SetpointRing {
    pub fn new() -> Self {
        Self {
            slots: [None; SETPOINT_BUFFER],
            last_used: None,
        }
    }

    /// Stores `s`; returns false (and drops it) if any number is not finite.
    pub fn insert(&mut self, s: Setpoint) -> bool {
        let finite = s.t.is_finite()
            && [s.q_d, s.qd_d, s.qdd_d]
                .iter()
                .all(|v| v.iter().all(|x| x.is_finite()));
        if finite {
            self.slots[(s.seq % SETPOINT_BUFFER as u64) as usize] = Some(s);
        }
        finite
    }

    pub fn has(&self, tick: u64) -> bool {
        matches!(self.slots[(tick % SETPOINT_BUFFER as u64) as usize], Some(s) if s.seq == tick)
    }

    /// The setpoint for `tick`, or (`false`) the last one used if it has not
    /// arrived: holding the last reachable setpoint is the safe choice.
    pub fn take(&mut self, tick: u64) -> (Option<Sp>, bool) {
        let found = match self.slots[(tick % SETPOINT_BUFFER as u64) as usize] {
            Some(s) if s.seq == tick => Some(s),
            _ => None,
        };
        if let Some(s) = found {
            self.last_used = Some(s);
        }
        (self.last_used.map(to_sp), found.is_some())
    }
}

fn to_sp(s: Setpoint) -> Sp {
    Sp {
        q: s.q_d.into(),
        qd: s.qd_d.into(),
        qdd: s.qdd_d.into(),
    }
}
