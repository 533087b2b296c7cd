//! Which of the three processes a child is: the name every other module
//! speaks (errors, policies, the binaries' directory, the system). It depends
//! on nothing in the crate, so `error` can name a process without importing
//! the process handling that itself returns those errors (no module cycle).

/// One of the three processes of a system.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Process {
    /// `trajectory-gen`: publishes the setpoints.
    Trajectory,
    /// `controller-daemon`: runs the control law.
    Controller,
    /// `plant-sim`: the simulated arm.
    Plant,
}

impl Process {
    /// In the order they are started (the order of `scripts/launch.sh`).
    pub const ALL: [Process; 3] = [Process::Trajectory, Process::Controller, Process::Plant];

    /// The executable's file name.
    pub fn bin_name(self) -> &'static str {
        match self {
            Self::Trajectory => "trajectory-gen",
            Self::Controller => "controller-daemon",
            Self::Plant => "plant-sim",
        }
    }

    /// The short name: `trajectory`, `controller`, `plant` (the names of its
    /// log and summary files, and of `--restart PROCESS=...`).
    pub fn short(self) -> &'static str {
        match self {
            Self::Trajectory => "trajectory",
            Self::Controller => "controller",
            Self::Plant => "plant",
        }
    }

    /// The process an executable name or short name stands for.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|p| p.short() == s || p.bin_name() == s)
    }

    pub(crate) fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for Process {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.bin_name())
    }
}
