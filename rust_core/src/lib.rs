//! # carfollow-core
//!
//! Leader-follower car following as in Chaibet, Boukhnifer & Larouci, "State Estimation for
//! Integrated Longitudinal and Lateral Car Following Control" (IEEE CCA 2009), with the
//! equations, signs and open choices fixed by `MODEL.md`:
//!
//! - [`vehicle`]: the follower's 3-DOF model with linear tires (eq. 1-4), finite down to standstill;
//! - [`tire`]: the paper's linear tires and two with a friction limit (Fiala, Magic Formula);
//! - [`actuator`]: lags, rate limit and dead time between a command and the plant;
//! - [`leader`]: the leader as a kinematic car on a scripted path;
//! - [`relative`]: the pair's relative kinematics (eq. 5-8), on [`pose`]s;
//! - [`sensors`]: what the follower measures (Table 1), with optional noise, sample rates,
//!   delays ([`delay`]) and dropout;
//! - [`observer`]: the sub-optimal second-order sliding-mode observers (sec. III);
//! - [`controller`]: the twisting-algorithm sliding-mode controller (sec. IV);
//! - [`classical`]: IDM and constant-headway PD with pure pursuit, as baselines;
//! - [`scenario`]: the paper's lane change and stop and go, and a seeded random generator;
//! - [`randomize`]: per-episode draws of the plant's, road's, sensors' and actuators' parameters;
//! - [`sim`]: one pair, RK4 in the global frame; [`task`]: the RL task on top of it, with its
//!   [`observation`]s, reward and [`termination`];
//! - [`platoon`]: a leader and a string of followers, the pair's pieces pointed at the car in
//!   front ([`v2v`] for the CACC variant, [`trail`] for the autopilots' steering along the
//!   path of the car in front); the pair is a platoon of one;
//! - [`batch`]: many pairs or platoons in parallel.
//!
//! Pure Rust on nalgebra; the Python bindings live behind the `python` feature.

pub mod actuator;
pub mod batch;
pub mod classical;
pub mod config;
pub mod controller;
pub mod delay;
pub mod error;
#[doc(hidden)]
pub mod fuzzing;
pub mod integrate;
pub mod leader;
pub mod observation;
pub mod observer;
pub mod paper;
pub mod platoon;
pub mod pose;
pub mod randomize;
pub mod relative;
pub mod reward;
pub mod scenario;
pub mod sensors;
pub mod sim;
pub mod spacing;
pub mod task;
pub mod termination;
pub mod tire;
pub mod trail;
pub mod trajectory;
pub mod v2v;
pub mod vehicle;

#[cfg(feature = "python")]
mod python;

pub use batch::{Batch, BatchBuffers, BatchOut};
pub use config::{Config, TimingParams};
pub use controller::{ControllerInput, ControllerParams, SlidingModeController};
pub use error::{Error, Result};
pub use scenario::{Scenario, ScenarioName};
pub use sim::{Sim, Truth};
pub use observation::ObservationMode;
pub use task::Task;
pub use vehicle::{Command, VehicleParams, VehicleState};
