//! The paper's models (Section III): the sPAM actuator, the arm's static-equilibrium
//! kinematics, inverse kinematics and parameter identification. Pure maths, no I/O.

pub mod elliptic;
pub mod identify;
pub mod ik;
pub mod kinematics;
pub mod lm;
pub mod robot;
pub mod roots;
pub mod spam;

pub use identify::{identify, Identified, IdentifyError, Sample};
pub use ik::{IkError, IkSolution};
pub use kinematics::{arc_from_tip, tip_from_arc, Arc, ArmParams, Equilibrium, KinematicsError};
pub use robot::{workspace, ModelError, RobotModel, Workspace};
pub use spam::{SpamAnalysis, SpamError, SpamGeometry};
