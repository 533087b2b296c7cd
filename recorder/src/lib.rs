//! The recorder: every topic of a namespace into one zstd-compressed MCAP
//! file that Foxglove opens as it is (our messages as JSON with a JSON
//! Schema, the joint states also as `foxglove.JointStates`), with the run's
//! description in a metadata record so that `armctl replay` can run it
//! again; and the reading side (`armctl inspect`, `armctl replay`, tests).
//! See docs/recording.md.

pub mod json;
pub mod meta;
pub mod read;
pub mod record;

pub use meta::RunMeta;
pub use read::{inspect, Inspection, ReadError, Recording, Tel};
pub use record::{record, Options, RecordError, Report};
