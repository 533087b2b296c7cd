//! `external`: a law computed by another process (a Python law served by
//! `python -m arm_control.run_law`, docs/python.md). On each tick the law
//! hands its input to that process over an [`ExternalLink`] and waits at
//! most `budget_us` for the torque; the link is the controller daemon's
//! (iceoryx2), so this crate stays free of IPC.
//!
//! What a late or missing answer does is the core's rule, not this law's:
//! the update returns [`LawError::NoAnswer`], which the core counts as an
//! overrun of the tick while the prebuilt fallback stands in for it, and
//! `overrun_limit` of them in a row hand the loop to the fallback with an
//! alarm naming `external` (`control_core`, `run_law`). The torque passes
//! the limiter like every law's.
//!
//! Built without a link (the registry's own build: `armctl list`, the
//! in-process runner) the law never answers.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::spec::{defaults_of, parse_params, ConfigError, LawSpec};
use crate::{ControlInput, Controller, LawContext, LawError};

pub const NAME: &str = "external";

/// The law's parameters: the daemon's `budget_us`; every other key belongs
/// to the law process (its `configure(params)`), which checks it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ExternalParams {
    /// How long the daemon waits for the answer of a tick, µs.
    pub budget_us: f64,
    /// The law process's own parameters, handed to it as TOML.
    #[serde(flatten)]
    pub law: toml::Table,
}

impl Default for ExternalParams {
    fn default() -> Self {
        Self {
            budget_us: 300.0,
            law: toml::Table::new(),
        }
    }
}

impl ExternalParams {
    /// The parameters, with `budget_us` checked against the period: the wait
    /// must end inside the tick, with room for the limiter and the publish.
    pub fn parse(t: &toml::Table, ctx: &LawContext) -> Result<Self, ConfigError> {
        let p = parse_params::<Self>(NAME, t)?;
        let period_us = ctx.dt * 1e6;
        if !(p.budget_us.is_finite() && p.budget_us > 0.0 && p.budget_us <= 0.8 * period_us) {
            return Err(ConfigError::new(
                "laws.external.budget_us",
                p.budget_us,
                format!("want > 0 and at most 80 % of the {period_us} µs period"),
            ));
        }
        Ok(p)
    }
    pub fn budget_ns(&self) -> u64 {
        (self.budget_us * 1e3) as u64
    }
}

/// The way to the law process: sends one tick's input and waits for the
/// answer to that tick. Called on the control thread: no allocation, no
/// lock, no log; the only wait is the bounded one for the answer.
pub trait ExternalLink: Send {
    /// The torque the process answered `input` with, within `budget_ns` of
    /// the call. `activate`: the process (re)configures and activates its
    /// law from this input first. [`LawError::NoAnswer`] if no answer to this
    /// tick came in time, [`LawError::External`] if the process says its
    /// update failed.
    fn exchange(
        &mut self,
        input: &ControlInput,
        activate: bool,
        budget_ns: u64,
    ) -> Result<Vector2<f64>, LawError>;
}

/// No law process: every tick goes unanswered.
pub struct NoLink;

impl ExternalLink for NoLink {
    fn exchange(&mut self, _: &ControlInput, _: bool, _: u64) -> Result<Vector2<f64>, LawError> {
        Err(LawError::NoAnswer)
    }
}

pub struct External<L: ExternalLink> {
    link: L,
    budget_ns: u64,
    /// The process has not yet answered an input that asked it to activate.
    activate: bool,
}

impl<L: ExternalLink> External<L> {
    pub fn new(link: L, p: &ExternalParams) -> Self {
        Self {
            link,
            budget_ns: p.budget_ns(),
            activate: true,
        }
    }
}

pub const SPEC: LawSpec = LawSpec {
    name: NAME,
    summary: "a law computed by another process (python -m arm_control.run_law), answering within budget_us; a missing answer is an overrun, and the law a swap replaced (until the first answer) or else the fallback stands in",
    param_docs: &[(
        "budget_us",
        "wait for the law process's answer, µs (other keys go to the law process)",
    )],
    defaults: defaults_of::<ExternalParams>,
    build: |t, ctx| Ok(Box::new(External::new(NoLink, &ExternalParams::parse(t, ctx)?))),
};

impl<L: ExternalLink> Controller for External<L> {
    fn name(&self) -> &'static str {
        NAME
    }
    /// Bumpless as any law: the process activates its law from the first
    /// input it is sent after this, the measurement of the swap's tick.
    fn activate(&mut self, _input: &ControlInput) {
        self.activate = true;
    }
    fn update(&mut self, input: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let tau = self.link.exchange(input, self.activate, self.budget_ns)?;
        // Until an answer comes, every input asks to activate: a process
        // that missed the first one still starts from a measurement.
        self.activate = false;
        crate::finite_or_err(tau)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::ctx;

    /// A link that answers from a closure, recording what it was asked.
    struct Fake<F: FnMut(&ControlInput, bool) -> Result<Vector2<f64>, LawError> + Send> {
        answer: F,
        asked: Vec<(u64, bool, u64)>,
    }
    impl<F: FnMut(&ControlInput, bool) -> Result<Vector2<f64>, LawError> + Send> ExternalLink
        for Fake<F>
    {
        fn exchange(
            &mut self,
            i: &ControlInput,
            activate: bool,
            budget_ns: u64,
        ) -> Result<Vector2<f64>, LawError> {
            self.asked.push((i.seq, activate, budget_ns));
            (self.answer)(i, activate)
        }
    }

    fn input(seq: u64) -> ControlInput {
        let z = Vector2::zeros();
        ControlInput {
            t: seq as f64 * 1e-3,
            seq,
            dt: 1e-3,
            q: z,
            qd: z,
            qdd: z,
            q_d: z,
            qd_d: z,
            qdd_d: z,
        }
    }

    #[test]
    fn activation_is_asked_for_until_an_answer_comes_and_again_after_a_swap() {
        let mut answers = [Err(LawError::NoAnswer), Ok(Vector2::new(1.0, 2.0))].into_iter();
        let link = Fake {
            answer: move |_: &ControlInput, _| answers.next().unwrap_or(Ok(Vector2::zeros())),
            asked: Vec::new(),
        };
        let p = ExternalParams::parse(&toml::Table::new(), &ctx()).unwrap();
        let mut law = External::new(link, &p);
        law.activate(&input(0));
        assert_eq!(law.update(&input(0)), Err(LawError::NoAnswer));
        assert_eq!(law.update(&input(1)), Ok(Vector2::new(1.0, 2.0)));
        law.update(&input(2)).unwrap();
        law.activate(&input(3));
        law.update(&input(3)).unwrap();
        let activate: Vec<bool> = law.link.asked.iter().map(|a| a.1).collect();
        assert_eq!(activate, [true, true, false, true]);
        assert!(
            law.link.asked.iter().all(|a| a.2 == 300_000),
            "the default budget"
        );
    }

    #[test]
    fn a_non_finite_answer_is_a_law_error_and_the_process_s_error_passes_through() {
        let mut answers = [Ok(Vector2::new(f64::NAN, 0.0)), Err(LawError::External)].into_iter();
        let link = Fake {
            answer: move |_: &ControlInput, _| answers.next().unwrap(),
            asked: Vec::new(),
        };
        let mut law = External::new(link, &ExternalParams::default());
        assert_eq!(law.update(&input(0)), Err(LawError::NonFinite));
        assert_eq!(law.update(&input(1)), Err(LawError::External));
    }

    #[test]
    fn a_budget_outside_the_period_is_refused_naming_it_and_other_keys_go_to_the_process() {
        let t = |s: &str| -> toml::Table { toml::from_str(s).unwrap() };
        for bad in ["budget_us = 0.0", "budget_us = 900.0", "budget_us = nan"] {
            let e = ExternalParams::parse(&t(bad), &ctx()).unwrap_err();
            assert_eq!(e.key, "laws.external.budget_us", "{bad}");
            assert!(e.to_string().contains("1000 µs period"), "{e}");
        }
        let p = ExternalParams::parse(&t("budget_us = 250.0\nkp_scale = 2.0"), &ctx()).unwrap();
        assert_eq!(p.budget_ns(), 250_000);
        assert_eq!(p.law.get("kp_scale").and_then(|v| v.as_float()), Some(2.0));
        assert!(!p.law.contains_key("budget_us"));
    }

    #[test]
    fn without_a_link_no_tick_is_answered() {
        let mut law = crate::build(NAME, &toml::Table::new(), &ctx()).unwrap();
        law.activate(&input(0));
        assert_eq!(law.update(&input(0)), Err(LawError::NoAnswer));
    }
}
