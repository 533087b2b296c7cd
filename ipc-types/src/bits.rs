//! Every message type must be valid for every bit pattern: a foreign peer (a
//! client built from another language's bindings, a fuzzer, a broken process)
//! can put any bytes into shared memory, and reading a `bool`, `char` or enum
//! with an invalid value is undefined behaviour in Rust — it crashed the daemon
//! (SIGSEGV on a request kind of 99).
//!
//! [`AnyBitPattern`] marks the field types for which every bit pattern is a
//! value. [`any_bit_pattern!`] implements it for a message after checking, at
//! compile time, that each field's type implements it and that the field list
//! is complete (the destructuring has no `..`, so a new field that is not
//! listed does not compile either). Adding a `bool`/enum/`char` field to a
//! message is therefore a compile error here.

use crate::events::*;
use crate::external::*;
use crate::messages::*;
use crate::state::*;

/// Types for which every bit pattern of `size_of::<Self>()` bytes is a valid
/// value (bytemuck's `AnyBitPattern`, without the dependency).
///
/// # Safety
/// Implement only for plain integers, floats, arrays of such, and `#[repr(C)]`
/// structs whose fields all implement it (use [`any_bit_pattern!`]).
pub unsafe trait AnyBitPattern: Copy + 'static {}

macro_rules! prim {
    ($($t:ty),*) => { $(
        // SAFETY: every bit pattern of an integer or float is a value.
        unsafe impl AnyBitPattern for $t {}
    )* };
}
prim!(u8, u16, u32, u64, u128, i8, i16, i32, i64, i128, f32, f64);
// SAFETY: an array of any-bit-pattern elements has no other bytes.
unsafe impl<T: AnyBitPattern, const N: usize> AnyBitPattern for [T; N] {}

/// Implements [`AnyBitPattern`] for a message struct, checking every field at
/// compile time, and [`crate::layout::Described`] from the same list. List
/// *every* field with its type (and add the type to [`crate::layout::all`]).
#[macro_export]
macro_rules! any_bit_pattern {
    ($t:ident { $($f:ident : $ft:ty),* $(,)? }) => {
        // SAFETY: #[repr(C)] (checked by the ZeroCopySend derive) and every field
        // is AnyBitPattern, which `check` below makes the compiler verify.
        unsafe impl $crate::bits::AnyBitPattern for $t {}
        const _: () = {
            fn is_any_bit_pattern<T: $crate::bits::AnyBitPattern>(_: &T) {}
            #[allow(dead_code)]
            fn check(x: &$t) {
                // Exhaustive: a field added to the struct but not listed here
                // does not compile.
                let $t { $($f),* } = x;
                $( let _: &$ft = $f; is_any_bit_pattern($f); )*
            }
        };
        // The same exhaustive list, as data: what a foreign client must
        // reproduce (`crate::layout`, `armctl layouts`).
        impl $crate::layout::Described for $t {
            fn layout() -> $crate::layout::TypeLayout {
                $crate::layout::describe::<$t>(
                    stringify!($t),
                    vec![$($crate::layout::FieldLayout {
                        name: stringify!($f),
                        offset: core::mem::offset_of!($t, $f),
                        size: core::mem::size_of::<$ft>(),
                        rust_type: stringify!($ft),
                    }),*],
                )
            }
        }
    };
}

any_bit_pattern!(LawName {
    bytes: [u8; LAW_NAME_LEN]
});
any_bit_pattern!(JointState {
    seq: u64,
    stamp_ns: u64,
    t: f64,
    q: [f64; 2],
    qd: [f64; 2],
    qdd: [f64; 2],
    flags: u32,
    epoch: u32,
});
any_bit_pattern!(Setpoint {
    seq: u64,
    t: f64,
    q_d: [f64; 2],
    qd_d: [f64; 2],
    qdd_d: [f64; 2],
    flags: u32,
    _pad: u32,
});
any_bit_pattern!(TorqueCommand {
    seq: u64,
    state_seq: u64,
    stamp_ns: u64,
    tau: [f64; 2],
    controller: LawName,
    flags: u32,
    _pad: u32,
});
any_bit_pattern!(ControlRequest {
    kind: u32,
    flags: u32,
    blend_ticks: u32,
    law: LawName,
    text_len: u32,
    text: [u8; REQUEST_TEXT],
});
any_bit_pattern!(ControlReply {
    ok: u32,
    text_len: u32,
    tick: u64,
    text: [u8; REPLY_TEXT],
});
any_bit_pattern!(PlantRequest {
    kind: u32,
    flags: u32,
    text_len: u32,
    text: [u8; PLANT_REQUEST_TEXT],
});
any_bit_pattern!(PlantReply {
    ok: u32,
    text_len: u32,
    tick: u64,
    text: [u8; PLANT_REPLY_TEXT],
});
any_bit_pattern!(LearnedState {
    law: LawName,
    tick: u64,
    n: u32,
    params_len: u32,
    params: [u8; STATE_PARAMS_TEXT],
    state: [f64; STATE_NUMBERS],
});
any_bit_pattern!(StateRequest {
    kind: u32,
    flags: u32,
    blend_ticks: u32,
    _pad: u32,
    state: LearnedState,
});
any_bit_pattern!(StateReply {
    ok: u32,
    text_len: u32,
    tick: u64,
    text: [u8; STATE_REPLY_TEXT],
    state: LearnedState,
});
any_bit_pattern!(DistNs {
    count: u64,
    p50: u64,
    p99: u64,
    p999: u64,
    max: u64,
});
// LoopTelemetry and LoopStats: whoever adds a field there adds it here too
// (the compiler says so).
any_bit_pattern!(LoopTelemetry {
    tick: u64,
    wake_ns: u64,
    state_seq: u64,
    t: f64,
    wake_lateness_ns: i64,
    period_ns: i64,
    compute_ns: u64,
    state_age_ns: u64,
    e: [f64; 2],
    tau: [f64; 2],
    controller: LawName,
    safe_state: u32,
    flags: u32,
    deadline_misses: u64,
    missing_setpoints: u64,
    work_ns: u64,
    torque_step: [f64; 2],
});
any_bit_pattern!(LoopStats {
    tick: u64,
    t: f64,
    controller: LawName,
    e: [f64; 2],
    max_abs_e: [f64; 2],
    wake_lateness: DistNs,
    period: DistNs,
    compute: DistNs,
    state_age: DistNs,
    work: DistNs,
    deadline_misses: u64,
    swaps: u64,
    state_gaps: GapCounts,
    setpoint_gaps: GapCounts,
    dropped_records: u64,
    rejected_messages: u64,
    publish_failures: u64,
    safe_state: u32,
    _pad: u32,
});
any_bit_pattern!(ControlEvent {
    seq: u64,
    epoch: u64,
    tick: u64,
    stamp_ns: u64,
    source: u32,
    kind: u32,
    law: LawName,
    other: LawName,
    key: [u8; EVENT_KEY_LEN],
    old: f64,
    new: f64,
    values: [f64; 2],
    detail_len: u32,
    _pad: u32,
    detail: [u8; EVENT_DETAIL_LEN],
});
any_bit_pattern!(GapCounts {
    bridged: u64,
    over_grace: u64,
    max_ns: u64,
    latched: u64,
});

/// A value of `T` made from arbitrary bytes: sound because `T: AnyBitPattern`.
/// This is what a subscriber sees when a peer writes those bytes.
pub fn from_bytes<T: AnyBitPattern>(bytes: &[u8]) -> T {
    assert_eq!(bytes.len(), core::mem::size_of::<T>(), "byte count");
    let mut v = core::mem::MaybeUninit::<T>::uninit();
    // SAFETY: the sizes match (asserted), and every bit pattern is a T.
    unsafe {
        core::ptr::copy_nonoverlapping(bytes.as_ptr(), v.as_mut_ptr().cast::<u8>(), bytes.len());
        v.assume_init()
    }
}

any_bit_pattern!(ExternalInput {
    tick: u64,
    seq: u64,
    flags: u32,
    params_len: u32,
    t: f64,
    dt: f64,
    q: [f64; 2],
    qd: [f64; 2],
    qdd: [f64; 2],
    q_d: [f64; 2],
    qd_d: [f64; 2],
    qdd_d: [f64; 2],
    kp: [f64; 2],
    kv: [f64; 2],
    nominal: [f64; NOMINAL_NUMBERS],
    params: [u8; EXTERNAL_PARAMS_TEXT],
});
any_bit_pattern!(ExternalOutput {
    tick: u64,
    tau: [f64; 2],
    status: u32,
    _pad: u32,
});

#[cfg(test)]
mod tests {
    use super::*;

    /// xorshift64*: a seeded generator, so a failure is reproducible.
    fn bytes(seed: u64, n: usize) -> Vec<u8> {
        let mut x = seed | 1;
        (0..n)
            .map(|_| {
                x ^= x >> 12;
                x ^= x << 25;
                x ^= x >> 27;
                (x.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 56) as u8
            })
            .collect()
    }

    /// Builds `T` from random bytes and reads every field (through Debug, which
    /// formats each one), then runs its decoders: none may panic (the test
    /// is that this returns).
    fn roundtrip<T: AnyBitPattern + core::fmt::Debug>(decode: impl Fn(&T)) {
        for seed in 0..200u64 {
            let b = bytes(seed.wrapping_mul(0x9e37_79b9), core::mem::size_of::<T>());
            let v: T = from_bytes(&b);
            std::hint::black_box(format!("{v:?}"));
            decode(&v);
        }
    }

    #[test]
    fn every_message_type_can_be_built_from_random_bytes_and_read() {
        roundtrip::<JointState>(|_| {});
        roundtrip::<Setpoint>(|_| {});
        roundtrip::<TorqueCommand>(|c| {
            let _ = c.controller.parse();
        });
        roundtrip::<LoopTelemetry>(|t| {
            let _ = t.controller.as_str();
        });
        roundtrip::<LoopStats>(|_| {});
        roundtrip::<ControlEvent>(|e| {
            let _ = (e.kind_name(), e.key_str(), e.detail_str(), e.law.parse());
        });
        roundtrip::<ControlRequest>(|r| {
            let _ = (r.kind(), r.text(), r.law.parse());
        });
        roundtrip::<ControlReply>(|r| {
            let _ = r.text();
        });
        roundtrip::<StateRequest>(|r| {
            let _ = (r.kind(), r.state.parts());
        });
        roundtrip::<StateReply>(|r| {
            let _ = (r.text(), r.state.parts());
        });
    }

    #[test]
    fn an_unknown_request_kind_is_an_error_naming_the_value() {
        let mut r = ControlRequest::new(RequestKind::Status, "", "");
        r.kind = 99;
        let e = r.kind().unwrap_err();
        assert_eq!(e, RequestError::UnknownKind(99));
        assert!(e.to_string().contains("99"), "{e}");
        for k in RequestKind::ALL {
            assert_eq!(RequestKind::try_from(k as u32), Ok(k));
        }
    }

    #[test]
    fn text_is_validated_never_dropped() {
        let mut r = ControlRequest::new(RequestKind::Swap, "nn-feedforward", "eta=0.1");
        assert_eq!(r.text(), Ok("eta=0.1"));
        r.text[0] = 0xff;
        assert_eq!(r.text(), Err(TextError::InvalidUtf8 { at: 0 }));
        r.text_len = 1_000_000_000;
        assert!(matches!(r.text(), Err(TextError::TooLong { .. })));
        r.text_len = u32::MAX;
        assert!(matches!(r.text(), Err(TextError::TooLong { .. })));
        r.text_len = REQUEST_TEXT as u32;
        r.text = [b'a'; REQUEST_TEXT];
        assert_eq!(r.text().map(str::len), Ok(REQUEST_TEXT));
    }

    #[test]
    fn a_law_name_must_be_ascii_with_nul_padding() {
        assert_eq!(LawName::new("pd").parse(), Ok("pd"));
        let full = LawName {
            bytes: [b'x'; LAW_NAME_LEN],
        };
        assert_eq!(full.parse().map(str::len), Ok(LAW_NAME_LEN));
        let mut n = LawName::new("pd");
        n.bytes[1] = 0xc3;
        assert_eq!(
            n.parse(),
            Err(TextError::LawNameNotAscii { at: 1, byte: 0xc3 })
        );
        let mut n = LawName::new("pd");
        n.bytes[5] = b'x';
        assert_eq!(
            n.parse(),
            Err(TextError::LawNameBadPadding { at: 5, byte: b'x' })
        );
        assert_eq!(n.as_str(), "<invalid>");
    }

    #[test]
    fn reply_text_is_cut_at_a_char_boundary() {
        let long = "é".repeat(REPLY_TEXT);
        let r = ControlReply::new(true, 0, &long);
        assert!(r.text().is_ok());
    }
}
