//! The agent's action: a normalized `[-1, 1]^2` command, mapped to the car's physical ranges.

use crate::model::vehicle::{Command, VehicleParams};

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
