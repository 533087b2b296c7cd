//! Messages and services shared by the plant, the trajectory generator, the
//! controller daemon and `armctl`.
//!
//! Every message is `#[repr(C)]` and [`ZeroCopySend`], with a stable
//! versioned `#[type_name]` (see [`LAYOUT_VERSION`]): iceoryx2 compares name, size and
//! alignment when a service is opened, so a peer built from another layout is
//! refused ([`IpcError::IncompatibleLayout`]) instead of reading garbage.
//!
//! Every service is built by one function here, so that whichever process
//! creates it first fixes the same settings (iceoryx2 lets the creator decide).

pub mod api;
pub mod bits;
pub mod events;
pub mod external;
pub mod layout;
pub mod messages;
pub mod root;
pub mod services;
pub mod state;

pub use bits::AnyBitPattern;
pub use events::*;
pub use external::*;
pub use messages::*;
pub use root::{domain, ensure_root, iox_prefix, iox_root, RootError, DOMAIN_ENV};
pub use services::*;
pub use state::*;

/// Bump when any message layout (or the meaning of its bytes) changes; each
/// type name carries its own `.vN`, bumped with it (v2: the control request's
/// kind became a plain u32, `arm::ControlRequest.v2`/`arm::ControlReply.v2`;
/// v3: save-state and load-state left the control request for the state
/// service, `arm::ControlRequest.v3`, `arm::StateRequest.v1`).
pub const LAYOUT_VERSION: u32 = 3;
