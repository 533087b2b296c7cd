//! What a test leaves behind in iceoryx2, seen the way a user meets it.
//!
//! iceoryx2 0.10 removes every dead node of a domain (a root path and a
//! prefix) whenever any node of that domain is created or dropped or a
//! service is opened. A check for leftovers made after anything of the sort
//! passes whatever the code under test left. So:
//!
//! - each test binary runs in a domain of its own (`ARM_IOX_DOMAIN`,
//!   `ipc_types::root`), inherited by every process it starts: no other
//!   test binary, helper or running system cleans its leftovers;
//! - a test that checks leftovers holds the binary's domain alone
//!   ([`exclusive`]): the binary's other tests wait, so nothing but the test
//!   itself touches the domain; every other test holds it shared
//!   ([`enter`], called by support's entry points);
//! - the check lists the files themselves ([`Leftovers::now`]): the root's
//!   `nodes/` and `services/` and the prefix's files in `/dev/shm`; it makes
//!   no node and opens no service, so it cleans nothing.

use std::cell::{Cell, RefCell};
use std::path::Path;
use std::sync::{Once, RwLock, RwLockReadGuard, RwLockWriteGuard};

/// Domain names of test binaries: this, then the binary's pid.
const DOMAIN_TAG: &str = "systest";

static INIT: Once = Once::new();
static DOMAIN: RwLock<()> = RwLock::new(());

thread_local! {
    static SHARED: RefCell<Option<RwLockReadGuard<'static, ()>>> = const { RefCell::new(None) };
    static EXCLUSIVE: Cell<bool> = const { Cell::new(false) };
}

/// Gives this test binary its own iceoryx2 domain (once, before anything of
/// iceoryx2 runs in it), unless `ARM_IOX_DOMAIN` is set already (then all
/// binaries of that run share it, one after the other), and removes the
/// domains of earlier test binaries that are no longer running.
pub fn init() {
    INIT.call_once(|| {
        if std::env::var_os(ipc_types::DOMAIN_ENV).is_none() {
            // Set once, first thing, before this process starts a child or
            // touches iceoryx2; std's own environment lock serialises it
            // against other threads' reads.
            std::env::set_var(
                ipc_types::DOMAIN_ENV,
                format!("{DOMAIN_TAG}{}", std::process::id()),
            );
        }
        remove_stale_domains();
    });
}

/// Joins the binary's domain shared (until the test's thread ends): waits
/// while a test holds it [`exclusive`]. Support's entry points call it.
pub fn enter() {
    init();
    if EXCLUSIVE.with(Cell::get) {
        return;
    }
    SHARED.with(|s| {
        let mut s = s.borrow_mut();
        if s.is_none() {
            *s = Some(DOMAIN.read().unwrap_or_else(|e| e.into_inner()));
        }
    });
}

/// The binary's domain, held alone by one test: nothing else of this test
/// binary starts, stops or opens anything in iceoryx2 meanwhile.
pub struct Exclusive {
    _guard: RwLockWriteGuard<'static, ()>,
}

/// Takes the domain alone for the rest of the test (until the value is
/// dropped). Call it first in the test, before anything else of support.
pub fn exclusive() -> Exclusive {
    init();
    assert!(
        SHARED.with(|s| s.borrow().is_none()),
        "exclusive() must come first in the test: this thread already joined the domain shared"
    );
    let guard = DOMAIN.write().unwrap_or_else(|e| e.into_inner());
    EXCLUSIVE.with(|e| e.set(true));
    Exclusive { _guard: guard }
}

impl Drop for Exclusive {
    fn drop(&mut self) {
        EXCLUSIVE.with(|e| e.set(false));
    }
}

impl Exclusive {
    /// Everything iceoryx2 has in the domain now.
    pub fn leftovers(&self) -> Leftovers {
        Leftovers::now()
    }

    /// Asserts that the domain holds nothing: no node (alive or dead), no
    /// service, no shared memory. `when` says at which point of the test.
    pub fn assert_nothing_left(&self, when: &str) {
        let l = Leftovers::now();
        assert!(l.is_empty(), "{when}: left in iceoryx2's domain:\n{l}");
    }

    /// Asserts that nothing of the processes `pids` is left: no node of
    /// theirs in the root (their details, monitor and tag files). Other
    /// processes of the test may still run.
    pub fn assert_no_node_of(&self, pids: &[u32], when: &str) {
        let l = Leftovers::now();
        let theirs: Vec<&NodeFiles> = l.nodes.iter().filter(|n| pids.contains(&n.pid)).collect();
        assert!(
            theirs.is_empty(),
            "{when}: nodes of pids {pids:?} left:\n{theirs:#?}\nall:\n{l}"
        );
    }

    /// Asserts that a node of `pid` is in the root: what a test provokes (a
    /// SIGKILL) is there before a cleanup is asked to remove it.
    pub fn assert_node_of(&self, pid: u32, when: &str) -> NodeFiles {
        let l = Leftovers::now();
        l.nodes
            .iter()
            .find(|n| n.pid == pid)
            .cloned()
            .unwrap_or_else(|| panic!("{when}: no node of pid {pid} in the root:\n{l}"))
    }
}

/// One node's files in the root: its directory (`nodes/<id>/`, with
/// `<prefix>node.details`, service and port tags) and its monitor files
/// (`nodes/<prefix><id>.node_monitor*`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeFiles {
    pub id: String,
    /// From `<prefix>node.details` (0 if it is missing or unreadable: a node
    /// half made).
    pub pid: u32,
    pub executable: String,
    pub files: Vec<String>,
}

/// What iceoryx2 has in the domain: nodes and service descriptions under the
/// root, shared memory under the prefix in `/dev/shm` (the prefix's
/// `*.global_mgmt` segment, which iceoryx2 keeps for as long as the domain
/// exists, aside).
#[derive(Debug, Clone, Default)]
pub struct Leftovers {
    pub nodes: Vec<NodeFiles>,
    pub services: Vec<String>,
    pub shm: Vec<String>,
}

impl Leftovers {
    pub fn now() -> Self {
        init();
        let root = ipc_types::iox_root();
        let root = Path::new(&root);
        let mut nodes: Vec<NodeFiles> = Vec::new();
        for e in entries(&root.join("nodes")) {
            let name = e.file_name().to_string_lossy().into_owned();
            if e.path().is_dir() {
                let files: Vec<String> = entries(&e.path())
                    .iter()
                    .map(|f| format!("{name}/{}", f.file_name().to_string_lossy()))
                    .collect();
                // `<prefix>node.details`: iceoryx2 prefixes every file name
                let details = entries(&e.path())
                    .iter()
                    .find(|f| f.file_name().to_string_lossy().ends_with("node.details"))
                    .and_then(|f| std::fs::read_to_string(f.path()).ok())
                    .unwrap_or_default();
                node_entry(&mut nodes, &name).pid = field(&details, "process")
                    .and_then(|p| p.parse().ok())
                    .unwrap_or(0);
                node_entry(&mut nodes, &name).executable =
                    field(&details, "executable").unwrap_or_default();
                node_entry(&mut nodes, &name).files.extend(files);
            } else {
                // <prefix><id>.node_monitor, ..._owner_lock, ..._context
                let id = name
                    .strip_prefix(&ipc_types::iox_prefix())
                    .and_then(|r| r.split('.').next())
                    .unwrap_or(&name)
                    .to_string();
                node_entry(&mut nodes, &id).files.push(name);
            }
        }
        let services = entries(&root.join("services"))
            .iter()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        let prefix = ipc_types::iox_prefix();
        let shm = entries(Path::new("/dev/shm"))
            .iter()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&prefix) && !n.ends_with(".global_mgmt"))
            .collect();
        Self {
            nodes,
            services,
            shm,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty() && self.services.is_empty() && self.shm.is_empty()
    }
}

impl std::fmt::Display for Leftovers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "root {}", ipc_types::iox_root())?;
        for n in &self.nodes {
            writeln!(
                f,
                "  node {} (pid {}, {}): {:?}",
                n.id, n.pid, n.executable, n.files
            )?;
        }
        for s in &self.services {
            writeln!(f, "  service {s}")?;
        }
        for s in &self.shm {
            writeln!(f, "  /dev/shm/{s}")?;
        }
        Ok(())
    }
}

fn node_entry<'a>(nodes: &'a mut Vec<NodeFiles>, id: &str) -> &'a mut NodeFiles {
    if let Some(i) = nodes.iter().position(|n| n.id == id) {
        return &mut nodes[i];
    }
    nodes.push(NodeFiles {
        id: id.to_string(),
        pid: 0,
        executable: String::new(),
        files: Vec::new(),
    });
    nodes.last_mut().unwrap()
}

/// `key = value` (TOML, as iceoryx2 writes a node's details), unquoted.
fn field(text: &str, key: &str) -> Option<String> {
    text.lines().find_map(|l| {
        let (k, v) = l.split_once('=')?;
        (k.trim() == key).then(|| v.trim().trim_matches('"').to_string())
    })
}

fn entries(dir: &Path) -> Vec<std::fs::DirEntry> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .map(|r| r.flatten().collect())
        .unwrap_or_default();
    v.sort_by_key(|e| e.file_name());
    v
}

/// Domains of test binaries that have exited (a failed run keeps its
/// leftovers until here): their root and their files in /dev/shm.
fn remove_stale_domains() {
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    let root_tag = format!("iceoryx2-{uid}-{DOMAIN_TAG}");
    let shm_tag = format!("iox2_{uid}_{DOMAIN_TAG}");
    let pid_after = |rest: &str| -> Option<u32> {
        rest.split(|c: char| !c.is_ascii_digit())
            .next()?
            .parse()
            .ok()
    };
    for e in entries(Path::new("/dev/shm")) {
        let name = e.file_name().to_string_lossy().into_owned();
        let pid = name
            .strip_prefix(&root_tag)
            .or_else(|| name.strip_prefix(&shm_tag))
            .and_then(pid_after);
        let Some(pid) = pid else { continue };
        if pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        let _ = if e.path().is_dir() {
            std::fs::remove_dir_all(e.path())
        } else {
            std::fs::remove_file(e.path())
        };
    }
}
