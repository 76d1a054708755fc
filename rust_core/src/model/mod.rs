//! The physical models: the follower's 3-DOF car (eq. 1-4, [`vehicle`]) on its tires ([`tire`]),
//! the actuators between a command and the car ([`actuator`], with the transport delay of
//! [`delay`]), the relative kinematics of a pair (eq. 5-8, [`relative`]) on [`pose`]s, and the one
//! integrator ([`integrate`]). Pure functions of state, input and parameters; nothing here knows
//! about roads, leaders, sensors or the task.

pub mod actuator;
pub mod delay;
pub mod integrate;
pub mod lanes;
pub mod pose;
pub mod relative;
pub mod tire;
pub mod vehicle;

pub use vehicle::{Command, VehicleParams, VehicleState};
