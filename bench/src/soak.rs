//! `bench-floor soak`: a long realtime run on the default configuration with
//! an observer that attaches and leaves every second (`armctl stats`,
//! `status` and a one-update `monitor` in turn), as an operator's tools
//! would. Prints each process's RSS at the start, after the first minute and
//! at the end, the /dev/shm entries before and after, the safe states that no
//! fault caused, the bridged input gaps and the deadline misses.
//!
//! The run passes if it ended with no safe state but the final shutdown,
//! /dev/shm is unchanged, and every process grew by at most 256 kB after its
//! first minute ([`assess`], tested on made-up rows). `scripts/soak.sh`
//! only execs this.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use launcher::{Child, ChildSpec, Output, StopSignals};

use crate::pyjson::{fmt_e, J};

/// Most a process may grow after its first minute, in all and in its heap, kB.
pub const GROWTH_LIMIT_KB: i64 = 256;

/// The processes sampled, by their `comm` (the kernel's 15-byte name), in the
/// order they are reported.
pub const PROCESSES: [&str; 3] = ["controller-daem", "trajectory-gen", "plant-sim"];

#[derive(Debug, Clone, clap::Args)]
pub struct SoakArgs {
    /// Minutes of realtime run, in (0, 1440].
    #[arg(long, default_value = "10", allow_hyphen_values = true)]
    pub minutes: String,
    /// No observer attaching every second.
    #[arg(long)]
    pub no_observer: bool,
    /// Also write the verdict as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Where arm-launch, the three processes and armctl are (default: next
    /// to this binary).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

/// One per-second sample of one process: t (s since start), RssAnon, RssFile,
/// RssShmem (kB).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    pub t: i64,
    pub anon: i64,
    pub file: i64,
    pub shmem: i64,
}

impl Sample {
    fn total(&self) -> i64 {
        self.anon + self.file + self.shmem
    }
}

/// One process's readings: VmRSS at 5 s, after 1 min and at the end, and its
/// per-second samples.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Readings {
    pub rss: [i64; 3],
    pub series: Vec<Sample>,
}

/// What the run left to judge.
#[derive(Debug, Clone)]
pub struct Run {
    /// `--minutes` as given.
    pub minutes: String,
    pub observer: bool,
    pub launcher_exit: i32,
    /// By process, in [`PROCESSES`] order (those found).
    pub processes: Vec<(String, Readings)>,
    pub shm_before: Vec<String>,
    pub shm_after: Vec<String>,
    /// The launcher's summary JSON, or why there is none.
    pub summary: Result<J, String>,
    pub out_dir: PathBuf,
}

/// The upper median of Python's `v[len(v) // 2]` (0 when empty).
fn med(mut v: Vec<i64>) -> i64 {
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

/// Growth after the first minute: the median of the last 30 s minus that of
/// 60-90 s, in all and of the heap (RssAnon); and the swing after 1 min.
pub fn growth(series: &[Sample]) -> (i64, i64, i64) {
    let tmax = series.iter().map(|s| s.t).max().unwrap_or(0);
    let early: Vec<&Sample> = series.iter().filter(|s| (60..90).contains(&s.t)).collect();
    let late: Vec<&Sample> = series.iter().filter(|s| s.t > tmax - 30).collect();
    let total = med(late.iter().map(|s| s.total()).collect())
        - med(early.iter().map(|s| s.total()).collect());
    let anon =
        med(late.iter().map(|s| s.anon).collect()) - med(early.iter().map(|s| s.anon).collect());
    let after: Vec<i64> = series.iter().filter(|s| s.t >= 60).map(Sample::total).collect();
    let swing = after.iter().max().unwrap_or(&0) - after.iter().min().unwrap_or(&0);
    (total, anon, swing)
}

fn sorted_diff(a: &[String], b: &[String]) -> Vec<String> {
    let mut v: Vec<String> = a.iter().filter(|x| !b.contains(x)).cloned().collect();
    v.sort();
    v.dedup();
    v
}

fn list_or_none(v: &[String]) -> String {
    if v.is_empty() {
        "none".into()
    } else {
        J::from(v.to_vec()).repr()
    }
}

fn gaps(g: Option<&J>) -> String {
    let n = |k: &str| g.and_then(|g| g.get(k)).cloned().unwrap_or(J::Int(0));
    let max_ms = n("max_ns").num().unwrap_or(0.0) / 1e6;
    format!(
        "{} bridged ({} past the grace), {} latched, longest {max_ms:.1} ms",
        n("bridged").repr(),
        n("over_grace").repr(),
        n("latched").repr()
    )
}

/// The verdict: the printed lines, the JSON and pass or fail.
pub struct Verdict {
    pub text: String,
    pub json: J,
    pub pass: bool,
}

/// Judges a run: every rule of the soak, on what [`Run`] holds.
pub fn assess(r: &Run) -> Verdict {
    let mut ok = true;
    let mut out = String::new();
    let mut line = |s: String| {
        out.push_str(&s);
        out.push('\n');
    };
    let yes = if r.observer { "yes" } else { "no" };
    line(format!(
        "soak: {} min realtime, default config, observer attaching every second: {yes}",
        r.minutes
    ));
    line(format!("launcher exit status {}", r.launcher_exit));
    ok &= r.launcher_exit == 0;
    line("RSS (kB): total at 5 s / 1 min / end; growth after the first minute as the median of the".into());
    line("last 30 s minus the median of 60-90 s, in all and of the process's own heap (RssAnon):".into());
    let mut rows = J::obj();
    for (name, p) in &r.processes {
        let [r0, r1, r2] = p.rss;
        let (g_total, g_anon, swing) = growth(&p.series);
        let mut row = J::obj();
        row.set("rss_kb_start", r0);
        row.set("rss_kb_1min", r1);
        row.set("rss_kb_end", r2);
        row.set("growth_after_1min_kb", g_total);
        row.set("anon_growth_after_1min_kb", g_anon);
        row.set("swing_after_1min_kb", swing);
        rows.set(name, row);
        let bad = g_total > GROWTH_LIMIT_KB || g_anon > GROWTH_LIMIT_KB;
        ok &= !bad;
        let flag = if bad { "   ** more than 256 kB **" } else { "" };
        line(format!(
            "  {name:<18} {r0} / {r1} / {r2}: growth {g_total:+} kB, heap {g_anon:+} kB (swing after 1 min {swing} kB){flag}"
        ));
    }
    line(format!("per-second RSS by kind: {}/rss.csv", r.out_dir.display()));
    let added = sorted_diff(&r.shm_after, &r.shm_before);
    let removed = sorted_diff(&r.shm_before, &r.shm_after);
    line(format!(
        "/dev/shm: {} entries before, {} after; added {}, removed {}",
        r.shm_before.len(),
        r.shm_after.len(),
        list_or_none(&added),
        list_or_none(&removed)
    ));
    ok &= added.is_empty();
    let s = match &r.summary {
        Ok(s) => s.clone(),
        Err(e) => {
            line(format!("no summary: {e}"));
            ok = false;
            J::obj()
        }
    };
    // Safe states other than the final shutdown: none was provoked.
    let unc: Vec<J> = match s.get("safe_states") {
        Some(J::List(v)) => v
            .iter()
            .filter(|x| x.get("cause").and_then(J::as_str) != Some("shutdown"))
            .cloned()
            .collect(),
        _ => Vec::new(),
    };
    let empty = J::obj();
    let p = s.get("plant").unwrap_or(&empty);
    let pf = p.get("faults").unwrap_or(p);
    let unc_text = if unc.is_empty() {
        String::new()
    } else {
        J::List(unc.clone()).repr()
    };
    line(format!("safe states no fault caused: {} {unc_text}", unc.len()));
    ok &= unc.is_empty();
    line(format!("state gaps: {}", gaps(s.get("state_gaps"))));
    line(format!("setpoint gaps: {}", gaps(s.get("setpoint_gaps"))));
    let plant_safe = pf.get("safe_state").cloned().unwrap_or(J::Null);
    line(format!(
        "plant command gaps: {}; plant safe state: {}",
        gaps(p.get("command_gaps")),
        match &plant_safe {
            J::Str(s) => s.clone(),
            v => v.repr(),
        }
    ));
    ok &= !plant_safe.truthy();
    let get = |k: &str| s.get(k).cloned().unwrap_or(J::Null);
    let sci = |k: &str| fmt_e(s.get(k).and_then(J::num).unwrap_or(f64::NAN), 3);
    line(format!(
        "deadline misses {} of {} ticks; I1 = {}, I2 = {}",
        get("deadline_misses").repr(),
        get("ticks").repr(),
        sci("i1"),
        sci("i2")
    ));
    let mut json = J::obj();
    json.set("minutes", r.minutes.parse::<f64>().unwrap_or(f64::NAN));
    json.set("observer", r.observer);
    json.set("launcher_exit", r.launcher_exit as i64);
    json.set("rss", rows);
    json.set("shm_added", added);
    json.set("shm_removed", removed);
    json.set("unprovoked_safe_states", J::List(unc));
    json.set("state_gaps", get("state_gaps"));
    json.set("setpoint_gaps", get("setpoint_gaps"));
    json.set("command_gaps", p.get("command_gaps").cloned().unwrap_or(J::Null));
    json.set("deadline_misses", get("deadline_misses"));
    json.set("ticks", get("ticks"));
    json.set("i1", get("i1"));
    json.set("i2", get("i2"));
    json.set("pass", ok);
    line(if ok { "soak: PASS" } else { "soak: FAIL" }.into());
    Verdict {
        text: out,
        json,
        pass: ok,
    }
}

/// `--minutes`: a number in (0, 1440].
pub fn parse_minutes(m: &str) -> Option<f64> {
    m.trim()
        .parse::<f64>()
        .ok()
        .filter(|m| *m > 0.0 && *m <= 1440.0)
}

fn shm_entries() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// The three processes of namespace `ns`, by `comm`: those whose command
/// line has `--namespace ns`.
fn find_processes(ns: &str) -> Vec<(String, i32)> {
    let Ok(all) = procfs::process::all_processes() else {
        return Vec::new();
    };
    let mut found: Vec<(String, i32)> = Vec::new();
    for p in all.flatten() {
        let Ok(cmd) = p.cmdline() else { continue };
        if !cmd.windows(2).any(|w| w[0] == "--namespace" && w[1] == ns) {
            continue;
        }
        let Ok(stat) = p.stat() else { continue };
        if PROCESSES.contains(&stat.comm.as_str()) {
            found.push((stat.comm, p.pid));
        }
    }
    found.sort_by_key(|(c, _)| PROCESSES.iter().position(|x| x == c));
    found
}

/// VmRSS, kB (0 once the process is gone).
fn vm_rss(pid: i32) -> i64 {
    procfs::process::Process::new(pid)
        .and_then(|p| p.status())
        .ok()
        .and_then(|s| s.vmrss)
        .map_or(0, |v| v as i64)
}

fn sample(pid: i32, t: i64) -> Option<Sample> {
    let s = procfs::process::Process::new(pid).ok()?.status().ok()?;
    Some(Sample {
        t,
        anon: s.rssanon? as i64,
        file: s.rssfile.unwrap_or(0) as i64,
        shmem: s.rssshmem.unwrap_or(0) as i64,
    })
}

/// The observer of second `k`: `armctl stats`, `status`, `monitor --count 1`
/// in turn, each bounded to 10 s.
fn observe(bin: &Path, ns: &str, k: u64) {
    let args: &[&str] = match k % 3 {
        0 => &["stats"],
        1 => &["status"],
        _ => &["monitor", "--count", "1"],
    };
    let spec = ChildSpec::new_tool(bin.join("armctl"))
        .args(args.iter().copied())
        .args(["--namespace", ns])
        .stdout(Output::Null)
        .stderr(Output::Null);
    if let Ok(mut c) = Child::spawn(spec) {
        if c.wait_timeout(Duration::from_secs(10)).is_none() {
            let _ = c.kill();
        }
    }
}

/// Sleeps `d`, or less when a stop signal comes (then true).
fn nap(signals: &StopSignals, d: Duration) -> bool {
    let until = Instant::now() + d;
    while Instant::now() < until {
        if signals.requested().is_some() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20).min(until - Instant::now()));
    }
    signals.requested().is_some()
}

fn fail(msg: &str, code: u8) -> std::process::ExitCode {
    eprintln!("soak: {msg}");
    std::process::ExitCode::from(code)
}

/// Runs the soak and prints its verdict; the exit code is 0 on a pass.
pub fn main(a: &SoakArgs, signals: &StopSignals) -> std::process::ExitCode {
    use std::process::ExitCode;
    let Some(minutes) = parse_minutes(&a.minutes) else {
        return fail(
            &format!("--minutes '{}': want a number in (0, 1440]", a.minutes),
            2,
        );
    };
    let bin = crate::system::bin_dir(a.bin_dir.as_deref());
    for b in ["plant-sim", "trajectory-gen", "controller-daemon", "armctl", "arm-launch"] {
        if !bin.join(b).is_file() {
            return fail(
                &format!("{}/{b} missing: cargo build --release --bins", bin.display()),
                1,
            );
        }
    }
    let secs = (minutes * 60.0) as i64;
    let ns = format!("soak-{}", std::process::id());
    let out = match make_out_dir() {
        Ok(d) => d,
        Err(e) => return fail(&format!("cannot make the output folder: {e}"), 1),
    };
    let before = shm_entries();
    let _ = std::fs::write(out.join("shm.before"), before.join("\n") + "\n");
    let spec = ChildSpec::new_tool(bin.join("arm-launch"))
        .args(["--bin-dir".into(), bin.clone().into_os_string()])
        .args(["--duration".to_string(), secs.to_string()])
        .args(["--namespace", ns.as_str()])
        .arg("--out-dir")
        .arg(out.join("run"))
        .arg("--summary-json")
        .arg(out.join("summary.json"))
        .log(out.join("launch.log"));
    let mut launcher = match Child::spawn(spec) {
        Ok(c) => c,
        Err(e) => return fail(&format!("cannot start the launcher: {e}"), 1),
    };
    let interrupted = |launcher: &mut Child| {
        let _ = launcher.request_stop(libc::SIGTERM);
        let _ = launcher.wait_timeout(Duration::from_secs(60));
        eprintln!("soak: interrupted; logs in {}", out.display());
        ExitCode::from(130)
    };
    // The three processes of this namespace, by name (bounded wait).
    let mut procs = Vec::new();
    for _ in 0..100 {
        procs = find_processes(&ns);
        if procs.len() >= 3 {
            break;
        }
        if nap(signals, Duration::from_millis(100)) {
            return interrupted(&mut launcher);
        }
    }
    if procs.len() < 3 {
        let _ = launcher.request_stop(libc::SIGTERM);
        let _ = launcher.wait_timeout(Duration::from_secs(60));
        return fail(
            &format!(
                "the three processes did not start; see {}/launch.log",
                out.display()
            ),
            1,
        );
    }
    let Some(readings) = watch(&mut launcher, signals, &procs, a, &bin, &ns, secs, &out) else {
        return interrupted(&mut launcher);
    };
    let lrc = launcher
        .wait_timeout(Duration::from_secs(120))
        .map_or(1, |e| e.code());
    let after = shm_entries();
    let _ = std::fs::write(out.join("shm.after"), after.join("\n") + "\n");
    let run = Run {
        minutes: a.minutes.clone(),
        observer: !a.no_observer,
        launcher_exit: lrc,
        processes: readings,
        shm_before: before,
        shm_after: after,
        summary: std::fs::read_to_string(out.join("summary.json"))
            .map_err(|e| e.to_string())
            .and_then(|t| crate::pyjson::parse(&t).map_err(|e| e.to_string())),
        out_dir: out.clone(),
    };
    let v = assess(&run);
    print!("{}", v.text);
    if let Some(p) = &a.json {
        if let Err(e) = std::fs::write(p, v.json.dump(1)) {
            eprintln!("soak: cannot write {}: {e}", p.display());
        }
    }
    println!("logs: {}", out.display());
    if v.pass {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// Samples every second while the launcher runs (at most the run plus 30 s),
/// with the observer in turn; `None` if a stop signal came.
#[allow(clippy::too_many_arguments)]
fn watch(
    launcher: &mut Child,
    signals: &StopSignals,
    procs: &[(String, i32)],
    a: &SoakArgs,
    bin: &Path,
    ns: &str,
    secs: i64,
    out: &Path,
) -> Option<Vec<(String, Readings)>> {
    let mut readings: Vec<(String, Readings)> = procs
        .iter()
        .map(|(c, _)| (c.clone(), Readings::default()))
        .collect();
    let mut csv = String::from("t_s,process,rss_anon_kb,rss_file_kb,rss_shmem_kb\n");
    if nap(signals, Duration::from_secs(5)) {
        return None;
    }
    for (i, (_, pid)) in procs.iter().enumerate() {
        readings[i].1.rss[0] = vm_rss(*pid);
    }
    let t0 = Instant::now();
    let (mut t, mut k, mut first_minute_done) = (5i64, 0u64, false);
    while launcher.try_reap().is_none() && t < secs + 30 {
        if !a.no_observer {
            observe(bin, ns, k);
            k += 1;
        }
        if nap(signals, Duration::from_secs(1)) {
            return None;
        }
        t = t0.elapsed().as_secs() as i64 + 5;
        for (i, (c, pid)) in procs.iter().enumerate() {
            if let Some(s) = sample(*pid, t) {
                csv += &format!("{t},{c},{},{},{}\n", s.anon, s.file, s.shmem);
                readings[i].1.series.push(s);
            }
        }
        if !first_minute_done && t >= 60 {
            for (i, (_, pid)) in procs.iter().enumerate() {
                readings[i].1.rss[1] = vm_rss(*pid);
            }
            first_minute_done = true;
        }
        // the last reading while they still run
        if t <= secs - 2 {
            for (i, (_, pid)) in procs.iter().enumerate() {
                let r = vm_rss(*pid);
                if r != 0 {
                    readings[i].1.rss[2] = r;
                }
            }
        }
    }
    let _ = std::fs::write(out.join("rss.csv"), csv);
    Some(readings)
}

/// `$TMPDIR/soak.XXXXXX`, made for this run only.
fn make_out_dir() -> std::io::Result<PathBuf> {
    let base = std::env::var_os("TMPDIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/tmp"));
    let stamp = rt_timing::now_ns();
    for i in 0..100u64 {
        let d = base.join(format!("soak.{:06x}", (stamp / 1000 + i * 7919) % 0xff_ffff));
        match std::fs::create_dir(&d) {
            Ok(()) => return Ok(d),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::other("no free name"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(anon: i64, from: i64, to: i64, grow_after: Option<(i64, i64)>) -> Vec<Sample> {
        (from..=to)
            .map(|t| {
                let extra = grow_after.map_or(0, |(at, kb)| if t >= at { kb } else { 0 });
                Sample {
                    t,
                    anon: anon + extra,
                    file: 1000,
                    shmem: 500,
                }
            })
            .collect()
    }

    fn summary(extra: &str) -> J {
        crate::pyjson::parse(&format!(
            r#"{{"ticks": 120000, "deadline_misses": 0, "i1": 0.000123, "i2": 4.5e-05,
               "state_gaps": {{"bridged": 2, "over_grace": 0, "latched": 0, "max_ns": 1500000}},
               "setpoint_gaps": {{"bridged": 0, "over_grace": 0, "latched": 0, "max_ns": 0}},
               "safe_states": [{{"tick": 119999, "cause": "shutdown"}}]{extra},
               "plant": {{"command_gaps": {{"bridged": 1, "over_grace": 0, "latched": 0, "max_ns": 2000000}},
                          "faults": {{"safe_state": null}}}}}}"#
        ))
        .unwrap()
    }

    fn run(series: Vec<Sample>, s: J) -> Run {
        Run {
            minutes: "2".into(),
            observer: true,
            launcher_exit: 0,
            processes: vec![(
                "plant-sim".into(),
                Readings {
                    rss: [9000, 9100, 9100],
                    series,
                },
            )],
            shm_before: vec!["a".into()],
            shm_after: vec!["a".into()],
            summary: Ok(s),
            out_dir: "/tmp/soak.x".into(),
        }
    }

    #[test]
    fn a_quiet_run_passes_and_prints_every_line() {
        let v = assess(&run(flat(8000, 6, 125, None), summary("")));
        assert!(v.pass, "{}", v.text);
        assert_eq!(
            v.text,
            "soak: 2 min realtime, default config, observer attaching every second: yes\n\
             launcher exit status 0\n\
             RSS (kB): total at 5 s / 1 min / end; growth after the first minute as the median of the\n\
             last 30 s minus the median of 60-90 s, in all and of the process's own heap (RssAnon):\n\
             \x20 plant-sim          9000 / 9100 / 9100: growth +0 kB, heap +0 kB (swing after 1 min 0 kB)\n\
             per-second RSS by kind: /tmp/soak.x/rss.csv\n\
             /dev/shm: 1 entries before, 1 after; added none, removed none\n\
             safe states no fault caused: 0 \n\
             state gaps: 2 bridged (0 past the grace), 0 latched, longest 1.5 ms\n\
             setpoint gaps: 0 bridged (0 past the grace), 0 latched, longest 0.0 ms\n\
             plant command gaps: 1 bridged (0 past the grace), 0 latched, longest 2.0 ms; plant safe state: None\n\
             deadline misses 0 of 120000 ticks; I1 = 1.230e-04, I2 = 4.500e-05\n\
             soak: PASS\n"
        );
        assert_eq!(v.json.get("pass"), Some(&J::Bool(true)));
        assert_eq!(v.json.get("minutes"), Some(&J::Float(2.0)));
    }

    #[test]
    fn growth_is_late_median_minus_early_median_and_over_256_kb_fails() {
        // +300 kB of heap from t = 100 s on: the last 30 s all have it
        let s = flat(8000, 6, 125, Some((100, 300)));
        assert_eq!(growth(&s), (300, 300, 300));
        let v = assess(&run(s, summary("")));
        assert!(!v.pass);
        assert!(v.text.contains("growth +300 kB, heap +300 kB (swing after 1 min 300 kB)   ** more than 256 kB **"), "{}", v.text);
        // exactly 256 kB is still within the limit
        let v = assess(&run(flat(8000, 6, 125, Some((100, 256))), summary("")));
        assert!(v.pass, "{}", v.text);
        // a spike that is gone again by the end is swing, not growth
        let mut s = flat(8000, 6, 125, None);
        s[80].anon += 5000;
        assert_eq!(growth(&s), (0, 0, 5000));
        assert!(assess(&run(s, summary(""))).pass);
    }

    #[test]
    fn an_unprovoked_safe_state_a_plant_safe_state_or_a_leaked_shm_entry_fails() {
        let s = summary(r#", "extra": 1"#);
        let mut with_stale = s.clone();
        with_stale.set(
            "safe_states",
            crate::pyjson::parse(r#"[{"tick": 5, "cause": "stale_state"}, {"tick": 9, "cause": "shutdown"}]"#).unwrap(),
        );
        let v = assess(&run(flat(8000, 6, 125, None), with_stale));
        assert!(!v.pass);
        assert!(v.text.contains("safe states no fault caused: 1 [{'tick': 5, 'cause': 'stale_state'}]\n"), "{}", v.text);

        let mut plant_held = s.clone();
        plant_held.set(
            "plant",
            crate::pyjson::parse(r#"{"faults": {"safe_state": "command_timeout"}}"#).unwrap(),
        );
        let v = assess(&run(flat(8000, 6, 125, None), plant_held));
        assert!(!v.pass);
        assert!(v.text.contains("plant safe state: command_timeout\n"), "{}", v.text);

        let mut r = run(flat(8000, 6, 125, None), s);
        r.shm_after.push("iox2_leak".into());
        let v = assess(&r);
        assert!(!v.pass);
        assert!(v.text.contains("added ['iox2_leak'], removed none"), "{}", v.text);
        assert_eq!(v.json.get("shm_added"), Some(&J::from(vec!["iox2_leak"])));
    }

    #[test]
    fn a_failed_launcher_or_a_missing_summary_fails() {
        let mut r = run(flat(8000, 6, 125, None), summary(""));
        r.launcher_exit = 1;
        assert!(!assess(&r).pass);
        let mut r = run(flat(8000, 6, 125, None), summary(""));
        r.summary = Err("No such file or directory (os error 2)".into());
        let v = assess(&r);
        assert!(!v.pass);
        assert!(v.text.contains("no summary: No such file"));
        assert!(v.text.contains("deadline misses None of None ticks; I1 = nan, I2 = nan"), "{}", v.text);
    }

    #[test]
    fn minutes_must_be_in_0_to_1440() {
        assert_eq!(parse_minutes("10"), Some(10.0));
        assert_eq!(parse_minutes("0.5"), Some(0.5));
        for bad in ["0", "-1", "1441", "nan", "x", ""] {
            assert_eq!(parse_minutes(bad), None, "{bad}");
        }
    }
}
