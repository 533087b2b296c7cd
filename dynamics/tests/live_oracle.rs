//! Pinocchio asked live: new random states (seed printed), every shipped arm,
//! compared as the fixtures are. Runs when the oracle Python can import
//! `pinocchio`: `$DYNAMICS_ORACLE_PYTHON`, else `target/oracle-venv/bin/python`
//! (scripts/oracle-venv.sh makes it; scripts/test.sh does so and sets
//! `DYNAMICS_ORACLE_REQUIRED=1`, which turns a missing oracle into a failure).
//! Otherwise it says on stderr, past the test harness's capture, that it was
//! skipped.

mod common;

use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{compare, model_for, ours, root, State, TOL};
use dynamics::{rnea, Data, Model};
use serde_json::{json, Value};

const STATES_PER_ARM: usize = 100;
const ORACLE_TIMEOUT: Duration = Duration::from_secs(120);

/// splitmix64: a seeded generator, so a failure can be replayed with its seed.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn say(msg: &str) {
    // straight to fd 2: the harness captures print!/eprint!, not this
    let _ = writeln!(std::io::stderr(), "{msg}");
}

fn oracle_python() -> Option<PathBuf> {
    let p = std::env::var_os("DYNAMICS_ORACLE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target/oracle-venv/bin/python"));
    let ok = Command::new(&p)
        .args(["-c", "import pinocchio"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    ok.then_some(p)
}

/// Random states within our model's limits (±π where unlimited), q̇ within the
/// velocity limits (at most 10), q̈ in ±10, and ABA's τ from another q̈.
fn draw(model: &Model, rng: &mut Rng) -> Vec<Value> {
    let n = model.nv();
    let mut data = Data::new(model);
    (0..STATES_PER_ARM)
        .map(|_| {
            let mut v = |f: &dyn Fn(&dynamics::Joint) -> (f64, f64)| -> Vec<f64> {
                model
                    .joints()
                    .iter()
                    .map(|j| {
                        let (lo, hi) = f(j);
                        rng.uniform(lo, hi)
                    })
                    .collect()
            };
            let q = v(&|j| {
                let l = j.limits;
                (
                    if l.lower.is_finite() {
                        l.lower
                    } else {
                        -std::f64::consts::PI
                    },
                    if l.upper.is_finite() {
                        l.upper
                    } else {
                        std::f64::consts::PI
                    },
                )
            });
            let qd = v(&|j| {
                let m = j.limits.velocity.min(10.0);
                (-m, m)
            });
            let qdd = v(&|_| (-10.0, 10.0));
            let other = v(&|_| (-10.0, 10.0));
            let tau_in = rnea(model, &mut data, &q, &qd, &other).unwrap().to_vec();
            assert_eq!(q.len(), n);
            json!({"q": q, "qd": qd, "qdd": qdd, "tau_in": tau_in})
        })
        .collect()
}

/// Runs the oracle with a bounded wait; the child is killed on timeout.
fn ask(python: &PathBuf, request: &Value) -> Value {
    let script = root().join("tests/oracle/live_oracle.py");
    let mut child = Command::new(python)
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the oracle");
    let body = request.to_string();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(body.as_bytes()));
    let mut stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        stdout.read_to_string(&mut s).map(|_| s)
    });
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if start.elapsed() > ORACLE_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the oracle did not answer within {ORACLE_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    writer.join().unwrap().expect("write the request");
    let out = reader.join().unwrap().expect("read the answer");
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).ok();
    assert!(status.success(), "oracle failed ({status}): {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("oracle answer: {e}: {out}"))
}

#[test]
fn live_pinocchio_agrees_on_new_random_states() {
    let Some(python) = oracle_python() else {
        let required = std::env::var("DYNAMICS_ORACLE_REQUIRED").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "DYNAMICS_ORACLE_REQUIRED=1 but no Python with pinocchio (run scripts/oracle-venv.sh)"
        );
        say("live_oracle: SKIPPED: no Python with `pinocchio` (set DYNAMICS_ORACLE_PYTHON or run scripts/oracle-venv.sh)");
        return;
    };
    let seed = std::env::var("DYNAMICS_ORACLE_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    let mut rng = Rng(seed);
    let arms = ["panda", "ur5", "xarm7", "paper", "xarm7_continuous"];
    let mut models = Vec::new();
    let mut request = Vec::new();
    for arm in arms {
        // the fixtures' configuration (tip, armature, payload), new states
        let fx = common::load_fixture(arm);
        let model = model_for(
            &fx.urdf,
            &fx.tip,
            &fx.armature,
            fx.payload.as_ref(),
            fx.gravity,
        );
        let states = draw(&model, &mut rng);
        request.push(json!({
            "urdf": root().join(&fx.urdf), "tip": fx.tip, "armature": fx.armature,
            "payload": fx.payload.as_ref().map(|p| json!({"mass": p.mass, "com": p.com, "inertia": p.inertia})),
            "gravity": fx.gravity, "states": states,
        }));
        models.push(model);
    }
    let answer = ask(&python, &json!({ "arms": request }));
    let version = answer["pinocchio"].as_str().unwrap_or("?").to_string();
    for (k, arm) in arms.iter().enumerate() {
        let model = &models[k];
        let mut data = Data::new(model);
        let mut worst = 0.0f64;
        for (i, (req, ans)) in request[k]["states"]
            .as_array()
            .unwrap()
            .iter()
            .zip(answer["arms"][k].as_array().unwrap())
            .enumerate()
        {
            let mut s = req.as_object().unwrap().clone();
            s.extend(ans.as_object().unwrap().clone());
            let s: State = serde_json::from_value(Value::Object(s)).unwrap();
            let o = ours(model, &mut data, &s.q, &s.qd, &s.qdd, &s.tau_in);
            for (what, e) in compare(&o, &s) {
                assert!(e <= TOL, "{arm} state {i} (seed {seed}): {what} differs from Pinocchio {version} by {e:.3e}");
                worst = worst.max(e);
            }
        }
        say(&format!("live_oracle: {arm}: {STATES_PER_ARM} new states agree with Pinocchio {version} (worst {worst:.1e}, seed {seed})"));
    }
}
