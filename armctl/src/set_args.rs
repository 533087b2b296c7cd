//! `--set KEY=VALUE` (repeatable), as `armctl replay` and `armctl sim` take
//! it: each VALUE is a TOML value (`0.5`, `[1.0, 2.0]`, `"text"`).

use anyhow::anyhow;

/// The pairs as a TOML table, refusing one that is not KEY=VALUE or whose
/// VALUE is not TOML, naming it.
pub fn table(set: &[String]) -> anyhow::Result<toml::Table> {
    let mut t = toml::Table::new();
    for kv in set {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| anyhow!("--set {kv:?}: want KEY=VALUE"))?;
        let val: toml::Table = toml::from_str(&format!("v = {}", v.trim()))
            .map_err(|_| anyhow!("--set {kv:?}: {v:?} is not a value"))?;
        t.insert(k.trim().to_string(), val["v"].clone());
    }
    Ok(t)
}
