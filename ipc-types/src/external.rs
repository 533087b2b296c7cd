//! The external law's two topics: the daemon hands a law process the input
//! of each tick ([`ExternalInput`]) and takes its torque back
//! ([`ExternalOutput`]) within the law's budget (docs/python.md).
//!
//! The law process only answers: it never talks to the plant, and the torque
//! it sends passes the daemon's limiter like any law's. A process that is
//! late, silent or gone costs the tick its answer, and the core's fallback
//! rule decides (controller-daemon `external`).

use iceoryx2::prelude::*;

use crate::messages::{checked_text, TextError};

/// Bytes of the law's parameters (TOML, `key = value` lines) in an input.
pub const EXTERNAL_PARAMS_TEXT: usize = 1024;

/// Numbers of the nominal model in an input: the paper arm's parameters in
/// `arm_model::ArmParams` order (m1, m20, mp, l1, l2, g, jm1, jm2, n1, n2,
/// v1, v2, c1, c2).
pub const NOMINAL_NUMBERS: usize = 14;

/// Input flag: (re)configure and activate the law from this input before
/// its update (the first tick after a swap, or after a `set`).
pub const EXTERNAL_ACTIVATE: u32 = 1;
/// Input flag: configure the law with these parameters and model, and do
/// not answer: sent once when the daemon builds `external`, off the control
/// thread, so that the swap's tick only activates (its tick is `u64::MAX`).
pub const EXTERNAL_CONFIGURE: u32 = 2;
/// Every input flag the law process may see.
pub const EXTERNAL_FLAGS: u32 = EXTERNAL_ACTIVATE | EXTERNAL_CONFIGURE;

/// Output status: the law answered with `tau`.
pub const EXTERNAL_OK: u32 = 0;
/// Output status: the law raised an error; `tau` is not used.
pub const EXTERNAL_LAW_ERROR: u32 = 1;

/// One tick's input to the external law: the measurement and setpoint a
/// Rust law gets (`control_laws::ControlInput`), the shared gains and the
/// nominal model (never the true one: truth stays with the plant).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::ExternalInput.v1")]
pub struct ExternalInput {
    /// The controller tick; the answer must carry it.
    pub tick: u64,
    /// The measurement's number (the plant's tick that produced it).
    pub seq: u64,
    /// [`EXTERNAL_ACTIVATE`] or 0.
    pub flags: u32,
    /// Bytes used in `params`.
    pub params_len: u32,
    /// Time of the tick and the period, s.
    pub t: f64,
    pub dt: f64,
    pub q: [f64; 2],
    pub qd: [f64; 2],
    pub qdd: [f64; 2],
    pub q_d: [f64; 2],
    pub qd_d: [f64; 2],
    pub qdd_d: [f64; 2],
    /// The scenario's shared gains (`[gains]`).
    pub kp: [f64; 2],
    pub kv: [f64; 2],
    /// The nominal model ([`NOMINAL_NUMBERS`]).
    pub nominal: [f64; NOMINAL_NUMBERS],
    /// The law's parameters as TOML (those of `armctl swap external --set`,
    /// without the daemon's own `budget_us`).
    pub params: [u8; EXTERNAL_PARAMS_TEXT],
}

impl Default for ExternalInput {
    fn default() -> Self {
        Self {
            tick: 0,
            seq: 0,
            flags: 0,
            params_len: 0,
            t: 0.0,
            dt: 0.0,
            q: [0.0; 2],
            qd: [0.0; 2],
            qdd: [0.0; 2],
            q_d: [0.0; 2],
            qd_d: [0.0; 2],
            qdd_d: [0.0; 2],
            kp: [0.0; 2],
            kv: [0.0; 2],
            nominal: [0.0; NOMINAL_NUMBERS],
            params: [0; EXTERNAL_PARAMS_TEXT],
        }
    }
}

impl ExternalInput {
    /// The parameters' text, or why its bytes are refused.
    pub fn params(&self) -> Result<&str, TextError> {
        checked_text(&self.params, self.params_len)
    }
}

/// The law process's answer to one [`ExternalInput`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::ExternalOutput.v1")]
pub struct ExternalOutput {
    /// The tick of the input answered; any other tick is discarded.
    pub tick: u64,
    pub tau: [f64; 2],
    /// [`EXTERNAL_OK`] or [`EXTERNAL_LAW_ERROR`] (any other value: an error).
    pub status: u32,
    pub _pad: u32,
}
