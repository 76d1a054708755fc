//! Autopilots: the controllers of the platoon followers that no agent drives (`platoon.controller`),
//! each on the car it believes it drives, steering along the path of the car in front
//! ([`crate::control::trail`]) or by its own law at the car in front (`platoon.steering`).

use serde::{Deserialize, Serialize};

use crate::control::classical::{ClassicalController, HeadwayPdParams, IdmParams, Longitudinal};
use crate::control::smc::{ControllerInput, ControllerParams, ControllerState, SlidingModeController};
use crate::control::spacing::SpacingPolicy;
use crate::control::trail::Trail;
use crate::model::vehicle::{Command, VehicleParams, VehicleState};

/// The controller of the followers that no agent drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Autopilot {
    /// The paper's sliding-mode controller as ACC (sensors only).
    #[default]
    Smc,
    /// Its CACC variant: the predecessor's acceleration over V2V fed forward.
    Cacc,
    /// The Intelligent Driver Model with pure pursuit.
    Idm,
    /// Constant-time-headway PD with pure pursuit.
    Pd,
}

impl Autopilot {
    /// Every name, as accepted in configurations.
    pub const ALL: [&'static str; 4] = ["smc", "cacc", "idm", "pd"];
}

/// How the followers that no agent drives steer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AutopilotSteering {
    /// Along the car in front's path ([`crate::control::trail`]): laterally string stable.
    #[default]
    Trail,
    /// By the controller's own law, at the car in front (the paper's for `smc` and `cacc`, pure
    /// pursuit for `idm` and `pd`): laterally string unstable, kept to show it.
    Predecessor,
}

/// The controller of one follower that no agent drives, on the car it believes it drives. Its
/// state between steps (the sliding-mode controller's; the classical laws have none) is kept by
/// the caller, in the episode's restorable state.
#[derive(Debug, Clone, PartialEq)]
pub enum Pilot {
    /// The sliding-mode controller (ACC or its CACC variant).
    Sliding(Box<SlidingModeController>),
    /// IDM or the headway PD, with pure pursuit.
    Classical(Box<ClassicalController>),
}

impl Pilot {
    /// The `kind` of controller with the reference's gains and limits `controller`, the spacing
    /// policy `spacing` and the model `believed` of its car, stepped every `dt` seconds. The
    /// parameters are a validated configuration's.
    pub fn new(kind: Autopilot, controller: &ControllerParams, spacing: SpacingPolicy, believed: VehicleParams, dt: f64) -> Self {
        match kind {
            Autopilot::Smc => Self::Sliding(Box::new(SlidingModeController::from_valid(*controller, spacing, believed, dt))),
            Autopilot::Cacc => Self::Sliding(Box::new(SlidingModeController::from_valid(*controller, spacing, believed, dt).cacc())),
            Autopilot::Idm => Self::Classical(Box::new(ClassicalController::from_valid(Longitudinal::Idm(IdmParams::default()), &believed))),
            Autopilot::Pd => Self::Classical(Box::new(ClassicalController::from_valid(Longitudinal::HeadwayPd(HeadwayPdParams::default(), spacing), &believed))),
        }
    }

    /// The state it starts an episode with (`None`: it keeps none).
    pub fn initial_state(&self) -> Option<ControllerState> {
        match self {
            Self::Sliding(c) => Some(c.state()),
            Self::Classical(_) => None,
        }
    }

    /// The command for one control step from `input`, continuing from `state`; and the state
    /// after the step.
    pub fn step(&self, state: Option<ControllerState>, input: &ControllerInput) -> (Command, Option<ControllerState>) {
        match self {
            Self::Sliding(template) => {
                let mut c = **template;
                if let Some(st) = state {
                    c.set_state(st);
                }
                let cmd = c.step(input);
                (cmd, Some(c.state()))
            }
            Self::Classical(c) => (c.step(&input.meas), None),
        }
    }
}

/// `cmd` with its steering along `trail`, the path of the car in front, for an autopilot that
/// steers so (`platoon.steering = "trail"`); `me` is the follower's state, `believed` the car its
/// controller believes it drives, whose steering is bounded by `controller.steering_max`.
pub fn steer_on_trail(trail: Option<&mut Trail>, me: &VehicleState, controller: &ControllerParams, believed: &VehicleParams, cmd: Command) -> Command {
    let Some(trail) = trail else {
        return cmd;
    };
    let bound = controller.steering_max.min(believed.steering_max);
    let steering = trail.steer(me.front_axle(believed.lf), me, believed.lf + believed.lr, bound);
    Command { steering, ..cmd }
}
