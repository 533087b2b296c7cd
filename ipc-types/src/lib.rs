//! Messages and services shared by the plant, the trajectory generator, the
//! controller daemon and `armctl`.
//!
//! Every message is `#[repr(C)]` and [`ZeroCopySend`], with a stable
//! `#[type_name]` that carries [`LAYOUT_VERSION`]: iceoryx2 compares name, size and
//! alignment when a service is opened, so a peer built from another layout is
//! refused ([`IpcError::IncompatibleLayout`]) instead of reading garbage.
//!
//! Every service is built by one function here, so that whichever process
//! creates it first fixes the same settings (iceoryx2 lets the creator decide).

pub mod bits;
pub mod messages;
pub mod services;

pub use bits::AnyBitPattern;
pub use messages::*;
pub use services::*;

/// Bump when any message layout changes; it is part of every type name.
pub const LAYOUT_VERSION: u32 = 1;
