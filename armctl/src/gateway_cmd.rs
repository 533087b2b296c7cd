//! `armctl gateway`: expose one namespace over zenoh (docs/remote.md).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context as _};
use gateway::server::Options;
use gateway::Reach;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Namespace of the system to expose.
    #[arg(long, default_value = "default", value_name = "NS")]
    namespace: String,
    /// Listen for remote peers here (a tls/ endpoint when the auth file has
    /// [tls]). Default: tcp/127.0.0.1:7447, this host only; name another
    /// address (e.g. tls/0.0.0.0:7447) to be reached from other machines.
    #[arg(long, value_name = "ENDPOINT", conflicts_with = "connect")]
    listen: Option<String>,
    /// Connect to a zenoh router instead of listening.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Option<String>,
    /// Forward swap, set, reset and plant set (needs --auth); without it the
    /// gateway is read-only.
    #[arg(long)]
    allow_control: bool,
    /// Authentication file (TOML: users_file, [tls]); see docs/remote.md.
    #[arg(long, value_name = "FILE")]
    auth: Option<PathBuf>,
    /// Accept control with user/password over plain tcp/ (authenticated, not
    /// encrypted; a warning is logged). Without it such a gateway refuses to start.
    #[arg(long)]
    insecure_plaintext: bool,
    /// Telemetry samples forwarded per second (the newest at each period).
    #[arg(long, default_value_t = 100.0, value_name = "HZ")]
    telemetry_hz: f64,
    /// How long a forwarded request waits for the daemon, s.
    #[arg(long, default_value_t = 2.0, value_name = "S")]
    request_timeout: f64,
}

/// This host only, zenoh's usual port: reaching the gateway from another
/// machine is a decision, named with --listen.
const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    rt_timing::shutdown::install();
    gateway::init_logging();
    if !(a.request_timeout.is_finite() && a.request_timeout > 0.0 && a.request_timeout <= 60.0) {
        bail!(
            "--request-timeout {}: must be in (0, 60]",
            a.request_timeout
        );
    }
    let auth = match &a.auth {
        Some(f) => Some(gateway::auth::GatewayAuth::load(f).context("--auth")?),
        None => None,
    };
    let reach = match (a.listen, a.connect) {
        (_, Some(c)) => Reach::Connect(c),
        (Some(l), None) => Reach::Listen(l),
        (None, None) => Reach::Listen(DEFAULT_LISTEN.to_string()),
    };
    let opts = Options {
        namespace: a.namespace,
        reach,
        allow_control: a.allow_control,
        auth,
        insecure_plaintext: a.insecure_plaintext,
        telemetry_hz: a.telemetry_hz,
        request_timeout: Duration::from_secs_f64(a.request_timeout),
    };
    gateway::server::run(opts, &rt_timing::shutdown::requested)?;
    Ok(ExitCode::SUCCESS)
}
