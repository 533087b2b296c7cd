//! What the loop tells the supervisor of each tick, and what it writes in the
//! run's summary at the end: plain conversions, kept out of the pacing code
//! and tested on their own.

use control_laws::control_core::{Clock, ControlCore, TickFlags};
use ipc_types::{
    TELEMETRY_OVER_GRACE, TELEMETRY_SETPOINT_BRIDGED, TELEMETRY_STAND_IN, TELEMETRY_STATE_BRIDGED,
    TELEMETRY_SWAP, TELEMETRY_TAKEOVER,
};
use scenario::ControllerSummary;

/// The tick's flags as the telemetry's bitmask (`TELEMETRY_*`); `takeover`:
/// an input was taken over by another publisher during this tick's drain.
pub fn telemetry_flags(f: &TickFlags, takeover: bool) -> u32 {
    [
        (takeover, TELEMETRY_TAKEOVER),
        (f.swap, TELEMETRY_SWAP),
        (f.state_bridged, TELEMETRY_STATE_BRIDGED),
        (f.setpoint_bridged, TELEMETRY_SETPOINT_BRIDGED),
        (f.over_grace, TELEMETRY_OVER_GRACE),
        (f.stand_in, TELEMETRY_STAND_IN),
    ]
    .into_iter()
    .filter(|(on, _)| *on)
    .fold(0, |acc, (_, bit)| acc | bit)
}

/// Wake and period bookkeeping between ticks.
#[derive(Debug, Clone, Copy, Default)]
pub struct Wakes {
    pub first: u64,
    pub last: u64,
}

impl Wakes {
    /// Records this tick's wake; the period since the previous one (0 first).
    pub fn period(&mut self, wake: u64) -> i64 {
        let period = if self.last == 0 {
            0
        } else {
            wake as i64 - self.last as i64
        };
        self.last = wake;
        if self.first == 0 {
            self.first = wake;
        }
        period
    }

    /// Wall time from the first wake to the last, s.
    pub fn wall_s(&self) -> f64 {
        self.last.saturating_sub(self.first) as f64 * 1e-9
    }
}

/// The core's figures, as the summary carries them: counters, gaps, the
/// metrics of eqs 45-46, the law's final θ̂. `dt`: the tick's simulated period.
pub fn core_figures<C: Clock>(s: &mut ControllerSummary, core: &ControlCore<'static, C>, dt: f64) {
    s.safe_state = core.latched().map(|c| c.as_str().to_string());
    s.state_gaps = core.state_gaps();
    s.setpoint_gaps = core.setpoint_gaps();
    let c = core.counters();
    (
        s.stale_states,
        s.missing_setpoints,
        s.overruns,
        s.stand_in_ticks,
    ) = (c.stale_states, c.missing_setpoints, c.overruns, c.stand_ins);
    let m = core.metrics();
    let (i, r, mx, rms) = (m.i(), m.residual(), m.max_abs_e(), m.rms_tau());
    s.ticks = m.ticks();
    s.duration_s = m.ticks() as f64 * dt;
    (s.i1, s.i2, s.residual_i1, s.residual_i2) = (i[0], i[1], r[0], r[1]);
    (s.max_abs_e1, s.max_abs_e2, s.rms_tau1, s.rms_tau2) = (mx[0], mx[1], rms[0], rms[1]);
    s.theta_hat = core.law().theta_hat().map(|t| t.iter().copied().collect());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flags(swap: bool, state: bool, sp: bool, grace: bool) -> TickFlags {
        TickFlags {
            swap,
            state_bridged: state,
            setpoint_bridged: sp,
            over_grace: grace,
            stand_in: false,
        }
    }

    #[test]
    fn each_tick_flag_sets_its_own_telemetry_bit_and_no_other() {
        assert_eq!(
            telemetry_flags(&flags(false, false, false, false), false),
            0
        );
        assert_eq!(
            telemetry_flags(&flags(false, false, false, false), true),
            TELEMETRY_TAKEOVER
        );
        assert_eq!(
            telemetry_flags(&flags(true, false, false, false), false),
            TELEMETRY_SWAP
        );
        assert_eq!(
            telemetry_flags(&flags(false, true, false, false), false),
            TELEMETRY_STATE_BRIDGED
        );
        assert_eq!(
            telemetry_flags(&flags(false, false, true, false), false),
            TELEMETRY_SETPOINT_BRIDGED
        );
        assert_eq!(
            telemetry_flags(&flags(false, false, false, true), false),
            TELEMETRY_OVER_GRACE
        );
        let stand_in = TickFlags {
            stand_in: true,
            ..flags(false, false, false, false)
        };
        assert_eq!(telemetry_flags(&stand_in, false), TELEMETRY_STAND_IN);
        let all = TELEMETRY_TAKEOVER
            | TELEMETRY_SWAP
            | TELEMETRY_STATE_BRIDGED
            | TELEMETRY_SETPOINT_BRIDGED
            | TELEMETRY_OVER_GRACE
            | TELEMETRY_STAND_IN;
        let every = TickFlags {
            stand_in: true,
            ..flags(true, true, true, true)
        };
        assert_eq!(telemetry_flags(&every, true), all);
        // six distinct bits
        assert_eq!(all.count_ones(), 6);
    }

    #[test]
    fn the_first_wake_has_no_period_and_the_wall_time_spans_first_to_last() {
        let mut w = Wakes::default();
        assert_eq!(w.period(1_000), 0);
        assert_eq!(w.period(2_500), 1_500);
        assert_eq!(w.period(3_000), 500);
        assert_eq!((w.first, w.last), (1_000, 3_000));
        assert!((w.wall_s() - 2e-6).abs() < 1e-15);
    }
}
