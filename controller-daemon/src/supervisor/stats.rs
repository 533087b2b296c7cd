//! What the supervisor knows about the run: the whole-run histograms and
//! records that go into the summary ([`Stats`]), the loop as of its newest
//! tick ([`Live`]), and the last second's distributions published once a
//! second on the stats topic ([`Window`]).

use iceoryx2::service::port_factory::PortFactory as _;
use ipc_types::api;
use ipc_types::{DistNs, GapCounts, LawName, LoopStats, SafeCause};
use rt_timing::watchdog::GapStats;
use rt_timing::{Distribution, Histogram};

use super::protocol::TickRecord;

pub use ipc_types::api::{Alarm, SwapRecord};

/// The whole run, handed back to `main` for the summary when the loop is done.
#[derive(Default)]
pub struct Stats {
    pub wake_lateness: Histogram,
    pub period: Histogram,
    pub compute: Histogram,
    pub state_age: Histogram,
    /// Work of ticks without a swap, and of the ticks on which a swap happened.
    pub work: Histogram,
    pub swap_work: Histogram,
    pub swaps: Vec<SwapRecord>,
    pub rejected_requests: u64,
    /// The same, by cause (`unknown_kind`, `text_not_utf8`, ..., `refused` for
    /// a well-formed request the daemon said no to).
    pub rejected_requests_by_cause: std::collections::BTreeMap<&'static str, u64>,
    pub alarms: Vec<Alarm>,
    pub takeovers: Vec<scenario::TakeoverEntry>,
    /// Safe states entered, in order: (tick, cause).
    pub safe_states: Vec<(u64, &'static str)>,
    /// The safe state latched at the end (None: running normally).
    pub final_safe_state: Option<&'static str>,
    /// Outputs that lost data (the series CSV).
    pub outputs_failed: Vec<scenario::output::OutputFailure>,
    /// Telemetry samples this thread could not publish (the loop counts its own).
    pub publish_failures: u64,
    /// Rounds a client's wake-up started early.
    pub control_wakeups: u64,
}

impl Stats {
    pub fn count_rejected(&mut self, cause: &'static str) {
        self.rejected_requests += 1;
        *self.rejected_requests_by_cause.entry(cause).or_default() += 1;
    }

    /// One tick into the run's histograms (no allocation: the buckets exist).
    pub fn record(&mut self, r: &TickRecord) {
        self.wake_lateness.record(r.lateness_ns.max(0) as u64);
        if r.period_ns > 0 {
            self.period.record(r.period_ns as u64);
        }
        self.compute.record(r.compute_ns);
        self.state_age.record(r.state_age_ns);
        if r.swap {
            self.swap_work.record(r.work_ns);
        } else {
            self.work.record(r.work_ns);
        }
    }

    /// The run's distributions as `status` shows them.
    pub fn timing(&self) -> api::LoopTiming {
        api::LoopTiming {
            wake_lateness_ns: dist(self.wake_lateness.summary()),
            period_ns: dist(self.period.summary()),
            compute_ns: dist(self.compute.summary()),
            state_age_ns: dist(self.state_age.summary()),
            tick_work_ns: dist(self.work.summary()),
            swap_tick_work_ns: dist(self.swap_work.summary()),
        }
    }
}

/// The loop as of its newest report: the running law, the latest tick's
/// counters, the latched safe state and alarm.
#[derive(Debug, Clone, Default)]
pub struct Live {
    pub law: String,
    pub tick: u64,
    pub t: f64,
    pub e: [f64; 2],
    pub last_swap_tick: Option<u64>,
    pub deadline_misses: u64,
    pub state_gaps: GapStats,
    pub setpoint_gaps: GapStats,
    pub dropped_records: u64,
    pub rejected_messages: u64,
    pub publish_failures: u64,
    /// The latched safe state, and the latest alarm (`law: fault`).
    pub safe: Option<SafeCause>,
    pub alarm: Option<String>,
}

impl Live {
    pub fn new(law: &str) -> Self {
        Self {
            law: law.to_string(),
            ..Self::default()
        }
    }

    /// The tick's counters are the loop's own totals: the newest one wins.
    pub fn record(&mut self, r: &TickRecord) {
        self.tick = r.tick;
        self.t = r.t;
        self.e = r.e;
        self.deadline_misses = r.deadline_misses;
        self.state_gaps = r.state_gaps;
        self.setpoint_gaps = r.setpoint_gaps;
        self.dropped_records = r.dropped_records;
        self.rejected_messages = r.rejected_messages;
        self.publish_failures = r.publish_failures;
    }
}

pub fn dist(d: Distribution) -> api::Dist {
    api::Dist {
        count: d.count,
        p50: d.p50,
        p99: d.p99,
        p999: d.p999,
        max: d.max,
    }
}

pub fn gaps(g: GapStats) -> api::Gaps {
    api::Gaps {
        bridged: g.bridged,
        over_grace: g.over_grace,
        bridged_checks: Some(g.bridged_checks),
        max_ns: g.max_ns,
        latched: g.latched,
    }
}

fn gap_counts(g: GapStats) -> GapCounts {
    GapCounts {
        bridged: g.bridged,
        over_grace: g.over_grace,
        max_ns: g.max_ns,
        latched: g.latched,
    }
}

fn dist_ns(d: Distribution) -> DistNs {
    DistNs {
        count: d.count,
        p50: d.p50,
        p99: d.p99,
        p999: d.p999,
        max: d.max,
    }
}

/// The last second's distributions, for the rolling summary.
#[derive(Default)]
pub struct Window {
    wake: Histogram,
    period: Histogram,
    compute: Histogram,
    age: Histogram,
    work: Histogram,
    max_abs_e: [f64; 2],
}

impl Window {
    /// Starts the next second in the same buffers: allocating five histograms
    /// a second made the daemon's RSS swing by ~0.9 MB as the allocator handed
    /// the pages back and took them again (seen in scripts/soak.sh).
    pub fn reset(&mut self) {
        for h in [
            &mut self.wake,
            &mut self.period,
            &mut self.compute,
            &mut self.age,
            &mut self.work,
        ] {
            h.reset();
        }
        self.max_abs_e = [0.0; 2];
    }

    pub fn record(&mut self, r: &TickRecord) {
        self.wake.record(r.lateness_ns.max(0) as u64);
        if r.period_ns > 0 {
            self.period.record(r.period_ns as u64);
        }
        self.compute.record(r.compute_ns);
        self.age.record(r.state_age_ns);
        self.work.record(r.work_ns);
        for j in 0..2 {
            self.max_abs_e[j] = self.max_abs_e[j].max(r.e[j].abs());
        }
    }

    /// The stats topic's sample: this window's distributions, the run's counters.
    pub fn stats(&self, s: &Live, swaps: u64) -> LoopStats {
        LoopStats {
            tick: s.tick,
            t: s.t,
            controller: LawName::new(&s.law),
            e: s.e,
            max_abs_e: self.max_abs_e,
            wake_lateness: dist_ns(self.wake.summary()),
            period: dist_ns(self.period.summary()),
            compute: dist_ns(self.compute.summary()),
            state_age: dist_ns(self.age.summary()),
            work: dist_ns(self.work.summary()),
            deadline_misses: s.deadline_misses,
            swaps,
            state_gaps: gap_counts(s.state_gaps),
            setpoint_gaps: gap_counts(s.setpoint_gaps),
            dropped_records: s.dropped_records,
            rejected_messages: s.rejected_messages,
            publish_failures: s.publish_failures,
            safe_state: s.safe.map_or(0, |c| c as u32),
            _pad: 0,
        }
    }
}

/// The stats topic's publisher (with its service, which must outlive it).
pub struct StatsTopic {
    _service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        iceoryx2::prelude::ipc::Service,
        LoopStats,
        (),
    >,
    publisher: ipc_types::Pub<LoopStats>,
}

impl StatsTopic {
    /// `None` (said once in the log) when the topic cannot be served: the
    /// daemon still controls, only `armctl stats`/`monitor` see nothing.
    pub fn open(node: &ipc_types::IpcNode, ns: &ipc_types::Namespace) -> Option<Self> {
        ipc_types::stats_service(node, ns)
            .and_then(|f| {
                ipc_types::publisher(&f, &ns.service(ipc_types::topic::STATS)).map(|p| Self {
                    _service: f,
                    publisher: p,
                })
            })
            .map_err(|e| tracing::warn!("stats topic unavailable (no armctl stats/monitor): {e}"))
            .ok()
    }

    pub fn publish(&self, s: LoopStats) {
        ipc_types::send(&self.publisher, s);
    }
}

/// The per-tick telemetry's publisher, on this thread: the loop only sends
/// the torque, so a subscriber that connects here (on the next send) or
/// leaves never costs the control thread anything.
pub struct TelemetryTopic {
    _service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        iceoryx2::prelude::ipc::Service,
        ipc_types::LoopTelemetry,
        (),
    >,
    publisher: ipc_types::Pub<ipc_types::LoopTelemetry>,
}

impl TelemetryTopic {
    /// `None` (said once in the log) when the topic cannot be served: the
    /// daemon still controls, only recorders and monitors see no telemetry.
    pub fn open(node: &ipc_types::IpcNode, ns: &ipc_types::Namespace) -> Option<Self> {
        ipc_types::telemetry_service(node, ns)
            .and_then(|f| {
                ipc_types::publisher(&f, &ns.service(ipc_types::topic::TELEMETRY)).map(|p| Self {
                    _service: f,
                    publisher: p,
                })
            })
            .map_err(|e| tracing::warn!("telemetry topic unavailable: {e}"))
            .ok()
    }

    /// Whether anyone reads the topic now. Asked once per round: with no
    /// subscriber a sample would only replace the history's last one, and in
    /// lockstep this thread's work is taken from the loop's two CPUs.
    pub fn has_subscribers(&self) -> bool {
        self._service.dynamic_config().number_of_subscribers() > 0
    }

    /// The tick's telemetry sample; a failed send is counted in `st`.
    pub fn publish(&self, r: &TickRecord, st: &mut Stats) {
        if !ipc_types::send(&self.publisher, r.telemetry()) {
            st.publish_failures += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(k: u64, e: [f64; 2], work_ns: u64, swap: bool) -> TickRecord {
        TickRecord {
            tick: k,
            t: k as f64 * 1e-3,
            e,
            lateness_ns: -5,
            period_ns: 1_000_000,
            compute_ns: 2_000,
            work_ns,
            swap,
            law: "pd",
            ..Default::default()
        }
    }

    #[test]
    fn the_window_covers_one_second_and_starts_empty_after_reset() {
        let mut w = Window::default();
        w.record(&tick(1, [0.5, -0.1], 3_000, false));
        w.record(&tick(2, [-0.2, -0.7], 4_000, false));
        let live = Live::new("pd");
        let s = w.stats(&live, 0);
        assert_eq!(s.work.count, 2);
        assert_eq!(s.max_abs_e, [0.5, 0.7]);
        // A negative lateness (early wake) counts as 0 (the histogram's 1 ns
        // floor), not as a huge number.
        assert!(s.wake_lateness.max <= 1, "{:?}", s.wake_lateness);
        w.reset();
        let s = w.stats(&live, 0);
        assert_eq!((s.work.count, s.period.count), (0, 0));
        assert_eq!(s.max_abs_e, [0.0; 2]);
    }

    #[test]
    fn the_stats_sample_carries_the_run_counters_and_the_safe_state_code() {
        let mut live = Live::new("ct-nominal");
        live.record(&TickRecord {
            tick: 77,
            deadline_misses: 4,
            dropped_records: 9,
            state_gaps: GapStats {
                bridged: 3,
                ..Default::default()
            },
            ..tick(77, [0.0; 2], 1, false)
        });
        live.safe = Some(SafeCause::StaleState);
        let s = Window::default().stats(&live, 2);
        assert_eq!(
            (s.tick, s.deadline_misses, s.dropped_records, s.swaps),
            (77, 4, 9, 2)
        );
        assert_eq!(s.controller.as_str(), "ct-nominal");
        assert_eq!(s.state_gaps.bridged, 3);
        assert_eq!(s.safe_state, SafeCause::StaleState as u32);
        live.safe = None;
        assert_eq!(Window::default().stats(&live, 2).safe_state, 0);
    }

    #[test]
    fn swap_ticks_go_to_their_own_work_histogram_and_rejections_count_by_cause() {
        let mut st = Stats::default();
        st.record(&tick(1, [0.0; 2], 1_000, false));
        st.record(&tick(2, [0.0; 2], 50_000, true));
        st.record(&tick(3, [0.0; 2], 1_000, false));
        assert_eq!(st.work.count(), 2);
        assert_eq!(st.swap_work.count(), 1);
        let t = st.timing();
        assert_eq!(t.swap_tick_work_ns.count, 1);
        assert!(t.swap_tick_work_ns.max >= 49_000, "{t:?}");
        st.count_rejected("unknown_kind");
        st.count_rejected("refused");
        st.count_rejected("refused");
        assert_eq!(st.rejected_requests, 3);
        assert_eq!(st.rejected_requests_by_cause["refused"], 2);
    }
}
