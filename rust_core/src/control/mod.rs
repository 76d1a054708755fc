//! The controllers: the paper's sliding-mode reference (sec. IV, [`smc`]) on the spacing policy
//! it shares with the task's reward ([`spacing`]), the textbook baselines ([`classical`]), a
//! linear time-varying MPC ([`mpc`]) on its QP ([`qp`]), a control-barrier safety filter
//! for any policy's command ([`safety`]), the path-following steering
//! of platoon autopilots ([`trail`]) and the autopilots that drive the followers no agent drives
//! ([`autopilot`]). A controller reads only what a follower knows ([`smc::ControllerInput`]:
//! sensors, observers, V2V), never the plant.

pub mod autopilot;
pub mod classical;
pub mod mpc;
pub mod qp;
pub mod safety;
pub mod smc;
pub mod spacing;
pub mod trail;

pub use smc::{ControllerInput, ControllerParams, SlidingModeController};
pub use spacing::SpacingPolicy;
