//! The memory layout of every bus message, as data: what a client written in
//! another language must reproduce byte for byte (`armctl layouts`,
//! docs/python.md).
//!
//! iceoryx2 only compares a payload's type name, size and alignment when a
//! service is opened, so a foreign declaration with the right name and size
//! but two fields swapped would be accepted and read garbage. This table
//! gives each field's offset and size too, so a foreign test can compare its
//! declarations with the Rust ones field by field (python/tests/test_layout.py).
//!
//! It is built by [`crate::any_bit_pattern!`], whose field lists are
//! exhaustive (a compile error when a field is missing), so it cannot lag
//! behind a struct; [`all`] lists every type that macro covers (a unit test
//! holds it to the macro's invocations in `bits.rs`).

use iceoryx2::prelude::ZeroCopySend;

use crate::events::*;
use crate::external::*;
use crate::messages::*;
use crate::state::*;

/// One field of a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldLayout {
    pub name: &'static str,
    /// Bytes from the start of the message (`core::mem::offset_of!`).
    pub offset: usize,
    pub size: usize,
    /// The field's type as written in the struct (`[u8; LAW_NAME_LEN]`).
    pub rust_type: &'static str,
}

/// One message type: what iceoryx2 compares, and every field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TypeLayout {
    /// The Rust struct's name (`ControlRequest`).
    pub rust_name: &'static str,
    /// The name iceoryx2 matches payloads by (`#[type_name("arm::ControlRequest.v3")]`).
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    /// In memory order (by offset).
    pub fields: Vec<FieldLayout>,
}

/// Implemented by [`crate::any_bit_pattern!`] for each message it covers.
pub trait Described {
    fn layout() -> TypeLayout;
}

/// The layout of `T` from its fields (used by [`crate::any_bit_pattern!`]).
pub fn describe<T: ZeroCopySend>(
    rust_name: &'static str,
    mut fields: Vec<FieldLayout>,
) -> TypeLayout {
    fields.sort_by_key(|f| f.offset);
    TypeLayout {
        rust_name,
        // SAFETY: only reads the name. Its contract (every declaration of
        // the type, in any language, has the same layout) is what this table
        // lets a foreign client check.
        type_name: unsafe { <T as ZeroCopySend>::type_name() },
        size: core::mem::size_of::<T>(),
        align: core::mem::align_of::<T>(),
        fields,
    }
}

/// Every message type [`crate::any_bit_pattern!`] covers, nested ones
/// (`LawName`, `DistNs`, `GapCounts`, `LearnedState`) included.
pub fn all() -> Vec<TypeLayout> {
    vec![
        LawName::layout(),
        JointState::layout(),
        Setpoint::layout(),
        TorqueCommand::layout(),
        ControlRequest::layout(),
        ControlReply::layout(),
        PlantRequest::layout(),
        PlantReply::layout(),
        LearnedState::layout(),
        StateRequest::layout(),
        StateReply::layout(),
        DistNs::layout(),
        GapCounts::layout(),
        LoopTelemetry::layout(),
        LoopStats::layout(),
        ControlEvent::layout(),
        ExternalInput::layout(),
        ExternalOutput::layout(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    /// The types `any_bit_pattern!` is invoked for in bits.rs, from its source.
    fn covered_by_the_macro() -> BTreeSet<String> {
        include_str!("bits.rs")
            .lines()
            .filter_map(|l| l.trim().strip_prefix("any_bit_pattern!("))
            .map(|rest| {
                rest.split(|c: char| !(c.is_alphanumeric() || c == '_'))
                    .next()
                    .unwrap_or_default()
                    .to_string()
            })
            .collect()
    }

    #[test]
    fn all_lists_every_type_the_macro_covers_once() {
        let listed: Vec<&str> = all().iter().map(|t| t.rust_name).collect();
        let unique: BTreeSet<String> = listed.iter().map(|s| s.to_string()).collect();
        assert_eq!(unique.len(), listed.len(), "listed twice: {listed:?}");
        let macro_types = covered_by_the_macro();
        assert!(macro_types.len() >= 18, "{macro_types:?}");
        assert_eq!(
            unique, macro_types,
            "layout::all() and the any_bit_pattern! invocations of bits.rs differ"
        );
    }

    #[test]
    fn every_type_is_named_and_its_fields_fill_it_without_padding() {
        let mut names = BTreeSet::new();
        for t in all() {
            assert!(
                t.type_name.starts_with("arm::") && t.type_name.contains(".v"),
                "{}: type name {:?} is not a versioned arm:: name",
                t.rust_name,
                t.type_name
            );
            assert!(names.insert(t.type_name), "{} twice", t.type_name);
            // Fields back to back from 0 to the size: no byte of a message is
            // unnamed (implicit padding), so a foreign writer leaves none
            // uninitialised and a foreign reader skips none.
            let mut end = 0;
            for f in &t.fields {
                assert_eq!(
                    f.offset, end,
                    "{}.{}: at {}, previous field ends at {end}",
                    t.rust_name, f.name, f.offset
                );
                assert!(f.size > 0, "{}.{}", t.rust_name, f.name);
                end = f.offset + f.size;
            }
            assert_eq!(end, t.size, "{}: fields end before the size", t.rust_name);
            assert_eq!(t.size % t.align, 0, "{}", t.rust_name);
        }
    }

    #[test]
    fn a_known_layout_is_described_as_the_compiler_lays_it_out() {
        let r = all()
            .into_iter()
            .find(|t| t.rust_name == "ControlRequest")
            .unwrap();
        assert_eq!(r.type_name, "arm::ControlRequest.v3");
        assert_eq!(
            (r.size, r.align),
            (
                core::mem::size_of::<ControlRequest>(),
                core::mem::align_of::<ControlRequest>()
            )
        );
        let f: Vec<(&str, usize, usize, &str)> = r
            .fields
            .iter()
            .map(|f| (f.name, f.offset, f.size, f.rust_type))
            .collect();
        assert_eq!(
            f,
            [
                ("kind", 0, 4, "u32"),
                ("flags", 4, 4, "u32"),
                ("blend_ticks", 8, 4, "u32"),
                ("law", 12, LAW_NAME_LEN, "LawName"),
                ("text_len", 44, 4, "u32"),
                ("text", 48, REQUEST_TEXT, "[u8; REQUEST_TEXT]"),
            ]
        );
        let e = ExternalOutput::layout();
        assert_eq!(e.type_name, "arm::ExternalOutput.v1");
        assert_eq!(e.fields[1].name, "tau");
        assert_eq!(
            e.fields[1].offset,
            core::mem::offset_of!(ExternalOutput, tau)
        );
    }
}
