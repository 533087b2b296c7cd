//! The links of each transport: crossbeam channels (threads), iceoryx2 pub-sub
//! with or without events (processes), UDP and Unix datagram sockets (processes).

use std::io::ErrorKind;
use std::net::UdpSocket;
use std::os::unix::net::UnixDatagram;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TryRecvError};
use ipc_types::{
    publisher, state_service, subscriber, topic, topic_event, IpcNode, JointState, Listen,
    Namespace, Notif, Pub, Sub,
};

use crate::pingpong::{decode, encode, Link, MSG_LEN};

// ---------------------------------------------------------------- crossbeam

pub struct ChannelLink {
    pub tx: Sender<JointState>,
    pub rx: Receiver<JointState>,
}

impl Link for ChannelLink {
    #[inline]
    fn send(&mut self, m: &JointState) -> bool {
        // bounded(1): the peer has taken the previous message before answering it
        self.tx.send(*m).is_ok()
    }
    #[inline]
    fn try_recv(&mut self) -> Option<JointState> {
        match self.rx.try_recv() {
            Ok(m) => Some(m),
            Err(TryRecvError::Empty) => None,
            // the pinger is gone: behave like an end-of-run message
            Err(TryRecvError::Disconnected) => Some(JointState {
                flags: ipc_types::FLAG_END_OF_RUN,
                ..Default::default()
            }),
        }
    }
    #[inline]
    fn idle(&mut self, _timeout_ns: u64) {
        core::hint::spin_loop();
    }
}

// ---------------------------------------------------------------- iceoryx2

/// The two directions of an iceoryx2 ping-pong: each is a latest-value
/// `JointState` service built by the system's own `ipc_types::state_service`
/// (buffer 1, history 1, safe overflow), in its own per-run namespace.
pub fn iox_namespaces(tag: &str) -> anyhow::Result<(Namespace, Namespace)> {
    let a = Namespace::new(&format!("{tag}-ping"))?;
    let b = Namespace::new(&format!("{tag}-pong"))?;
    Ok((a, b))
}

pub struct IoxLink {
    publisher: Pub<JointState>,
    subscriber: Sub<JointState>,
    /// `Some` in event mode: notify after each send, block on the listener.
    notifier: Option<Notif>,
    listener: Option<Listen>,
    // dropped last: ports must go before their node
    _node: IpcNode,
}

impl IoxLink {
    /// `send_ns` is the direction this side publishes on, `recv_ns` the one it reads.
    pub fn open(
        node_name: &str,
        send_ns: &Namespace,
        recv_ns: &Namespace,
        event: bool,
    ) -> anyhow::Result<Self> {
        let node = ipc_types::create_node(node_name)?;
        let out = state_service(&node, send_ns)?;
        let inp = state_service(&node, recv_ns)?;
        let publisher = publisher(&out, &send_ns.service(topic::JOINT_STATE))?;
        let subscriber = subscriber(&inp, &recv_ns.service(topic::JOINT_STATE), 1)?;
        let (notifier, listener) = if event {
            let out_ev = topic_event(&node, send_ns, topic::JOINT_STATE, false)?;
            let in_ev = topic_event(&node, recv_ns, topic::JOINT_STATE, true)?;
            (Some(out_ev.notifier), in_ev.listener)
        } else {
            (None, None)
        };
        Ok(Self {
            publisher,
            subscriber,
            notifier,
            listener,
            _node: node,
        })
    }
}

impl Link for IoxLink {
    #[inline]
    fn send(&mut self, m: &JointState) -> bool {
        let ok = ipc_types::send(&self.publisher, *m);
        if let Some(n) = &self.notifier {
            let _ = n.notify();
        }
        ok
    }
    #[inline]
    fn try_recv(&mut self) -> Option<JointState> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Some(*s),
            _ => None,
        }
    }
    #[inline]
    fn idle(&mut self, timeout_ns: u64) {
        match &self.listener {
            Some(l) if timeout_ns > 0 => {
                let _ = l.timed_wait(|_| {}, Duration::from_nanos(timeout_ns));
            }
            _ => core::hint::spin_loop(),
        }
    }
    fn blocking(&self) -> bool {
        self.listener.is_some()
    }
}

// ---------------------------------------------------------------- sockets

/// A connected, non-blocking datagram socket (UDP on 127.0.0.1, or Unix).
pub enum SockLink {
    Udp(UdpSocket),
    Uds(UnixDatagram),
}

impl SockLink {
    fn recv_raw(&self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Self::Udp(s) => s.recv(buf),
            Self::Uds(s) => s.recv(buf),
        }
    }
}

impl Link for SockLink {
    #[inline]
    fn send(&mut self, m: &JointState) -> bool {
        let b = encode(m);
        let r = match self {
            Self::Udp(s) => s.send(&b),
            Self::Uds(s) => s.send(&b),
        };
        r.is_ok()
    }
    #[inline]
    fn try_recv(&mut self) -> Option<JointState> {
        let mut buf = [0u8; MSG_LEN + 16];
        loop {
            match self.recv_raw(&mut buf) {
                Ok(n) => return decode(&buf[..n]),
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => return None, // WouldBlock, or a refused send reported late
            }
        }
    }
    #[inline]
    fn idle(&mut self, _timeout_ns: u64) {
        core::hint::spin_loop();
    }
}

/// Hello datagram the echo child sends so the pinger learns its address.
const HELLO: &[u8] = b"bench-floor-hello";

/// Pinger side of UDP: bind an ephemeral port on 127.0.0.1 (returned for the
/// child's command line); `accept` waits for the child's hello.
pub struct UdpPinger(UdpSocket);

impl UdpPinger {
    pub fn bind() -> std::io::Result<(Self, String)> {
        let s = UdpSocket::bind("127.0.0.1:0")?;
        let addr = s.local_addr()?.to_string();
        Ok((Self(s), addr))
    }
    pub fn accept(self) -> std::io::Result<SockLink> {
        self.0.set_read_timeout(Some(Duration::from_secs(5)))?;
        let mut buf = [0u8; 64];
        loop {
            let (n, from) = self.0.recv_from(&mut buf)?;
            if &buf[..n] == HELLO {
                self.0.connect(from)?;
                self.0.set_nonblocking(true)?;
                return Ok(SockLink::Udp(self.0));
            }
        }
    }
}

pub fn udp_echo(peer: &str) -> std::io::Result<SockLink> {
    let s = UdpSocket::bind("127.0.0.1:0")?;
    s.connect(peer)?;
    s.send(HELLO)?;
    s.set_nonblocking(true)?;
    Ok(SockLink::Udp(s))
}

#[cfg(target_os = "linux")]
fn abstract_addr(name: &str) -> std::io::Result<std::os::unix::net::SocketAddr> {
    use std::os::linux::net::SocketAddrExt;
    std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes())
}

/// Pinger side of the Unix datagram link: abstract-namespace names (no files
/// to clean up), `<tag>-p` for us and `<tag>-c` for the child.
pub struct UdsPinger(UnixDatagram, String);

impl UdsPinger {
    pub fn bind(tag: &str) -> std::io::Result<Self> {
        let s = UnixDatagram::bind_addr(&abstract_addr(&format!("{tag}-p"))?)?;
        Ok(Self(s, tag.to_string()))
    }
    pub fn accept(self) -> std::io::Result<SockLink> {
        self.0.set_read_timeout(Some(Duration::from_secs(5)))?;
        let mut buf = [0u8; 64];
        loop {
            let n = self.0.recv(&mut buf)?;
            if &buf[..n] == HELLO {
                self.0
                    .connect_addr(&abstract_addr(&format!("{}-c", self.1))?)?;
                self.0.set_nonblocking(true)?;
                return Ok(SockLink::Uds(self.0));
            }
        }
    }
}

pub fn uds_echo(tag: &str) -> std::io::Result<SockLink> {
    let s = UnixDatagram::bind_addr(&abstract_addr(&format!("{tag}-c"))?)?;
    s.connect_addr(&abstract_addr(&format!("{tag}-p"))?)?;
    s.send(HELLO)?;
    s.set_nonblocking(true)?;
    Ok(SockLink::Uds(s))
}
