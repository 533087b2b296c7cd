//! The learned-state service (`armctl save-state` / `load-state`).
//!
//! A law's learned state (θ̂, Γ, network weights) travels in the messages,
//! never as a file name: `armctl` reads and writes the file on its own side
//! with its user's permissions, and the daemon opens no path that a peer
//! names (docs/remote.md, "What a peer can make the daemon do"). One message
//! holds a whole state ([`STATE_NUMBERS`] numbers, the most any law has), so
//! nothing is chunked and nothing is kept between requests.

use iceoryx2::prelude::*;

use crate::messages::{checked_text, LawName, TextError};

/// Most numbers in one learned state: every law's state fits
/// (`vocab::MAX_STATE`, which the core preallocates too).
pub const STATE_NUMBERS: usize = vocab::MAX_STATE;
/// Bytes of the law's parameters (TOML) that go with a state.
pub const STATE_PARAMS_TEXT: usize = 4096;
/// Bytes of text in a state reply (the outcome, for a person).
pub const STATE_REPLY_TEXT: usize = 1024;

/// One law's learned state with the parameters it was learned under.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::LearnedState.v1")]
pub struct LearnedState {
    pub law: LawName,
    /// The tick it was saved at (informational).
    pub tick: u64,
    /// Numbers used in `state`.
    pub n: u32,
    pub params_len: u32,
    /// The law's parameters as a TOML table.
    pub params: [u8; STATE_PARAMS_TEXT],
    pub state: [f64; STATE_NUMBERS],
}

/// Why a [`LearnedState`] that a peer sent is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LearnedStateError {
    #[error("law name: {0}")]
    LawName(TextError),
    #[error("n = {n} numbers is beyond the {max}-number state field")]
    TooMany { n: u32, max: usize },
    #[error("parameters: {0}")]
    Params(TextError),
    #[error("number {at} of the state is not finite")]
    NotFinite { at: usize },
}

impl LearnedStateError {
    /// A short stable name per cause, for counting rejections.
    pub fn cause(&self) -> &'static str {
        match self {
            Self::LawName(_) => "bad_law_name",
            Self::TooMany { .. } => "state_too_long",
            Self::Params(TextError::TooLong { .. }) => "text_too_long",
            Self::Params(_) => "text_not_utf8",
            Self::NotFinite { .. } => "non_finite",
        }
    }
}

/// Why a state cannot be put into a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LearnedStateTooBig {
    #[error("the state has {n} numbers; a message holds at most {max}")]
    Numbers { n: usize, max: usize },
    #[error("the parameters are {len} bytes of TOML; a message holds at most {max}")]
    Params { len: usize, max: usize },
    #[error("law name {0:?} is longer than a message's law name field")]
    LawName(String),
}

impl LearnedState {
    /// An empty state (no law, no numbers).
    pub fn empty() -> Self {
        Self {
            law: LawName::default(),
            tick: 0,
            n: 0,
            params_len: 0,
            params: [0; STATE_PARAMS_TEXT],
            state: [0.0; STATE_NUMBERS],
        }
    }

    /// Fills it from its parts; nothing is cut (a cut state is another state).
    pub fn fill(
        &mut self,
        law: &str,
        tick: u64,
        params_toml: &str,
        state: &[f64],
    ) -> Result<(), LearnedStateTooBig> {
        if law.len() >= crate::LAW_NAME_LEN {
            return Err(LearnedStateTooBig::LawName(law.to_string()));
        }
        if state.len() > STATE_NUMBERS {
            return Err(LearnedStateTooBig::Numbers {
                n: state.len(),
                max: STATE_NUMBERS,
            });
        }
        if params_toml.len() > STATE_PARAMS_TEXT {
            return Err(LearnedStateTooBig::Params {
                len: params_toml.len(),
                max: STATE_PARAMS_TEXT,
            });
        }
        self.law = LawName::new(law);
        self.tick = tick;
        self.n = state.len() as u32;
        self.state[..state.len()].copy_from_slice(state);
        self.state[state.len()..].fill(0.0);
        self.params_len = params_toml.len() as u32;
        self.params[..params_toml.len()].copy_from_slice(params_toml.as_bytes());
        self.params[params_toml.len()..].fill(0);
        Ok(())
    }

    /// Its parts, each checked: (law, parameters TOML, numbers).
    pub fn parts(&self) -> Result<(&str, &str, &[f64]), LearnedStateError> {
        let law = self.law.parse().map_err(LearnedStateError::LawName)?;
        let n = self.n as usize;
        if n > STATE_NUMBERS {
            return Err(LearnedStateError::TooMany {
                n: self.n,
                max: STATE_NUMBERS,
            });
        }
        let params =
            checked_text(&self.params, self.params_len).map_err(LearnedStateError::Params)?;
        let state = &self.state[..n];
        if let Some(at) = state.iter().position(|x| !x.is_finite()) {
            return Err(LearnedStateError::NotFinite { at });
        }
        Ok((law, params, state))
    }
}

/// What a state request asks (the plain `u32` [`StateRequest::kind`] on the bus).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum StateRequestKind {
    /// Send back the running law's learned state.
    Save = 0,
    /// Swap to the law and learned state in the request.
    Load = 1,
}

impl StateRequestKind {
    pub const ALL: [StateRequestKind; 2] = [Self::Save, Self::Load];
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Save => "save-state",
            Self::Load => "load-state",
        }
    }
}

/// A request on the state service: only plain integers, floats and bytes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::StateRequest.v1")]
pub struct StateRequest {
    /// A [`StateRequestKind`] discriminant (any other value is refused by name).
    pub kind: u32,
    /// No flag is defined yet: any bit is refused.
    pub flags: u32,
    /// Torque blending window of a load's swap, ticks (0: the daemon's default).
    pub blend_ticks: u32,
    pub _pad: u32,
    /// The state to load (unused by a save).
    pub state: LearnedState,
}

impl StateRequest {
    pub fn save() -> Self {
        Self {
            kind: StateRequestKind::Save as u32,
            flags: 0,
            blend_ticks: 0,
            _pad: 0,
            state: LearnedState::empty(),
        }
    }

    pub fn load(state: LearnedState, blend_ticks: u32) -> Self {
        Self {
            kind: StateRequestKind::Load as u32,
            flags: 0,
            blend_ticks,
            _pad: 0,
            state,
        }
    }

    pub fn kind(&self) -> Result<StateRequestKind, u32> {
        StateRequestKind::ALL
            .into_iter()
            .find(|k| *k as u32 == self.kind)
            .ok_or(self.kind)
    }
}

/// The daemon's answer on the state service.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::StateReply.v1")]
pub struct StateReply {
    /// 1 accepted, 0 rejected.
    pub ok: u32,
    pub text_len: u32,
    /// The tick at which it took effect (the save's snapshot, the load's swap).
    pub tick: u64,
    pub text: [u8; STATE_REPLY_TEXT],
    /// A save's state (empty otherwise).
    pub state: LearnedState,
}

impl StateReply {
    pub fn new(ok: bool, tick: u64, text: &str) -> Self {
        let mut r = Self {
            ok: ok as u32,
            text_len: 0,
            tick,
            text: [0; STATE_REPLY_TEXT],
            state: LearnedState::empty(),
        };
        let mut n = text.len().min(STATE_REPLY_TEXT);
        while !text.is_char_boundary(n) {
            n -= 1;
        }
        r.text[..n].copy_from_slice(&text.as_bytes()[..n]);
        r.text_len = n as u32;
        r
    }

    pub fn text(&self) -> Result<&str, TextError> {
        checked_text(&self.text, self.text_len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_round_trips_and_nothing_is_cut() {
        let mut s = LearnedState::empty();
        s.fill(
            "adaptive-indirect",
            7,
            "omega_f = 20.0\n",
            &[1.0, -2.5, 3.0],
        )
        .unwrap();
        let (law, params, state) = s.parts().unwrap();
        assert_eq!(
            (law, params, state),
            (
                "adaptive-indirect",
                "omega_f = 20.0\n",
                &[1.0, -2.5, 3.0][..]
            )
        );
        let too_many = vec![0.0; STATE_NUMBERS + 1];
        assert!(matches!(
            s.fill("pd", 0, "", &too_many),
            Err(LearnedStateTooBig::Numbers { .. })
        ));
        let long = "x".repeat(STATE_PARAMS_TEXT + 1);
        assert!(matches!(
            s.fill("pd", 0, &long, &[]),
            Err(LearnedStateTooBig::Params { .. })
        ));
    }

    #[test]
    fn a_peer_s_state_is_checked_field_by_field() {
        let mut s = LearnedState::empty();
        s.fill("pd", 0, "", &[1.0, 2.0]).unwrap();
        let mut bad = s;
        bad.n = STATE_NUMBERS as u32 + 1;
        assert_eq!(bad.parts().unwrap_err().cause(), "state_too_long");
        let mut bad = s;
        bad.state[1] = f64::NAN;
        assert_eq!(
            bad.parts().unwrap_err(),
            LearnedStateError::NotFinite { at: 1 }
        );
        let mut bad = s;
        bad.params_len = 2;
        bad.params[..2].copy_from_slice(&[0xff, 0xfe]);
        assert_eq!(bad.parts().unwrap_err().cause(), "text_not_utf8");
        let mut bad = s;
        bad.law.bytes[0] = b'\n';
        assert_eq!(bad.parts().unwrap_err().cause(), "bad_law_name");
        // a NaN beyond n is not part of the state
        let mut fine = s;
        fine.state[5] = f64::NAN;
        assert!(fine.parts().is_ok());
    }

    #[test]
    fn an_unknown_kind_is_named_by_its_number() {
        let mut r = StateRequest::save();
        assert_eq!(r.kind(), Ok(StateRequestKind::Save));
        r.kind = 9;
        assert_eq!(r.kind(), Err(9));
    }
}
