//! A remote `armctl`'s end: one zenoh session in client mode to one gateway.
//! No iceoryx2 here, by design: the remote host shares no memory and no
//! iceoryx2 domain with the controller host.

use std::time::Duration;

use zenoh::Wait as _;

use crate::auth::ClientAuth;
use crate::wire::{self, Reply, Request};
use crate::GatewayError;

/// Why a remote command got no answer from the system.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    /// Nothing answered within the timeout: no gateway, or the gateway's
    /// daemon is not running (`armctl` exits 2, as locally).
    #[error("{0}")]
    NoAnswer(String),
    /// Something listens at the endpoint but refused this session: wrong or
    /// missing credentials or certificate (exit 1, a refusal).
    #[error("{0}")]
    Refused(String),
    #[error(transparent)]
    Setup(#[from] GatewayError),
    #[error("{0}")]
    Other(String),
}

pub struct Remote {
    session: zenoh::Session,
    endpoint: String,
    namespace: String,
    timeout: Duration,
    /// Who this session controls as (its user, else its certificate's
    /// common name): changes go to that operator's key.
    operator: Option<String>,
}

/// True if a TCP connection to the endpoint's address opens: something
/// listens there, so a failed zenoh session was refused, not unanswered.
fn something_listens(endpoint: &str, timeout: Duration) -> bool {
    use std::net::ToSocketAddrs;
    let Some((_, rest)) = endpoint.split_once('/') else {
        return false;
    };
    let addr = rest.split(['?', '#']).next().unwrap_or_default();
    let Ok(mut addrs) = addr.to_socket_addrs() else {
        return false;
    };
    addrs.any(|a| std::net::TcpStream::connect_timeout(&a, timeout).is_ok())
}

impl Remote {
    pub fn open(
        endpoint: &str,
        auth: Option<&ClientAuth>,
        namespace: &str,
        timeout: Duration,
    ) -> Result<Self, RemoteError> {
        ipc_types::Namespace::new(namespace).map_err(|e| RemoteError::Other(e.to_string()))?;
        let config = crate::client_config(endpoint, auth)?;
        match zenoh::open(config).wait() {
            Ok(session) => Ok(Self {
                session,
                endpoint: endpoint.to_string(),
                namespace: namespace.to_string(),
                timeout,
                operator: auth.and_then(ClientAuth::operator),
            }),
            Err(e) if something_listens(endpoint, timeout) => Err(RemoteError::Refused(format!(
                "the gateway at {endpoint} refused this session (credentials, certificate or \
                 protocol do not match what it requires; its log names the cause): {e}"
            ))),
            Err(e) => Err(RemoteError::NoAnswer(format!(
                "no gateway answers at {endpoint}: {e}"
            ))),
        }
    }

    pub fn zid(&self) -> String {
        self.session.zid().to_string()
    }

    fn key(&self, topic: &str) -> String {
        wire::key(&self.namespace, topic)
    }

    /// The first reply to a query on `key`, as bytes.
    fn get(&self, key: &str, payload: Option<Vec<u8>>) -> Result<Vec<u8>, RemoteError> {
        let mut b = self.session.get(key).timeout(self.timeout);
        if let Some(p) = payload {
            b = b.payload(p);
        }
        let replies = b
            .wait()
            .map_err(|e| RemoteError::Other(format!("query {key}: {e}")))?;
        // the channel closes when the query is finished (answered or timed out)
        // zenoh itself ends an unanswered query with the error "Timeout"
        let answered = replies.recv().ok().filter(
            |r| !matches!(r.result(), Err(e) if e.payload().to_bytes().as_ref() == b"Timeout"),
        );
        match answered {
            Some(r) => match r.result() {
                Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                Err(e) => Err(RemoteError::Other(format!(
                    "the gateway answered {key} with an error: {}",
                    String::from_utf8_lossy(&e.payload().to_bytes())
                ))),
            },
            None if key.contains(crate::acl::OP_TOPIC) => Err(RemoteError::NoAnswer(format!(
                "no gateway of namespace {:?} answered at {} within {} s (a gateway drops a \
                 change sent as an operator the session did not authenticate as: this one is \
                 {:?}, the user or the certificate name of --remote-auth)",
                self.namespace,
                self.endpoint,
                self.timeout.as_secs_f64(),
                self.operator.as_deref().unwrap_or("-"),
            ))),
            None => Err(RemoteError::NoAnswer(format!(
                "no gateway of namespace {:?} answered at {} within {} s",
                self.namespace,
                self.endpoint,
                self.timeout.as_secs_f64()
            ))),
        }
    }

    /// One control (or plant) request through the gateway: a change on this
    /// operator's own key, anything else on the shared one.
    pub fn request(&self, mut req: Request) -> Result<Reply, RemoteError> {
        req.zid = self.zid();
        let body = serde_json::to_vec(&req).map_err(|e| RemoteError::Other(e.to_string()))?;
        let key = match (&self.operator, req.changes_the_system()) {
            (Some(op), true) => crate::acl::op_key(&self.namespace, op),
            _ => self.key(wire::topic::CONTROL),
        };
        let bytes = self.get(&key, Some(body))?;
        serde_json::from_slice(&bytes)
            .map_err(|e| RemoteError::Other(format!("the gateway's reply does not parse: {e}")))
    }

    /// The gateway's latest stats snapshot (JSON of `api::StatsSnapshot`).
    pub fn stats(&self) -> Result<String, RemoteError> {
        let bytes = self.get(&self.key(wire::topic::STATS), None)?;
        // the gateway says NoAnswer as a Reply when it has no stats yet
        if let Ok(Reply::NoAnswer { reason }) = serde_json::from_slice::<Reply>(&bytes) {
            return Err(RemoteError::NoAnswer(reason));
        }
        String::from_utf8(bytes).map_err(|e| RemoteError::Other(e.to_string()))
    }

    /// A subscription to one of the gateway's publications.
    pub fn subscribe(
        &self,
        topic: &str,
    ) -> Result<
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
        RemoteError,
    > {
        let key = self.key(topic);
        self.session
            .declare_subscriber(&key)
            .wait()
            .map_err(|e| RemoteError::Other(format!("subscribe {key}: {e}")))
    }

    pub fn close(self) {
        let _ = self.session.close().wait();
    }
}
