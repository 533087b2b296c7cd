//! What comes in, judged before the core sees it: which publisher is
//! followed per input ([`crate::follow`]), which samples are refused and why,
//! counted once per input and once in all. Fixed-size and allocation-free:
//! it runs in the loop's drain.

use control_laws::control_core::{
    Clock, ControlCore, Offer, SetpointOffer, SetpointSample, StateSample,
};
use ipc_types::{JointState, Setpoint, FLAG_END_OF_RUN, FLAG_PLANT_FAULT};
use scenario::RejectCounts;

use crate::follow::{Follow, Verdict};

/// Why an input sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// NaN or infinity in it.
    NonFinite,
    /// Not newer than the last one used (a joint state: in the same epoch;
    /// a setpoint: a tick already held, from the followed stream).
    NotNewer,
    /// From a publisher other than the one followed.
    OtherStream,
}

/// Which input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    State,
    Setpoint,
}

impl Input {
    /// The input's name in takeover reports and the summary.
    pub fn name(self) -> &'static str {
        match self {
            Input::State => "joint_state",
            Input::Setpoint => "setpoint",
        }
    }
}

/// Another publisher took over an input with this sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Takeover {
    pub input: Input,
    pub from: u128,
    pub to: u128,
}

/// What a joint state did, besides being offered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StateTaken {
    pub takeover: Option<Takeover>,
    /// Accepted and flagged end of run (only the followed stream's counts).
    pub end_of_run: bool,
}

/// The refusals so far, per input and in all.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Rejections {
    pub states: RejectCounts,
    pub setpoints: RejectCounts,
    /// Both inputs, every cause.
    pub total: u64,
}

impl Rejections {
    /// Counts one refusal, in its input's column and in the total.
    pub fn count(&mut self, input: Input, why: Refused) {
        let c = match input {
            Input::State => &mut self.states,
            Input::Setpoint => &mut self.setpoints,
        };
        match why {
            Refused::NonFinite => c.non_finite += 1,
            Refused::NotNewer => c.not_newer += 1,
            Refused::OtherStream => c.other_stream += 1,
        }
        self.total += 1;
    }
}

/// The two followed streams and what was refused.
pub struct Intake {
    state_follow: Follow,
    sp_follow: Follow,
    pub rejected: Rejections,
}

impl Intake {
    /// `*_latch_ns`: how long the followed stream must be silent before
    /// another may take over (the matching watchdog's latch time).
    pub fn new(state_latch_ns: u64, setpoint_latch_ns: u64) -> Self {
        Self {
            state_follow: Follow::new(state_latch_ns),
            sp_follow: Follow::new(setpoint_latch_ns),
            rejected: Rejections::default(),
        }
    }

    /// A setpoint from `origin`, received at `now` (our clock): into the
    /// core if it comes from the followed stream and is finite.
    #[inline]
    pub fn setpoint<C: Clock>(
        &mut self,
        core: &mut ControlCore<'static, C>,
        s: &Setpoint,
        origin: u128,
        now: u64,
    ) -> Option<Takeover> {
        let sample = SetpointSample {
            tick: s.seq,
            t: s.t,
            sp: trajectory::Setpoint {
                q: s.q_d.into(),
                qd: s.qd_d.into(),
                qdd: s.qdd_d.into(),
            },
        };
        let verdict = if self.sp_follow.is_followed(origin) || sample.is_finite() {
            self.sp_follow.judge(origin, s.seq, 0, now)
        } else {
            Verdict::Other
        };
        let takeover = match verdict {
            Verdict::Followed => None,
            Verdict::TakeOver { from } => {
                // A new stream numbers its ticks afresh: the old stream's
                // newest tick must not make its setpoints "not newer".
                core.new_setpoint_stream();
                Some(Takeover {
                    input: Input::Setpoint,
                    from,
                    to: origin,
                })
            }
            Verdict::Other => {
                self.rejected.count(Input::Setpoint, Refused::OtherStream);
                return None;
            }
        };
        match core.offer_setpoint(sample) {
            SetpointOffer::Accepted => self.sp_follow.accepted(origin, now),
            SetpointOffer::NonFinite => self.rejected.count(Input::Setpoint, Refused::NonFinite),
            SetpointOffer::NotNewer => self.rejected.count(Input::Setpoint, Refused::NotNewer),
        }
        takeover
    }

    /// A joint state from `origin`, received at `now`: into the core if it
    /// comes from the followed stream, is finite and is newer. Only the
    /// followed stream's NaNs count towards the non-finite watchdog (a rogue
    /// must not force hold), and only its flags (plant fault, end of run) act.
    #[inline]
    pub fn state<C: Clock>(
        &mut self,
        core: &mut ControlCore<'static, C>,
        st: &JointState,
        origin: u128,
        now: u64,
    ) -> StateTaken {
        let sample = StateSample {
            seq: st.seq,
            epoch: st.epoch,
            t: st.t,
            stamp_ns: st.stamp_ns,
            state: arm_model::PlantState {
                q: st.q.into(),
                qd: st.qd.into(),
                qdd: st.qdd.into(),
            },
        };
        let mut taken = StateTaken::default();
        if !sample.is_finite() {
            if self.state_follow.is_followed(origin) {
                core.offer_state(sample, false);
                self.rejected.count(Input::State, Refused::NonFinite);
            } else {
                self.rejected.count(Input::State, Refused::OtherStream);
            }
            return taken;
        }
        let new_stream = match self.state_follow.judge(origin, st.seq, st.epoch, now) {
            Verdict::Followed => false,
            Verdict::TakeOver { from } => {
                taken.takeover = Some(Takeover {
                    input: Input::State,
                    from,
                    to: origin,
                });
                true
            }
            Verdict::Other => {
                self.rejected.count(Input::State, Refused::OtherStream);
                return taken;
            }
        };
        // Epoch changes count only within the followed stream.
        if core.offer_state(sample, new_stream) != Offer::Accepted {
            self.rejected.count(Input::State, Refused::NotNewer);
            return taken;
        }
        self.state_follow.accepted(origin, now);
        // The plant says its integration failed: hold from the next tick.
        core.plant_fault(st.flags & FLAG_PLANT_FAULT != 0);
        taken.end_of_run = st.flags & FLAG_END_OF_RUN != 0;
        taken
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refusal_counts_once_in_its_input_and_once_in_all() {
        let mut r = Rejections::default();
        r.count(Input::State, Refused::NonFinite);
        r.count(Input::State, Refused::NotNewer);
        r.count(Input::Setpoint, Refused::OtherStream);
        assert_eq!(r.states.non_finite, 1);
        assert_eq!(r.states.not_newer, 1);
        assert_eq!(r.states.other_stream, 0);
        assert_eq!(r.setpoints.other_stream, 1);
        assert_eq!(r.total, 3);
        assert_eq!(r.total, r.states.total() + r.setpoints.total());
        assert_eq!(Input::State.name(), "joint_state");
        assert_eq!(Input::Setpoint.name(), "setpoint");
    }
}
