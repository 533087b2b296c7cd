//! What the loop reads, writes and waits on, behind two small traits, as
//! ros2_control puts its hardware behind an interface: the iceoryx2 ports
//! and the monotonic clock in the daemon ([`IoxPorts`], [`RealHost`]), fakes
//! in the tests (`tests.rs`).

use control_laws::control_core::Clock;
use ipc_types::*;
use rt_timing::{now_ns, WaitMode};

/// The loop's messages in and out.
pub trait Ports {
    /// The next joint state in the queue, with its publisher's id.
    fn receive_state(&mut self) -> Option<(JointState, u128)>;
    /// The next setpoint in the queue, with its publisher's id.
    fn receive_setpoint(&mut self) -> Option<(Setpoint, u128)>;
    /// Opens the torque port. Lockstep opens it only once setpoint 0 is
    /// here: its publisher is the daemon's "ready" to the plant.
    fn open_torque(&mut self) -> Result<(), IpcError>;
    /// Whether the torque port is open (before: nothing is sent).
    fn torque_open(&self) -> bool;
    /// Publishes one torque command; false if it could not be sent.
    fn send_torque(&mut self, cmd: TorqueCommand) -> bool;
    /// Loans the next torque sample, off the critical path.
    fn prepare_torque(&mut self);
    /// Keeps the torque port warm while busy-waiting (connects newcomers).
    fn refresh_torque(&self);
    /// Wakes the plant: a torque is out.
    fn notify_torque(&self);
    /// Blocks until a joint state is notified, or `until_ns` (no spinning).
    fn wait_state(&self, until_ns: u64);
    /// Blocks until a setpoint is notified, or `until_ns`.
    fn wait_setpoint(&self, until_ns: u64);
}

/// Time and the stop request as the loop sees them. The core reads the same
/// clock (it is its [`Clock`]), so a fake host moves both.
pub trait Host: Clock + Clone {
    /// Waits for the absolute deadline (sleep, spin or hybrid); the wake instant.
    fn wait_until(&self, deadline_ns: u64) -> u64;
    /// One turn of a busy-wait.
    fn spin(&self) {
        core::hint::spin_loop();
    }
    /// A stop was asked for (SIGINT/SIGTERM).
    fn stop_requested(&self) -> bool;
    /// Which signal, for the summary's exit (`None`: none came).
    fn stop_signal(&self) -> Option<&'static str>;
}

/// CLOCK_MONOTONIC and the process's stop signals.
#[derive(Debug, Clone, Copy)]
pub struct RealHost {
    pub wait: WaitMode,
    pub hybrid_margin_ns: u64,
}

impl Clock for RealHost {
    #[inline]
    fn now_ns(&self) -> u64 {
        now_ns()
    }
}

impl Host for RealHost {
    #[inline]
    fn wait_until(&self, deadline_ns: u64) -> u64 {
        rt_timing::wait_until(deadline_ns, self.wait, self.hybrid_margin_ns)
    }
    #[inline]
    fn stop_requested(&self) -> bool {
        rt_timing::shutdown::requested()
    }
    fn stop_signal(&self) -> Option<&'static str> {
        rt_timing::shutdown::signal_name()
    }
}

type TorqueFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    iceoryx2::prelude::ipc::Service,
    TorqueCommand,
    (),
>;

/// The daemon's iceoryx2 ports. Every call into iceoryx2 is counted by the
/// allocation counter's `ipc` scope (its allocations are iceoryx2's, not ours).
pub struct IoxPorts {
    pub state_sub: Sub<JointState>,
    pub state_ev: Wake,
    pub sp_sub: Sub<Setpoint>,
    pub sp_ev: Wake,
    pub torque_pub: Option<Outbox<TorqueCommand>>,
    pub torque_ev: Wake,
    pub torque_svc: TorqueFactory,
    pub torque_name: String,
}

impl Ports for IoxPorts {
    #[inline]
    fn receive_state(&mut self) -> Option<(JointState, u128)> {
        crate::alloc_count::ipc(|| {
            self.state_sub
                .receive()
                .ok()
                .flatten()
                .map(|x| (*x, x.origin().value()))
        })
    }
    #[inline]
    fn receive_setpoint(&mut self) -> Option<(Setpoint, u128)> {
        crate::alloc_count::ipc(|| {
            self.sp_sub
                .receive()
                .ok()
                .flatten()
                .map(|x| (*x, x.origin().value()))
        })
    }
    fn open_torque(&mut self) -> Result<(), IpcError> {
        self.torque_pub = Some(Outbox::new(publisher(&self.torque_svc, &self.torque_name)?));
        Ok(())
    }
    #[inline]
    fn torque_open(&self) -> bool {
        self.torque_pub.is_some()
    }
    #[inline]
    fn send_torque(&mut self, cmd: TorqueCommand) -> bool {
        match self.torque_pub.as_mut() {
            Some(p) => crate::alloc_count::ipc(|| p.send(cmd)),
            None => false,
        }
    }
    #[inline]
    fn prepare_torque(&mut self) {
        if let Some(p) = self.torque_pub.as_mut() {
            crate::alloc_count::ipc(|| p.prepare());
        }
    }
    #[inline]
    fn refresh_torque(&self) {
        if let Some(p) = &self.torque_pub {
            crate::alloc_count::ipc(|| p.refresh());
        }
    }
    #[inline]
    fn notify_torque(&self) {
        let _ = crate::alloc_count::ipc(|| self.torque_ev.notifier.notify());
    }
    #[inline]
    fn wait_state(&self, until_ns: u64) {
        crate::alloc_count::ipc(|| self.state_ev.wait_until(until_ns));
    }
    #[inline]
    fn wait_setpoint(&self, until_ns: u64) {
        crate::alloc_count::ipc(|| self.sp_ev.wait_until(until_ns));
    }
}
