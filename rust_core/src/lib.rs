//! # carfollow-core
//!
//! Leader-follower car following as in Chaibet, Boukhnifer & Larouci, "State Estimation for
//! Integrated Longitudinal and Lateral Car Following Control" (IEEE CCA 2009), with the
//! equations, signs and open choices fixed by `MODEL.md`.
//!
//! The crate is layered; a module uses only the layers below it:
//!
//! | layer | what it holds |
//! |---|---|
//! | [`batch`] | many envs stepped together |
//! | [`task`] | the RL task: action, observation, reward, termination, info; the configuration; the episode record |
//! | [`sim`] | a leader and its followers stepped at the physics rate; the platoon line-up |
//! | [`control`] | the sliding-mode reference (sec. IV), IDM and headway PD, autopilots, the spacing policy |
//! | [`sensing`] | sensors (Table 1), sliding-mode observers (sec. III), V2V |
//! | [`leader`] | one leader interface: scripted, random and recorded sources; scenarios |
//! | [`road`] | lanes, shoulders, surfaces |
//! | [`model`] | the 3-DOF car (eq. 1-4), tires, actuators, relative kinematics (eq. 5-8), RK4 |
//! | [`error`], [`rng`] | the ground floor |
//!
//! [`paper`] checks the paper's bounds on a record; the Python bindings live behind the `python`
//! feature. Pure Rust on nalgebra.

pub mod batch;
pub mod control;
pub mod error;
#[doc(hidden)]
pub mod fuzzing;
pub mod leader;
pub mod model;
pub mod paper;
pub mod rng;
pub mod road;
pub mod sensing;
pub mod sim;
pub mod task;

#[cfg(feature = "python")]
mod python;

pub use batch::{Batch, BatchBuffers, BatchOut};
pub use control::{ControllerInput, ControllerParams, SlidingModeController};
pub use error::{Error, Result};
pub use leader::{Scenario, ScenarioName};
pub use model::{Command, VehicleParams, VehicleState};
pub use sim::{Sim, TimingParams, Truth};
pub use task::observation::ObservationMode;
pub use task::{Config, Task};
