//! The zenoh side of the system (docs/remote.md).
//!
//! - [`server`]: the gateway. On the controller host, off the control loop: an
//!   iceoryx2 subscriber of telemetry and stats and a client of the local
//!   control services, like `armctl`. It publishes under `arm/<namespace>/...`
//!   and answers control requests through a zenoh queryable.
//! - [`client`]: what a remote `armctl` uses. zenoh only: it creates no
//!   iceoryx2 node, so it shares nothing with the controller host but a socket.
//! - [`auth`]: the files that lock both ends down (zenoh usrpwd, mTLS).
//! - [`wire`]: key expressions and JSON payloads.
//! - [`acl`]: zenoh's access control, which keys each session may reach.

pub mod acl;
pub mod auth;
pub mod client;
pub mod server;
pub mod wire;

pub use zenoh;

/// What can go wrong setting up either end.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    #[error("zenoh config {key} = {value}: {detail}")]
    Config {
        key: String,
        value: String,
        detail: String,
    },
    #[error(
        "endpoint {endpoint:?}: {detail} (expected e.g. tcp/192.168.1.10:7447 or tls/host:7447)"
    )]
    Endpoint { endpoint: String, detail: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Auth(#[from] auth::AuthError),
    #[error(transparent)]
    Ipc(#[from] ipc_types::IpcError),
    #[error("{0}")]
    Usage(String),
}

pub(crate) fn set(c: &mut zenoh::Config, key: &str, value: &str) -> Result<(), GatewayError> {
    c.insert_json5(key, value)
        .map_err(|e| GatewayError::Config {
            key: key.to_string(),
            value: value.to_string(),
            detail: e.to_string(),
        })
}

/// An endpoint as zenoh parses it, checked early so a typo is named.
fn endpoint_json(ep: &str) -> Result<String, GatewayError> {
    use std::str::FromStr;
    zenoh::config::EndPoint::from_str(ep).map_err(|e| GatewayError::Endpoint {
        endpoint: ep.to_string(),
        detail: e.to_string(),
    })?;
    Ok(serde_json::to_string(&[ep]).expect("strings serialize"))
}

/// Nothing is discovered, nothing is announced: each end talks only to the
/// endpoints it is given. Multicast scouting would send to the LAN by itself,
/// and gossip would pass our peers on to strangers.
fn closed(c: &mut zenoh::Config) -> Result<(), GatewayError> {
    set(c, "scouting/multicast/enabled", "false")?;
    set(c, "scouting/gossip/enabled", "false")?;
    Ok(())
}

/// Where the gateway's zenoh session is reachable.
#[derive(Debug, Clone)]
pub enum Reach {
    Listen(String),
    Connect(String),
}

/// The largest message the gateway takes from a peer (zenoh drops larger
/// ones before they are reassembled; its default is 1 GiB). A request is a
/// few hundred bytes of JSON.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;

/// The gateway's zenoh configuration: closed, bounded, and with the access
/// control of [`acl::config`].
pub fn gateway_config(
    reach: &Reach,
    auth: Option<&auth::GatewayAuth>,
    acl: &serde_json::Value,
) -> Result<zenoh::Config, GatewayError> {
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", "\"peer\"")?;
    closed(&mut c)?;
    set(
        &mut c,
        "transport/link/rx/max_message_size",
        &MAX_MESSAGE_BYTES.to_string(),
    )?;
    set(&mut c, "access_control", &acl.to_string())?;
    match reach {
        Reach::Listen(ep) => set(&mut c, "listen/endpoints", &endpoint_json(ep)?)?,
        Reach::Connect(ep) => {
            set(&mut c, "listen/endpoints", "[]")?;
            set(&mut c, "connect/endpoints", &endpoint_json(ep)?)?;
        }
    }
    if let Some(a) = auth {
        a.apply(&mut c)?;
    }
    Ok(c)
}

/// A remote client's zenoh configuration: client mode, one endpoint.
pub fn client_config(
    endpoint: &str,
    auth: Option<&auth::ClientAuth>,
) -> Result<zenoh::Config, GatewayError> {
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", "\"client\"")?;
    closed(&mut c)?;
    set(&mut c, "connect/endpoints", &endpoint_json(endpoint)?)?;
    if let Some(a) = auth {
        a.apply(&mut c)?;
    }
    Ok(c)
}

/// Logs from zenoh itself (a refused handshake names the peer's address
/// there) go to stderr; `RUST_LOG` overrides the level.
pub fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn,zenoh=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_endpoint_is_named() {
        let e = client_config("tcp:127.0.0.1", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("tcp:127.0.0.1"), "{e}");
        assert!(client_config("tcp/127.0.0.1:7447", None).is_ok());
    }
}
