//! bench-dynamics: the `dynamics` crate against Pinocchio's C++ in one run
//! (docs/benchmarks.md, "Dynamics against Pinocchio").
//!
//! For each arm (panda, ur5, paper) and algorithm (rnea, crba, aba, regressor)
//! both implementations run the same calls on the same 64 random states, timed
//! the same way: a sample is the mean of `batch` consecutive calls, between two
//! reads of CLOCK_MONOTONIC. The two sides alternate in pairs (ours first in
//! even pairs, Pinocchio first in odd ones), so that a machine whose speed
//! drifts moves both sides of a pair together; each ratio is the median of the
//! per-pair ratios of the p50s. Pinocchio runs in its own process
//! (bench/pinocchio/bench_pinocchio.cpp, built by scripts/pinocchio-bench.sh),
//! driven over a pipe and blocked on it while we measure.
//!
//! Rows (one JSON line each, bench.sh's row format) go to `--rows-out`
//! (appended), the ratios to `--ratios-out`; `bench-dynamics merge` puts the
//! ratios into bench.sh's JSON as `ratios.dynamics_over_pinocchio`.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand};
use dynamics::{
    aba, compute_joint_torque_regressor, crba, from_urdf_file, rnea, ChainSpec, Data, Model,
};
use serde::Serialize;
use serde_json::{json, Value};

const ARMS: [&str; 3] = ["panda", "ur5", "paper"];
const ALGOS: [&str; 4] = ["rnea", "crba", "aba", "regressor"];
const N_STATES: usize = 64;
/// The issue's goal, for RNEA and ABA on the Panda.
const TARGET: f64 = 1.5;

#[derive(Debug, Parser)]
#[command(
    name = "bench-dynamics",
    about = "dynamics vs Pinocchio's C++, interleaved"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
    /// Small sample counts (a few seconds).
    #[arg(long)]
    quick: bool,
    /// Pinocchio's side (scripts/pinocchio-bench.sh prints its path); without
    /// it only our rows are measured.
    #[arg(long)]
    pinocchio: Option<PathBuf>,
    /// The URDFs (robots/ of the repo).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots"))]
    robots: PathBuf,
    /// Append the rows here (one JSON line each); else print them.
    #[arg(long)]
    rows_out: Option<PathBuf>,
    /// Write `{"dynamics_over_pinocchio": {...}}` here.
    #[arg(long)]
    ratios_out: Option<PathBuf>,
    #[arg(long)]
    pairs: Option<usize>,
    #[arg(long)]
    samples: Option<usize>,
    /// Calls per sample.
    #[arg(long, default_value_t = 8)]
    batch: usize,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Add the ratios file's `dynamics_over_pinocchio` to bench.sh's JSON, under `ratios`.
    Merge {
        #[arg(long)]
        json: PathBuf,
        #[arg(long)]
        ratios: PathBuf,
    },
}

/// bench.sh's row: `{"name","n","p50_ns","p99_ns","p999_ns","max_ns","cpu_pct","missed","note"}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
struct Row {
    name: String,
    n: u64,
    p50_ns: u64,
    p99_ns: u64,
    p999_ns: u64,
    max_ns: u64,
    cpu_pct: f64,
    missed: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    note: Option<String>,
}

/// The `p`-quantile (0..=1) of sorted values, nearest rank.
fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (p * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn sorted(v: &[f64]) -> Vec<f64> {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    s
}

fn median(v: &[f64]) -> f64 {
    let s = sorted(v);
    let n = s.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// One row from every sample of one side (all pairs pooled); `cpu_pct` is the
/// side's CPU time over its measuring windows' wall time, × 100.
fn row(name: String, samples: &[f64], cpu_pct: f64, note: Option<String>) -> Row {
    let s = sorted(samples);
    let ns = |p: f64| quantile(&s, p).round() as u64;
    Row {
        name,
        n: s.len() as u64,
        p50_ns: ns(0.5),
        p99_ns: ns(0.99),
        p999_ns: ns(0.999),
        max_ns: s.last().map(|x| x.round() as u64).unwrap_or(0),
        cpu_pct: (cpu_pct * 10.0).round() / 10.0,
        missed: 0,
        note,
    }
}

/// The samples of one (arm, algorithm) for both sides, per pair.
#[derive(Debug, Default, Clone)]
struct Pairs {
    ours: Vec<Vec<f64>>,
    theirs: Vec<Vec<f64>>,
    /// (CPU ns, wall ns) summed over the measuring windows, per side.
    ours_cpu: (u64, u64),
    theirs_cpu: (u64, u64),
}

/// This thread's CPU time, ns.
fn thread_cpu_ns() -> u64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid clock id and a valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

/// A process's run time so far, ns (first field of /proc/PID/schedstat).
fn process_cpu_ns(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/schedstat"))
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

fn pct((cpu, wall): (u64, u64)) -> f64 {
    if wall == 0 {
        0.0
    } else {
        cpu as f64 / wall as f64 * 100.0
    }
}

/// `{value, pairs, min, max, ours_p50_ns, pinocchio_p50_ns, target, met}`: the
/// median of the per-pair ratios of p50s.
fn ratio(key: &str, p: &Pairs) -> Option<Value> {
    if p.theirs.is_empty() || p.theirs.len() != p.ours.len() {
        return None;
    }
    let p50 = |v: &Vec<f64>| quantile(&sorted(v), 0.5);
    let ours: Vec<f64> = p.ours.iter().map(p50).collect();
    let theirs: Vec<f64> = p.theirs.iter().map(p50).collect();
    let r: Vec<f64> = ours.iter().zip(&theirs).map(|(a, b)| a / b).collect();
    let value = median(&r);
    let round = |x: f64| (x * 1000.0).round() / 1000.0;
    let goal = matches!(key, "rnea-panda" | "aba-panda");
    let mut d = json!({
        "value": round(value),
        "method": "median over interleaved pairs of (dynamics p50 / Pinocchio p50), same states, same timing",
        "n_pairs": r.len(),
        "pairs": r.iter().map(|x| round(*x)).collect::<Vec<_>>(),
        "min": round(sorted(&r)[0]),
        "max": round(*sorted(&r).last().unwrap()),
        "ours_p50_ns": ours.iter().map(|x| x.round()).collect::<Vec<_>>(),
        "pinocchio_p50_ns": theirs.iter().map(|x| x.round()).collect::<Vec<_>>(),
    });
    if goal {
        d["target"] = json!(format!("<= {TARGET}"));
        d["met"] = json!(value <= TARGET);
    }
    Some(d)
}

/// splitmix64 in [0, 1).
struct Rng(u64);
impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        lo + (hi - lo) * (((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// q, q̇, q̈, τ per state (τ from another random q̈, as ABA's input).
struct Arm {
    name: &'static str,
    urdf: PathBuf,
    model: Model,
    states: Vec<[Vec<f64>; 4]>,
}

fn arm(name: &'static str, robots: &Path, rng: &mut Rng) -> Result<Arm> {
    let urdf = robots.join(format!("{name}.urdf"));
    let model =
        from_urdf_file(&urdf, &ChainSpec::default()).with_context(|| urdf.display().to_string())?;
    let mut data = Data::new(&model);
    let mut states = Vec::with_capacity(N_STATES);
    for _ in 0..N_STATES {
        let mut draw = |f: &dyn Fn(&dynamics::JointLimits) -> (f64, f64)| -> Vec<f64> {
            model
                .joints()
                .iter()
                .map(|j| {
                    let (a, b) = f(&j.limits);
                    rng.uniform(a, b)
                })
                .collect()
        };
        let q = draw(&|l| (l.lower.max(-3.0), l.upper.min(3.0)));
        let qd = draw(&|l| (-l.velocity.min(3.0), l.velocity.min(3.0)));
        let qdd = draw(&|_| (-5.0, 5.0));
        let other = draw(&|_| (-5.0, 5.0));
        let tau = rnea(&model, &mut data, &q, &qd, &other)?.to_vec();
        states.push([q, qd, qdd, tau]);
    }
    Ok(Arm {
        name,
        urdf,
        model,
        states,
    })
}

/// Our side: `samples` samples of `batch` calls each.
fn measure_ours(
    a: &Arm,
    data: &mut Data,
    algo: &str,
    samples: usize,
    batch: usize,
) -> Result<Vec<f64>> {
    let n = a.states.len();
    let mut k = 0usize;
    let mut out = Vec::with_capacity(samples);
    let s = &a.states;
    let m = &a.model;
    // every call below must do the work: an error would return early and time nothing
    let [q, qd, qdd, tau] = &s[0];
    match algo {
        "rnea" => rnea(m, data, q, qd, qdd).map(|_| ())?,
        "crba" => crba(m, data, q).map(|_| ())?,
        "aba" => aba(m, data, q, qd, tau).map(|_| ())?,
        "regressor" => compute_joint_torque_regressor(m, data, q, qd, qdd).map(|_| ())?,
        other => bail!("unknown algorithm {other}"),
    }
    for _ in 0..samples {
        let t0 = Instant::now();
        for _ in 0..batch {
            let [q, qd, qdd, tau] = &s[k % n];
            let r = match algo {
                "rnea" => rnea(m, data, q, qd, qdd).map(|x| x[0]),
                "crba" => crba(m, data, q).map(|x| x[(0, 0)]),
                "aba" => aba(m, data, q, qd, tau).map(|x| x[0]),
                _ => compute_joint_torque_regressor(m, data, q, qd, qdd).map(|x| x[(0, 0)]),
            };
            std::hint::black_box(r.ok());
            k += 1;
        }
        out.push(t0.elapsed().as_nanos() as f64 / batch as f64);
    }
    Ok(out)
}

/// Pinocchio's side, over the protocol of bench_pinocchio.cpp.
struct Pinocchio {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Pinocchio {
    fn start(bin: &Path) -> Result<Self> {
        let mut child = Command::new(bin)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("start {}", bin.display()))?;
        let stdin = child.stdin.take().expect("piped");
        let stdout = BufReader::new(child.stdout.take().expect("piped"));
        Ok(Self {
            child,
            stdin,
            stdout,
        })
    }

    fn answer(&mut self) -> Result<String> {
        let mut line = String::new();
        if self.stdout.read_line(&mut line)? == 0 {
            bail!("bench-pinocchio exited");
        }
        let line = line.trim_end().to_string();
        match line.strip_prefix("ok") {
            Some(rest) => Ok(rest.trim().to_string()),
            None => Err(anyhow!("bench-pinocchio: {line}")),
        }
    }

    fn load(&mut self, a: &Arm) -> Result<()> {
        let mut msg = format!(
            "arm {} {} {} {}\n",
            a.name,
            a.urdf.display(),
            a.model.nv(),
            a.states.len()
        );
        for s in &a.states {
            let nums: Vec<String> = s.iter().flatten().map(|x| format!("{x:?}")).collect();
            msg.push_str(&nums.join(" "));
            msg.push('\n');
        }
        self.stdin.write_all(msg.as_bytes())?;
        self.stdin.flush()?;
        self.answer().map(|_| ())
    }

    /// The samples, and the child's (CPU ns, wall ns) over the request.
    fn measure(
        &mut self,
        arm: &str,
        algo: &str,
        samples: usize,
        batch: usize,
    ) -> Result<(Vec<f64>, (u64, u64))> {
        let (cpu0, t0) = (process_cpu_ns(self.child.id()), Instant::now());
        writeln!(self.stdin, "run {arm} {algo} {samples} {batch}")?;
        self.stdin.flush()?;
        let v: Vec<f64> = self
            .answer()?
            .split_whitespace()
            .map(|x| x.parse::<f64>())
            .collect::<Result<_, _>>()?;
        if v.len() != samples {
            bail!("bench-pinocchio gave {} samples, asked {samples}", v.len());
        }
        let cpu = process_cpu_ns(self.child.id()).saturating_sub(cpu0);
        Ok((v, (cpu, t0.elapsed().as_nanos() as u64)))
    }
}

impl Drop for Pinocchio {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "quit");
        let _ = self.stdin.flush();
        // it exits on "quit" or on EOF; make sure it is gone either way
        std::thread::sleep(std::time::Duration::from_millis(20));
        if !matches!(self.child.try_wait(), Ok(Some(_))) {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

fn merge(json_path: &Path, ratios_path: &Path) -> Result<()> {
    let mut doc: Value = serde_json::from_str(&std::fs::read_to_string(json_path)?)?;
    let r: Value = serde_json::from_str(&std::fs::read_to_string(ratios_path)?)?;
    merge_into(&mut doc, r)?;
    std::fs::write(json_path, serde_json::to_string_pretty(&doc)? + "\n")?;
    Ok(())
}

fn merge_into(doc: &mut Value, ratios: Value) -> Result<()> {
    let d = ratios
        .get("dynamics_over_pinocchio")
        .ok_or_else(|| anyhow!("no dynamics_over_pinocchio in the ratios file"))?
        .clone();
    let obj = doc
        .as_object_mut()
        .ok_or_else(|| anyhow!("bench JSON is not an object"))?;
    let r = obj.entry("ratios").or_insert_with(|| json!({}));
    r.as_object_mut()
        .ok_or_else(|| anyhow!("ratios is not an object"))?
        .insert("dynamics_over_pinocchio".into(), d);
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    if let Some(Cmd::Merge { json, ratios }) = &cli.cmd {
        return merge(json, ratios);
    }
    let pairs = cli.pairs.unwrap_or(if cli.quick { 5 } else { 9 });
    let samples = cli.samples.unwrap_or(if cli.quick { 2000 } else { 10000 });
    let batch = cli.batch.max(1);
    let mut rng = Rng(20261221);
    let arms: Vec<Arm> = ARMS
        .iter()
        .map(|n| arm(n, &cli.robots, &mut rng))
        .collect::<Result<_>>()?;
    let mut pin = match &cli.pinocchio {
        Some(bin) => {
            let mut p = Pinocchio::start(bin)?;
            for a in &arms {
                p.load(a)?;
            }
            Some(p)
        }
        None => None,
    };
    let mut results = vec![Pairs::default(); arms.len() * ALGOS.len()];
    for pair in 0..pairs + 1 {
        for (ai, a) in arms.iter().enumerate() {
            let mut data = Data::new(&a.model);
            for (gi, algo) in ALGOS.iter().enumerate() {
                let r = &mut results[ai * ALGOS.len() + gi];
                // pair 0 is warm-up for both sides, not recorded
                let ours_first = pair % 2 == 0;
                let mut theirs = None;
                if !ours_first {
                    if let Some(p) = pin.as_mut() {
                        theirs = Some(p.measure(a.name, algo, samples, batch)?);
                    }
                }
                let (cpu0, t0) = (thread_cpu_ns(), Instant::now());
                let ours = measure_ours(a, &mut data, algo, samples, batch)?;
                let ours_cpu = (thread_cpu_ns() - cpu0, t0.elapsed().as_nanos() as u64);
                if ours_first {
                    if let Some(p) = pin.as_mut() {
                        theirs = Some(p.measure(a.name, algo, samples, batch)?);
                    }
                }
                if pair > 0 {
                    r.ours.push(ours);
                    r.ours_cpu = (r.ours_cpu.0 + ours_cpu.0, r.ours_cpu.1 + ours_cpu.1);
                    if let Some((t, c)) = theirs {
                        r.theirs.push(t);
                        r.theirs_cpu = (r.theirs_cpu.0 + c.0, r.theirs_cpu.1 + c.1);
                    }
                }
            }
        }
    }
    drop(pin.take());
    let note = format!(
        "ns per call, each sample the mean of {batch} calls over {N_STATES} random states, {pairs} interleaved pairs pooled"
    );
    let mut rows = Vec::new();
    let mut ratios = serde_json::Map::new();
    for (ai, a) in arms.iter().enumerate() {
        for (gi, algo) in ALGOS.iter().enumerate() {
            let r = &results[ai * ALGOS.len() + gi];
            let key = format!("{algo}-{}", a.name);
            // the method once per side, on the first row
            let first = ai == 0 && gi == 0;
            rows.push(row(
                format!("dynamics-{key}"),
                &r.ours.concat(),
                pct(r.ours_cpu),
                first.then(|| note.clone()),
            ));
            if !r.theirs.is_empty() {
                let n = first.then(|| {
                    "Pinocchio 4.1.0's C++ (pin wheel, g++ -O3), same method; cpu % is its process over each request".to_string()
                });
                rows.push(row(
                    format!("pinocchio-{key}"),
                    &r.theirs.concat(),
                    pct(r.theirs_cpu),
                    n,
                ));
            }
            if let Some(v) = ratio(&key, r) {
                ratios.insert(key, v);
            }
        }
    }
    let lines: String = rows
        .iter()
        .map(|r| serde_json::to_string(r).unwrap() + "\n")
        .collect();
    match &cli.rows_out {
        Some(p) => std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(p)?
            .write_all(lines.as_bytes())?,
        None => print!("{lines}"),
    }
    eprintln!("dynamics / Pinocchio (median of {pairs} interleaved pairs of p50s):");
    for (k, v) in &ratios {
        let target = match v.get("met") {
            Some(m) => format!(
                "  target <= {TARGET}: {}",
                if m.as_bool() == Some(true) {
                    "met"
                } else {
                    "NOT met"
                }
            ),
            None => String::new(),
        };
        eprintln!(
            "  {k:<16} {:.3}x (min {:.3}, max {:.3}){target}",
            v["value"].as_f64().unwrap_or(f64::NAN),
            v["min"].as_f64().unwrap_or(f64::NAN),
            v["max"].as_f64().unwrap_or(f64::NAN)
        );
    }
    if let Some(p) = &cli.ratios_out {
        std::fs::write(
            p,
            serde_json::to_string_pretty(&json!({ "dynamics_over_pinocchio": ratios }))? + "\n",
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert!(quantile(&[], 0.5).is_nan());
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn rows_pool_samples_and_round_to_ns() {
        let r = row(
            "dynamics-rnea-panda".into(),
            &[100.4, 99.6, 300.0, 101.0],
            99.94,
            None,
        );
        assert_eq!((r.n, r.p50_ns, r.p99_ns, r.max_ns), (4, 100, 300, 300));
        assert_eq!(r.cpu_pct, 99.9);
        assert_eq!(pct((50, 100)), 50.0);
        assert_eq!(pct((50, 0)), 0.0);
        let j = serde_json::to_string(&r).unwrap();
        assert!(
            j.starts_with(r#"{"name":"dynamics-rnea-panda","n":4,"p50_ns":100,"p99_ns":300"#),
            "{j}"
        );
    }

    #[test]
    fn ratio_is_the_median_of_per_pair_ratios_not_the_ratio_of_pools() {
        // pair 2 ran on a slow machine: both sides 3x slower
        let p = Pairs {
            ours: vec![vec![120.0; 3], vec![360.0; 3], vec![130.0; 3]],
            theirs: vec![vec![100.0; 3], vec![300.0; 3], vec![100.0; 3]],
            ..Pairs::default()
        };
        let r = ratio("rnea-panda", &p).unwrap();
        assert_eq!(r["pairs"], json!([1.2, 1.2, 1.3]));
        assert_eq!(r["value"], json!(1.2));
        assert_eq!(r["met"], json!(true));
        assert_eq!(r["target"], json!("<= 1.5"));
        let slow = Pairs {
            ours: vec![vec![200.0], vec![160.0]],
            theirs: vec![vec![100.0], vec![100.0]],
            ..Pairs::default()
        };
        let r = ratio("aba-panda", &slow).unwrap();
        assert_eq!(r["value"], json!(1.8));
        assert_eq!(r["met"], json!(false));
        // only the Panda's RNEA and ABA carry the goal
        assert!(ratio("crba-ur5", &slow).unwrap().get("met").is_none());
        // no Pinocchio side: no ratio
        let alone = Pairs {
            ours: vec![vec![1.0]],
            ..Pairs::default()
        };
        assert!(ratio("rnea-panda", &alone).is_none());
    }

    #[test]
    fn merge_puts_the_ratios_under_ratios() {
        let mut doc = json!({"rows": [], "ratios": {"e2e_spin_over_floor": {"value": 1.1}}});
        merge_into(
            &mut doc,
            json!({"dynamics_over_pinocchio": {"rnea-panda": {"value": 1.2}}}),
        )
        .unwrap();
        assert_eq!(
            doc["ratios"]["dynamics_over_pinocchio"]["rnea-panda"]["value"],
            json!(1.2)
        );
        assert_eq!(doc["ratios"]["e2e_spin_over_floor"]["value"], json!(1.1));
        let mut bare = json!({"rows": []});
        merge_into(&mut bare, json!({"dynamics_over_pinocchio": {}})).unwrap();
        assert!(bare["ratios"]["dynamics_over_pinocchio"].is_object());
        assert!(merge_into(&mut bare, json!({"other": 1})).is_err());
    }
}
