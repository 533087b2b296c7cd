//! The plant for any serial arm (issue 27, part 2), pure and without IPC:
//!
//! - [`plant`]: ABA under RK4 substeps, friction, the URDF's effort limit;
//! - [`trajectory`]: a default trajectory inside an arm's joint limits;
//! - [`gains`]: computed-torque gains from a bandwidth;
//! - [`robot`]: `--robot panda|ur5|paper|PATH`.
//!
//! The paper's arm keeps its own path (`arm-model`'s closed forms), so that
//! Table 1 stays bit for bit what it is.

pub mod gains;
pub mod plant;
pub mod robot;
pub mod trajectory;

pub use gains::Gains;
pub use plant::{Plant, PlantError, PlantState, StepReport};
pub use robot::{RobotChoice, RobotError};
pub use trajectory::{JointSines, SineSpec};
