//! The `external` law's link to its law process, over iceoryx2
//! (`ipc_types::external`): the daemon's side of docs/python.md.
//!
//! Per tick: the input goes out on `external/input` (latest value only) with
//! a notify; the loop then waits on `external/output`'s event, with a
//! deadline, for the answer that carries this tick. A stale answer (to an
//! earlier tick) is dropped. No answer by the deadline is
//! [`LawError::NoAnswer`], which the core turns into an overrun with the
//! fallback standing in (`control_laws::external`).
//!
//! The process is only ever sent the nominal model and the measurement: the
//! true model never leaves the plant (and `pd`/`ct-exact`).

use control_laws::external::{External, ExternalLink, ExternalParams};
use control_laws::{ConfigError, ControlInput, Controller, LawContext, LawError};
use iceoryx2::service::port_factory::PortFactory;
use ipc_types::*;
use nalgebra::Vector2;

/// The services of the external law, created by the daemon at its start so
/// that a law process can open them (it never creates them: their settings
/// are the daemon's) and held for the run.
pub struct Services {
    _input: PubSubFactory<ExternalInput>,
    _output: PubSubFactory<ExternalOutput>,
    _input_ev: Wake,
    _output_ev: Wake,
}

impl Services {
    pub fn create(node: &IpcNode, ns: &Namespace) -> Result<Self, IpcError> {
        Ok(Self {
            _input: external_input_service(node, ns)?,
            _output: external_output_service(node, ns)?,
            _input_ev: topic_event(node, ns, topic::EXTERNAL_INPUT, false)?,
            _output_ev: topic_event(node, ns, topic::EXTERNAL_OUTPUT, false)?,
        })
    }
}

/// One `external` law's ports, on a node of its own. Fields drop in order:
/// the loaned sample (inside the outbox) and the ports before the node.
pub struct IoxLink {
    input: Outbox<ExternalInput>,
    input_ev: Wake,
    output: Sub<ExternalOutput>,
    output_ev: Wake,
    _node: IpcNode,
    /// Everything of an input but the tick's own numbers: the law's
    /// parameters, the gains and the nominal model.
    template: ExternalInput,
}

// SAFETY: the link is built on the supervisor thread and moved, whole, to the
// control thread (inside the law), later back to the supervisor to be
// dropped. iceoryx2's `ipc::Service` ports share their state through `Rc`,
// which is why they are not `Send`; every `Rc` clone of this node's state
// lives inside this struct (the node, its ports, the loaned sample), none is
// kept elsewhere, and the struct is used by one thread at a time, so no
// count is ever touched from two threads.
unsafe impl Send for IoxLink {}

/// The tick of the configuration message and of its acknowledgement.
const CONFIGURE_TICK: u64 = u64::MAX;
/// How long a swap to `external` waits for the law process to take its
/// configuration (off the control thread: the supervisor's).
const CONFIGURE_WAIT: std::time::Duration = std::time::Duration::from_millis(500);

/// Why `external` cannot be built now.
fn refused(ns: &Namespace, reason: impl Into<String>) -> ConfigError {
    ConfigError::new("external", ns.as_str(), reason)
}

/// The nominal model as the message carries it (`ipc_types::NOMINAL_NUMBERS`,
/// in `ArmParams` order).
pub fn nominal_numbers(ctx: &LawContext) -> [f64; NOMINAL_NUMBERS] {
    let p = ctx.nominal.p;
    [
        p.m1, p.m20, p.mp, p.l1, p.l2, p.g, p.jm1, p.jm2, p.n1, p.n2, p.v1, p.v2, p.c1, p.c2,
    ]
}

/// The input every tick starts from: parameters, gains, nominal model.
pub fn template(params: &ExternalParams, ctx: &LawContext) -> Result<ExternalInput, String> {
    let text = toml::to_string(&params.law).map_err(|e| format!("parameters: {e}"))?;
    if text.len() > EXTERNAL_PARAMS_TEXT {
        return Err(format!(
            "the law's parameters are {} bytes of TOML, beyond the {EXTERNAL_PARAMS_TEXT}-byte field",
            text.len()
        ));
    }
    let mut m = ExternalInput {
        dt: ctx.dt,
        kp: ctx.kp.into(),
        kv: ctx.kv.into(),
        nominal: nominal_numbers(ctx),
        params_len: text.len() as u32,
        ..ExternalInput::default()
    };
    m.params[..text.len()].copy_from_slice(text.as_bytes());
    Ok(m)
}

impl IoxLink {
    /// Opens the link in namespace `ns`; refused, naming the namespace, if no
    /// law process serves it (none has the output's one publisher).
    pub fn open(ns: &Namespace, template: ExternalInput) -> Result<Self, ConfigError> {
        let fail =
            |e: IpcError| refused(ns, format!("cannot open the external law's services: {e}"));
        let node = create_node("controller-daemon-external").map_err(fail)?;
        let in_svc = external_input_service(&node, ns).map_err(fail)?;
        let out_svc = external_output_service(&node, ns).map_err(fail)?;
        // Opening cleaned the dead nodes (iceoryx2's default): a law process
        // that died no longer counts.
        if out_svc.dynamic_config().number_of_publishers() == 0 {
            return Err(refused(
                ns,
                format!(
                    "no external law process serves this namespace: start one with \
                     `python -m arm_control.run_law LAW.py --namespace {ns}`"
                ),
            ));
        }
        let input =
            Outbox::new(publisher(&in_svc, &ns.service(topic::EXTERNAL_INPUT)).map_err(fail)?);
        let output = subscriber(
            &out_svc,
            &ns.service(topic::EXTERNAL_OUTPUT),
            EXTERNAL_OUTPUT_BUFFER,
        )
        .map_err(fail)?;
        // Connect both ways now, on this thread: otherwise the first send
        // and receive of the control thread would map the peer's segments
        // in the middle of the swap's tick.
        input.refresh();
        let _ = output.receive();
        let input_ev = topic_event(&node, ns, topic::EXTERNAL_INPUT, false).map_err(fail)?;
        let output_ev = topic_event(&node, ns, topic::EXTERNAL_OUTPUT, true).map_err(fail)?;
        let mut link = Self {
            input,
            input_ev,
            output,
            output_ev,
            _node: node,
            template,
        };
        link.configure(ns)?;
        Ok(link)
    }

    /// Configures the law now, off the control thread, and waits (bounded)
    /// for the process to say it took the configuration: its parameters are
    /// parsed and its model built before the swap, a refused parameter
    /// refuses the swap, and the first answer of the swap's tick finds every
    /// connection made (measured: without this the swap's tick often went
    /// to the fallback, its answer 300-1000 µs late).
    fn configure(&mut self, ns: &Namespace) -> Result<(), ConfigError> {
        let m = ExternalInput {
            tick: CONFIGURE_TICK,
            flags: EXTERNAL_CONFIGURE,
            ..self.template
        };
        if !self.input.send(m) {
            return Err(refused(ns, "cannot send the law process its configuration"));
        }
        let _ = self.input_ev.notifier.notify();
        self.input.prepare();
        let deadline = rt_timing::now_ns() + CONFIGURE_WAIT.as_nanos() as u64;
        loop {
            match self.take_answer(CONFIGURE_TICK) {
                Some(Ok(_)) => return Ok(()),
                Some(Err(_)) => {
                    return Err(refused(
                        ns,
                        "the law process refused its configuration (its log says why)",
                    ))
                }
                None if rt_timing::now_ns() >= deadline => {
                    return Err(refused(
                        ns,
                        format!(
                            "the law process did not take its configuration within {} ms",
                            CONFIGURE_WAIT.as_millis()
                        ),
                    ))
                }
                None => {
                    self.output_ev.wait_until(deadline);
                }
            }
        }
    }

    /// The answer to `tick` if it is in the queue; older answers are dropped.
    #[inline]
    fn take_answer(&mut self, tick: u64) -> Option<Result<Vector2<f64>, LawError>> {
        loop {
            let o = match crate::alloc_count::ipc(|| self.output.receive()) {
                Ok(Some(s)) => *s.payload(),
                _ => return None,
            };
            if o.tick == tick {
                return Some(match o.status {
                    EXTERNAL_OK => Ok(Vector2::from(o.tau)),
                    _ => Err(LawError::External),
                });
            }
        }
    }
}

impl ExternalLink for IoxLink {
    #[inline]
    fn exchange(
        &mut self,
        i: &ControlInput,
        activate: bool,
        budget_ns: u64,
    ) -> Result<Vector2<f64>, LawError> {
        let deadline = rt_timing::now_ns() + budget_ns;
        let tick = (i.t / i.dt).round() as u64;
        let mut m = self.template;
        m.tick = tick;
        m.seq = i.seq;
        m.flags = if activate { EXTERNAL_ACTIVATE } else { 0 };
        (m.t, m.dt) = (i.t, i.dt);
        (m.q, m.qd, m.qdd) = (i.q.into(), i.qd.into(), i.qdd.into());
        (m.q_d, m.qd_d, m.qdd_d) = (i.q_d.into(), i.qd_d.into(), i.qdd_d.into());
        if !crate::alloc_count::ipc(|| self.input.send(m)) {
            return Err(LawError::NoAnswer);
        }
        let _ = crate::alloc_count::ipc(|| self.input_ev.notifier.notify());
        loop {
            if let Some(answer) = self.take_answer(tick) {
                // the next input's sample, loaned while nobody waits
                crate::alloc_count::ipc(|| self.input.prepare());
                return answer;
            }
            if rt_timing::now_ns() >= deadline {
                crate::alloc_count::ipc(|| self.input.prepare());
                return Err(LawError::NoAnswer);
            }
            // blocks on the answer's event (ppoll), never past the deadline
            self.output_ev.wait_until(deadline);
        }
    }
}

/// Builds `external` with its link in namespace `ns`: the daemon's build of
/// the law (the registry's has no link and never answers).
pub fn build(
    ns: &Namespace,
    params: &toml::Table,
    ctx: &LawContext,
    compute_budget_us: f64,
) -> Result<Box<dyn Controller>, ConfigError> {
    let p = ExternalParams::parse(params, ctx)?;
    if p.budget_us > compute_budget_us {
        return Err(ConfigError::new(
            "laws.external.budget_us",
            p.budget_us,
            format!(
                "above safety.compute_budget_us = {compute_budget_us}: an answer after that \
                 would count as an overrun anyway"
            ),
        ));
    }
    let template = template(&p, ctx).map_err(|e| ConfigError::new("laws.external", "", e))?;
    Ok(Box::new(External::new(IoxLink::open(ns, template)?, &p)))
}

/// The daemon's build of any law: `external` with its link in namespace
/// `ns`, every other law from the registry.
pub fn build_law(
    cfg: &scenario::ScenarioConfig,
    ns: &Namespace,
    name: &str,
    params: &toml::Table,
) -> Result<Box<dyn Controller>, ConfigError> {
    if name == control_laws::external::NAME {
        build(ns, params, &cfg.law_context(), cfg.safety.compute_budget_us)
    } else {
        control_laws::build(name, params, &cfg.law_context())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The law process is sent the nominal model, never the true one: built
    /// against a context whose true arm differs in every number, the
    /// message's model is the nominal's, number for number.
    #[test]
    fn the_law_process_is_sent_the_nominal_model_and_the_gains_only() {
        let cfg = scenario::ScenarioConfig::load(None).expect("the canonical scenario");
        let mut ctx = cfg.law_context();
        ctx.true_model = arm_model::ArmModel::new(arm_model::ArmParams {
            m1: 99.0,
            mp: 42.0,
            v1: 7.0,
            c2: 3.0,
            ..cfg.plant
        });
        let mut params = toml::Table::new();
        params.insert("kp_scale".into(), toml::Value::Float(2.0));
        let p = ExternalParams::parse(&params, &ctx).unwrap();
        let m = template(&p, &ctx).unwrap();
        let n = cfg.nominal;
        assert_eq!(
            m.nominal,
            [
                n.m1, n.m20, n.mp, n.l1, n.l2, n.g, n.jm1, n.jm2, n.n1, n.n2, n.v1, n.v2, n.c1,
                n.c2
            ]
        );
        assert_eq!((m.kp, m.kv), (cfg.gains.kp, cfg.gains.kv));
        assert_eq!(m.params().unwrap().trim(), "kp_scale = 2.0");
    }
}
