//! The one launcher of the system: starts `trajectory-gen`,
//! `controller-daemon` and `plant-sim` on one time origin, supervises them
//! under a restart policy per process, stops them in order (the controller
//! first, so it makes its controlled stop while the plant still runs) and
//! removes what killed processes left of the namespace.
//!
//! Used by the `arm-launch` binary (which `scripts/launch.sh` runs), the
//! integration tests, `bench` and `paper-table`; nothing else starts the three.
//!
//! ```no_run
//! use launcher::{Mode, Process, RestartPolicy, RunOptions, SystemBuilder};
//! let mut sys = SystemBuilder::new("arm-demo")
//!     .mode(Mode::Realtime)
//!     .controller("ct-nominal")
//!     .duration(5.0)
//!     .restart(Process::Plant, RestartPolicy::OnFailure { max: Some(3) })
//!     .spawn()?;
//! let outcome = sys.run(&RunOptions::default(), &mut |event, _| eprintln!("{event:?}"));
//! sys.cleanup()?;
//! println!("{outcome:?}: {}", sys.summary(Process::Controller)?);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod bins;
pub mod error;
pub mod policy;
pub mod process;
pub mod role;
pub mod signals;
pub mod system;

pub use bins::BinDir;
pub use error::{
    BinDirError, CleanupError, KillError, LaunchError, PolicyError, RestartError, SignalSetupError,
    SpawnError, SummaryError,
};
pub use policy::{parse_restart, RestartPolicy};
pub use process::{Child, ChildSpec, Exit, Output, Process};
pub use signals::StopSignals;
pub use system::{
    cleanup, CleanupReport, Event, Mode, Outcome, Pinning, RunOptions, Stdout, System,
    SystemBuilder,
};
