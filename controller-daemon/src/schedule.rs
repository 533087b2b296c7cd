//! Commands built before the loop starts, each for its tick: the scheduled
//! swaps (`--swap-at`) and a replay's operator commands (`--commands-file`,
//! `scenario::commands`). Every law is built and configured here, off the
//! control thread; the loop's core holds each command until its tick
//! (`at_tick`), so in lockstep it lands exactly there. The channel they are
//! queued in is the one the supervisor's requests go through, in tick order:
//! the core takes one command at a time, and a later one waits behind an
//! earlier one.

use anyhow::{anyhow, bail};
use scenario::commands::{OperatorCommand, ScheduledCommand};
use scenario::ScenarioConfig;

use crate::supervisor::{state_buf, LoopCmd, SwapCmd};

/// One entry of the schedule, before it is built.
enum Item<'a> {
    SwapAt { tick: u64, item: &'a str },
    Operator(&'a ScheduledCommand),
}

impl Item<'_> {
    fn tick(&self) -> u64 {
        match self {
            Self::SwapAt { tick, .. } => *tick,
            Self::Operator(c) => c.tick,
        }
    }
}

/// `--swap-at T:LAW[:key=value,...]` as (tick, law, overrides).
fn parse_swap_at<'a>(
    cfg: &ScenarioConfig,
    item: &'a str,
) -> anyhow::Result<(u64, &'a str, &'a str)> {
    let (t, rest) = item
        .split_once(':')
        .ok_or_else(|| anyhow!("--swap-at {item:?}: want T:LAW[:key=value,...]"))?;
    let t: f64 = t
        .parse()
        .ok()
        .filter(|t: &f64| t.is_finite() && *t >= 0.0)
        .ok_or_else(|| anyhow!("--swap-at {item:?}: {t:?} is not a time >= 0 in seconds"))?;
    let (name, overrides) = rest.split_once(':').unwrap_or((rest, ""));
    Ok((cfg.ticks_for(t), name, overrides))
}

/// The law that will be running, and its parameters, as the schedule goes:
/// a `set` or a swap to the running law starts from these, as the control
/// service's does from the running law's.
struct Running {
    law: String,
    params: toml::Table,
}

/// `key=value` items (comma- or newline-separated) onto `params`, each key
/// checked against LAW's parameters, as the control service checks a request.
fn apply_overrides(
    what: &str,
    law: &str,
    overrides: &str,
    params: &mut toml::Table,
) -> anyhow::Result<()> {
    let spec = control_laws::find(law).ok_or_else(|| {
        anyhow!(
            "{what}: unknown law {law:?}; known: {}",
            scenario::law_names().join(", ")
        )
    })?;
    let defaults = (spec.defaults)();
    for kv in overrides
        .split(['\n', ','])
        .map(str::trim)
        .filter(|x| !x.is_empty())
    {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| anyhow!("{what}: override {kv:?} wants key=value"))?;
        let (k, v) = (k.trim(), v.trim());
        if !defaults.contains_key(k) {
            let known: Vec<&str> = defaults.keys().map(String::as_str).collect();
            bail!(
                "{what}: law {law} has no parameter {k:?}; its parameters: {}",
                if known.is_empty() {
                    "none".to_string()
                } else {
                    known.join(", ")
                }
            );
        }
        let val: toml::Table = toml::from_str(&format!("v = {v}"))
            .map_err(|_| anyhow!("{what}: {k} = {v}: not a TOML value"))?;
        params.insert(k.to_string(), val["v"].clone());
    }
    Ok(())
}

/// The commands of `swap_at` and `commands`, built, with ids from 0, in the
/// order the loop takes them, and per id the parameters a swap's law was
/// built with (`None` for a reset): the supervisor takes them as the running
/// law's when that swap lands, as it does a request's. Without `commands`, `--swap-at` keeps its
/// order on the command line (as it always had); with them, both are merged
/// by tick (`--swap-at` first on a tie).
pub fn build(
    cfg: &ScenarioConfig,
    ns: &ipc_types::Namespace,
    start_law: &str,
    default_blend: u32,
    swap_at: &[String],
    commands: &[ScheduledCommand],
) -> anyhow::Result<(Vec<LoopCmd>, Vec<Option<toml::Table>>)> {
    let mut items = Vec::with_capacity(swap_at.len() + commands.len());
    for s in swap_at {
        let (tick, _, _) = parse_swap_at(cfg, s)?;
        items.push(Item::SwapAt { tick, item: s });
    }
    if !commands.is_empty() {
        items.extend(commands.iter().map(Item::Operator));
        // stable: --swap-at before a command of the same tick
        items.sort_by_key(Item::tick);
    }
    let mut running = Running {
        law: start_law.to_string(),
        params: cfg.law_params(start_law),
    };
    let mut out = Vec::with_capacity(items.len());
    let mut built_with = Vec::with_capacity(items.len());
    for (id, item) in items.iter().enumerate() {
        let id = id as u64;
        let cmd = match item {
            Item::SwapAt { tick, item } => {
                let (_, name, overrides) = parse_swap_at(cfg, item)?;
                let what = format!("--swap-at {item:?}");
                let mut params = cfg.law_params(name);
                for kv in overrides
                    .split(',')
                    .map(str::trim)
                    .filter(|x| !x.is_empty())
                {
                    let (k, v) = kv
                        .split_once('=')
                        .ok_or_else(|| anyhow!("{what}: override {kv:?} wants key=value"))?;
                    let val: toml::Table = toml::from_str(&format!("v = {}", v.trim()))
                        .map_err(|_| anyhow!("{what}: {v:?} is not a value"))?;
                    params.insert(k.trim().to_string(), val["v"].clone());
                }
                let law = crate::external::build_law(cfg, ns, name, &params)
                    .map_err(|e| anyhow!("{what}: {e}"))?;
                running = Running {
                    law: name.to_string(),
                    params,
                };
                swap(id, law, *tick, false, default_blend)
            }
            Item::Operator(c) => {
                let what = format!(
                    "--commands-file: {} at tick {}",
                    c.command.describe(),
                    c.tick
                );
                match &c.command {
                    OperatorCommand::Reset => LoopCmd::Reset {
                        id,
                        at_tick: Some(c.tick),
                    },
                    OperatorCommand::Swap {
                        law,
                        overrides,
                        blend_ticks,
                    } => {
                        let mut params = if *law == running.law {
                            running.params.clone()
                        } else {
                            cfg.law_params(law)
                        };
                        apply_overrides(&what, law, overrides, &mut params)?;
                        let built = crate::external::build_law(cfg, ns, law, &params)
                            .map_err(|e| anyhow!("{what}: {e}"))?;
                        running = Running {
                            law: law.clone(),
                            params,
                        };
                        swap(id, built, c.tick, false, *blend_ticks)
                    }
                    OperatorCommand::Set {
                        overrides,
                        blend_ticks,
                    } => {
                        let mut params = running.params.clone();
                        apply_overrides(&what, &running.law, overrides, &mut params)?;
                        let built = crate::external::build_law(cfg, ns, &running.law, &params)
                            .map_err(|e| anyhow!("{what}: {e}"))?;
                        running.params = params;
                        swap(id, built, c.tick, true, *blend_ticks)
                    }
                }
            }
        };
        built_with.push(matches!(cmd, LoopCmd::Swap(_)).then(|| running.params.clone()));
        out.push(cmd);
    }
    Ok((out, built_with))
}

fn swap(
    id: u64,
    law: Box<dyn control_laws::Controller>,
    tick: u64,
    transfer: bool,
    blend_ticks: u32,
) -> LoopCmd {
    LoopCmd::Swap(Box::new(SwapCmd {
        id,
        law,
        at_tick: Some(tick),
        transfer,
        blend_ticks,
        buf: state_buf(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick_of(c: &LoopCmd) -> (u64, &'static str) {
        match c {
            LoopCmd::Swap(s) => (s.at_tick.unwrap(), if s.transfer { "set" } else { "swap" }),
            LoopCmd::Reset { at_tick, .. } => (at_tick.unwrap(), "reset"),
            _ => panic!("not scheduled"),
        }
    }

    #[test]
    fn swap_at_and_replayed_commands_are_merged_by_tick_and_a_bad_one_is_named() {
        let cfg = ScenarioConfig::load(None).unwrap();
        let swap_at = vec!["2:pd".to_string()];
        let commands = vec![
            ScheduledCommand {
                tick: 1000,
                command: OperatorCommand::Swap {
                    law: "adaptive-indirect".into(),
                    overrides: String::new(),
                    blend_ticks: 0,
                },
            },
            ScheduledCommand {
                tick: 1500,
                command: OperatorCommand::Set {
                    overrides: "omega_f = 20.0".into(),
                    blend_ticks: 0,
                },
            },
            ScheduledCommand {
                tick: 3000,
                command: OperatorCommand::Reset,
            },
        ];
        let (built, params) = build(
            &cfg,
            &ipc_types::Namespace::new("unit").unwrap(),
            "ct-nominal",
            0,
            &swap_at,
            &commands,
        )
        .unwrap();
        // what each swap's law was built with (the set's law: the swap's
        // parameters and its override); nothing for the reset
        let omega = |p: &Option<toml::Table>| p.as_ref().map(|p| p.get("omega_f").cloned());
        assert_eq!(
            params.iter().map(omega).collect::<Vec<_>>(),
            [
                Some(cfg.law_params("adaptive-indirect").get("omega_f").cloned()),
                Some(Some(toml::Value::Float(20.0))),
                Some(None),
                None
            ]
        );
        let order: Vec<_> = built.iter().map(tick_of).collect();
        assert_eq!(
            order,
            [
                (1000, "swap"),
                (1500, "set"),
                (2000, "swap"),
                (3000, "reset")
            ]
        );
        // Without commands, --swap-at keeps its command-line order.
        let two = vec!["3:pd".to_string(), "1:ct-exact".to_string()];
        let (built, _) = build(
            &cfg,
            &ipc_types::Namespace::new("unit").unwrap(),
            "ct-nominal",
            0,
            &two,
            &[],
        )
        .unwrap();
        let order: Vec<_> = built.iter().map(tick_of).collect();
        assert_eq!(order, [(3000, "swap"), (1000, "swap")]);
        // A set of a parameter the running law does not have is named.
        let bad = vec![ScheduledCommand {
            tick: 10,
            command: OperatorCommand::Set {
                overrides: "nope = 1".into(),
                blend_ticks: 0,
            },
        }];
        let e = build(
            &cfg,
            &ipc_types::Namespace::new("unit").unwrap(),
            "pd",
            0,
            &[],
            &bad,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.contains("set nope = 1 at tick 10") && e.contains("\"nope\""),
            "{e}"
        );
    }
}
