//! The daemon's non-real-time side, one thread: it serves the control service
//! (iceoryx2 request-response), builds and configures laws (parsing,
//! allocation, loading state all happen here), hands them to the loop through a
//! bounded channel the loop polls with `try_recv`, takes back the laws swapped
//! out (so they are dropped here, not on the control thread), keeps the timing
//! histograms, publishes the per-tick telemetry and the stats topic, prints
//! the status line and writes the optional series CSV.
//!
//! The loop feeds it over a bounded channel with `try_send`. This thread never
//! blocks on that channel (it polls it every few ms), so a send from the loop
//! never has to wake anyone: no syscall on the tick.
//!
//! One module per concern: [`protocol`] (what the loop and this thread send
//! each other), [`service`] (the control service), [`stats`] (histograms,
//! windows, the stats topic), [`status_line`] and [`series`] (the CSV).

pub mod events;
pub mod protocol;
pub mod series;
pub mod service;
pub mod stats;
pub mod status_line;

use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TryRecvError};
use ipc_types::Namespace;
use scenario::ScenarioConfig;

pub use protocol::{state_buf, LoopCmd, Report, SwapCmd, TickRecord};
pub use stats::Stats;

use service::{Control, Server};
use stats::{Live, StatsTopic, TelemetryTopic, Window};
use status_line::StatusLine;

/// Longest time between two rounds of the supervisor (loop reports,
/// telemetry, stats, status line); a request ends the wait early.
const ROUND: Duration = Duration::from_millis(5);

pub struct Supervisor {
    pub cfg: ScenarioConfig,
    pub rx: Receiver<Report>,
    pub cmd_tx: Sender<LoopCmd>,
    pub namespace: Namespace,
    pub status_interval: Option<Duration>,
    pub series: Option<scenario::output::CheckedWriter>,
    pub default_blend_ticks: u32,
    /// Test hook (`--test-supervisor-stall-ms`): extra sleep per round.
    pub test_stall: Duration,
    /// Test hook (`--test-supervisor-wedge-after-s`): block for good then.
    pub test_wedge_after: Option<Duration>,
    /// The first `next_id` ids were used by scheduled swaps.
    pub next_id: u64,
    /// Per scheduled id, the parameters its swap's law was built with.
    pub scheduled_params: Vec<Option<toml::Table>>,
    /// The law running at start.
    pub law: String,
    /// Told once the control service is served (or why it cannot be).
    pub ready: std::sync::mpsc::Sender<anyhow::Result<()>>,
}

impl Supervisor {
    /// Runs until the loop says `Done`.
    pub fn run(self) -> Stats {
        let mut st = Stats::default();
        // Without the control service the daemon does not start (one active
        // commander per namespace); without the stats topic it still controls.
        let node = ipc_types::create_node("controller-daemon-supervisor")
            .map_err(|e| tracing::warn!("control service unavailable (no swaps from armctl): {e}"))
            .ok();
        let server = match Server::open(node.as_ref(), &self.namespace) {
            Ok(s) => s,
            Err(e) => {
                let _ = self.ready.send(Err(e.into()));
                return st;
            }
        };
        let _ = self.ready.send(Ok(()));
        let topic = node
            .as_ref()
            .and_then(|n| StatsTopic::open(n, &self.namespace));
        let mut event_topic = node
            .as_ref()
            .and_then(|n| events::Topic::open(n, &self.namespace));
        let telemetry = node
            .as_ref()
            .and_then(|n| TelemetryTopic::open(n, &self.namespace));
        // Requests wake this thread (clients notify after sending); without
        // the event it still serves them every round.
        let wake = node.as_ref().and_then(|n| {
            ipc_types::control_wake(n, &self.namespace, true)
                .map_err(|e| {
                    tracing::warn!(
                        "control wake-up unavailable (requests wait up to one round): {e}"
                    )
                })
                .ok()
        });

        // The external law's services, for a law process to open (it never
        // creates them), held for the run.
        let _external = node.as_ref().and_then(|n| {
            crate::external::Services::create(n, &self.namespace)
                .map_err(|e| tracing::warn!("the external law is unavailable: {e}"))
                .ok()
        });
        let mut control = Control::new(
            self.cfg,
            self.namespace.clone(),
            self.cmd_tx,
            self.next_id,
            self.default_blend_ticks,
            &self.law,
        );
        control.scheduled_params = self.scheduled_params;
        let mut live = Live::new(&self.law);
        let mut window = Window::default();
        let mut line = StatusLine::new(self.status_interval);
        let mut series = self.series.map(series::Series::new);
        let mut last_stats = Instant::now();
        let started = Instant::now();
        // Requests wait (in the service's buffer, within their clients'
        // timeouts) until the loop is up: see `Report::LoopUp`.
        let mut loop_up = false;
        loop {
            if self
                .test_wedge_after
                .is_some_and(|w| started.elapsed() >= w)
            {
                tracing::warn!("test hook: the supervisor thread blocks for good now");
                loop {
                    std::thread::park();
                }
            }
            match &wake {
                Some(w) => {
                    if w.wait_until(rt_timing::now_ns() + ROUND.as_nanos() as u64) {
                        st.control_wakeups += 1;
                    }
                }
                None => std::thread::sleep(ROUND),
            }
            if !self.test_stall.is_zero() {
                std::thread::sleep(self.test_stall);
            }
            let read = telemetry.as_ref().filter(|t| t.has_subscribers());
            // Reports from the loop first, so replies name the newest tick.
            loop {
                match self.rx.try_recv() {
                    Ok(Report::Tick(r)) => {
                        if let Some(t) = read {
                            t.publish(&r, &mut st);
                        }
                        st.record(&r);
                        window.record(&r);
                        line.record(&r);
                        if let Some(s) = series.as_mut() {
                            s.record(&r);
                        }
                        live.record(&r);
                    }
                    Ok(Report::LoopUp) => loop_up = true,
                    Ok(Report::Done) | Err(TryRecvError::Disconnected) => {
                        st.final_safe_state = live.safe.map(|c| c.as_str());
                        for (req, reply) in control.stopping(live.tick) {
                            service::answer(req, &reply);
                        }
                        if let Some(t) = event_topic.as_mut() {
                            t.publish(&mut control.events);
                        }
                        if let Some(s) = series.take() {
                            st.outputs_failed.extend(s.finish(Some(live.tick)));
                        }
                        return st;
                    }
                    Ok(report) => {
                        if let Some((req, reply)) = control.on_report(report, &mut live, &mut st) {
                            service::answer(req, &reply);
                        }
                    }
                    Err(TryRecvError::Empty) => break,
                }
            }
            if last_stats.elapsed() >= Duration::from_secs(1) {
                if let Some(t) = &topic {
                    t.publish(window.stats(&live, st.swaps.len() as u64));
                }
                window.reset();
                last_stats = Instant::now();
            }
            if loop_up {
                server.serve(&mut control, &live, &mut st);
            }
            if let Some(t) = event_topic.as_mut() {
                t.publish(&mut control.events);
            }
            line.maybe_print(&live, &st, &mut std::io::stdout());
        }
    }
}
