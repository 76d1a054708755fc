//! The agent's action: a normalized `[-1, 1]^2` command, mapped to the car's physical ranges;
//! how the agent gives it ([`ActionParams`]: the command itself, the default, or its rate of
//! change), and whether a base controller's action is added to it ([`ResidualParams`]).

use serde::{Deserialize, Serialize};

use crate::control::autopilot::Autopilot;
use crate::error::{Interval, Result, check, inconsistent};
use crate::model::vehicle::{Command, VehicleParams};

/// What the agent's action commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMode {
    /// The normalized torque and steering themselves (the default).
    #[default]
    Absolute,
    /// Their rates of change: `u += a * rate * dt` per control step of `dt` seconds, `u`
    /// clipped to `[-1, 1]`, so the command is continuous and its rate bounded by construction.
    Rate,
}

/// How the agent's action becomes a command. Defaults: the action is the command.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActionParams {
    /// `"absolute"` (the default) or `"rate"`.
    pub mode: ActionMode,
    /// In `"rate"` mode, the normalized torque's rate at action 1 [1/s]: 2 goes from coasting to
    /// full drive in 0.5 s (about 9 m/s^3 of jerk at the default car's 2000 N m).
    pub torque_rate: f64,
    /// In `"rate"` mode, the normalized steering's rate at action 1 [1/s]: 0.5 is 0.175 rad/s
    /// of road-wheel angle at the default `steering_max`.
    pub steering_rate: f64,
}

impl Default for ActionParams {
    fn default() -> Self {
        Self { mode: ActionMode::Absolute, torque_rate: 2.0, steering_rate: 0.5 }
    }
}

/// The range of the rate-mode rates [1/s].
pub const RATE_RANGE: Interval = Interval::open_closed(0.0, 1000.0);

impl ActionParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "torque_rate", self.torque_rate, RATE_RANGE)?;
        check(p, "steering_rate", self.steering_rate, RATE_RANGE)
    }

    /// The agent's own command after action `a`, from its previous one `prev`, for a control
    /// step of `dt` seconds: the clipped action, or in `"rate"` mode the previous command moved
    /// at the commanded rates.
    #[inline]
    pub fn integrate(&self, prev: [f64; 2], a: [f64; 2], dt: f64) -> [f64; 2] {
        match self.mode {
            ActionMode::Absolute => clip(a),
            ActionMode::Rate => {
                let a = clip(a);
                clip([prev[0] + a[0] * self.torque_rate * dt, prev[1] + a[1] * self.steering_rate * dt])
            }
        }
    }
}

/// A residual policy: the agent's action (scaled) is added to a base controller's, which runs in
/// the step on what the follower's sensors and observers give it (the reference's inputs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResidualParams {
    /// The base controller: `"smc"` (the paper's reference), `"pd"` (constant-headway PD with
    /// pure pursuit) or `"idm"` (IDM with pure pursuit), with the `controller` section's limits
    /// and the car that `controller.model` says.
    pub base: ResidualBase,
    /// The command is `clip(base + scale * action)`: the agent's authority, in normalized units.
    #[serde(default = "default_scale")]
    pub scale: f64,
    /// The steering's authority where it differs from the torque's (`scale` when absent): the
    /// steering command is `clip(base + steering_scale * action[1])`. At 0 the base steers alone
    /// (a torque-only residual; the agent's `action[1]` is ignored).
    #[serde(default)]
    pub steering_scale: Option<f64>,
}

fn default_scale() -> f64 {
    0.5
}

/// The base controllers a residual policy may add to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResidualBase {
    /// The paper's sliding-mode controller.
    Smc,
    /// Constant-time-headway PD with pure pursuit.
    Pd,
    /// The Intelligent Driver Model with pure pursuit.
    Idm,
}

impl ResidualBase {
    /// The autopilot that computes it.
    pub fn autopilot(self) -> Autopilot {
        match self {
            Self::Smc => Autopilot::Smc,
            Self::Pd => Autopilot::Pd,
            Self::Idm => Autopilot::Idm,
        }
    }
}

/// The range of a residual's scale.
pub const SCALE_RANGE: Interval = Interval::open_closed(0.0, 2.0);
/// The range of the steering's own scale: 0 leaves the steering to the base.
pub const STEERING_SCALE_RANGE: Interval = Interval::closed(0.0, 2.0);

impl ResidualParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "scale", self.scale, SCALE_RANGE)?;
        if let Some(s) = self.steering_scale {
            check(p, "steering_scale", s, STEERING_SCALE_RANGE)?;
        }
        Ok(())
    }

    /// The command of the base's action `base` and the agent's own `own`.
    #[inline]
    pub fn combine(&self, base: [f64; 2], own: [f64; 2]) -> [f64; 2] {
        let steering = self.steering_scale.unwrap_or(self.scale);
        clip([base[0] + self.scale * own[0], base[1] + steering * own[1]])
    }
}

/// Checks that a residual and the platoon agree: a residual base drives an agent's car, so the
/// platoon must have one.
pub fn check_residual(residual: Option<&ResidualParams>, has_agent: bool) -> Result<()> {
    if residual.is_some() && !has_agent {
        return Err(inconsistent("residual", "base", "a residual adds to an agent's action, and no agent drives in this platoon (platoon.agent_index)"));
    }
    Ok(())
}

/// Normalized action `[-1, 1]^2` to physical command: `a0 >= 0` drives up to `torque_max`,
/// `a0 < 0` brakes down to `torque_min` (0 coasts); `a1` scales `steering_max`. Clipped first.
pub fn action_to_command(a: [f64; 2], v: &VehicleParams) -> Command {
    let (t, s) = (a[0].clamp(-1.0, 1.0), a[1].clamp(-1.0, 1.0));
    Command { torque: if t >= 0.0 { t * v.torque_max } else { -t * v.torque_min }, steering: s * v.steering_max }
}

/// Inverse of [`action_to_command`] (the command saturated first).
pub fn command_to_action(c: Command, v: &VehicleParams) -> [f64; 2] {
    let c = v.saturate(c);
    [if c.torque >= 0.0 { c.torque / v.torque_max } else { -c.torque / v.torque_min }, c.steering / v.steering_max]
}

/// The action clipped to `[-1, 1]^2`.
pub fn clip(a: [f64; 2]) -> [f64; 2] {
    [a[0].clamp(-1.0, 1.0), a[1].clamp(-1.0, 1.0)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_mapping_round_trips_and_clips() {
        let v = VehicleParams::default();
        assert_eq!(action_to_command([0.0, 0.0], &v), Command::default());
        assert_eq!(action_to_command([1.0, -1.0], &v), Command { torque: 2000.0, steering: -0.35 });
        assert_eq!(action_to_command([-1.0, 0.5], &v), Command { torque: -4500.0, steering: 0.175 });
        assert_eq!(action_to_command([7.0, -3.0], &v), action_to_command([1.0, -1.0], &v));
        for a in [[0.3, -0.2], [-0.7, 0.9]] {
            let back = command_to_action(action_to_command(a, &v), &v);
            assert!((back[0] - a[0]).abs() < 1e-15 && (back[1] - a[1]).abs() < 1e-15);
        }
        assert_eq!(clip([7.0, -0.5]), [1.0, -0.5]);
    }
}
