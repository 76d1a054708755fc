//! The whole configuration of one environment: the sections of every stage, each defined and
//! range-checked where it is used, gathered here, read from JSON or (in the Python bindings) from
//! a dict with unknown keys rejected, and validated once, in [`Config::validate`]. Nothing below
//! the task reads it: each stage receives its own section ([`Config::sim_params`] for the
//! simulation).

use serde::{Deserialize, Serialize};

use crate::control::autopilot::Autopilot;
use crate::control::safety::SafetyParams;
use crate::control::smc::ControllerParams;
use crate::control::spacing::SpacingPolicy;
use crate::error::{Error, Result, inconsistent};
use crate::leader::{Scenario, ScenarioName};
use crate::leader::excitation::ExcitationParams;
use crate::leader::protocol::ProtocolParams;
use crate::sensing::target::TargetParams;
use crate::leader::random::RandomScenarioParams;
use crate::leader::recorded::TrajectoryParams;
use crate::model::actuator::ActuatorParams;
use crate::model::tire::TireModel;
use crate::model::vehicle::{NEEDS_FRICTION_TIRES, VehicleParams};
use crate::road::RoadParams;
use crate::sensing::observer::ObserverParams;
use crate::sensing::sensors::SensorParams;
use crate::sensing::v2v::V2vParams;
use crate::sim::platoon::{FollowerParams, PlatoonParams};
use crate::sim::{Sim, SimParams, TimingParams};
use crate::task::action::{ActionParams, ResidualParams, check_residual};
use crate::task::observation::{Layout, ObservationMode};
use crate::task::randomize::RandomizeParams;
use crate::task::reward::RewardParams;
use crate::task::termination::TerminationParams;

/// Everything that configures one environment.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Which scenario each episode runs.
    pub scenario: ScenarioName,
    /// Bounds of the random scenario.
    pub random: RandomScenarioParams,
    /// Settings of the trajectory scenario (recorded leaders).
    pub trajectory: TrajectoryParams,
    /// Settings of the excitation scenario (string stability).
    pub excitation: ExcitationParams,
    /// Parameters of the protocol scenarios (`ccrs`, `ccrm`, `ccrb`, `cut_in`, `cut_out`).
    pub protocol: ProtocolParams,
    /// Which car ahead the follower tracks when there are several.
    pub target: TargetParams,
    /// Rates.
    pub timing: TimingParams,
    /// Both cars' parameters (the leader uses only the geometry).
    pub vehicle: VehicleParams,
    /// The road.
    pub road: RoadParams,
    /// Sensor noise, sample rates, delays and dropout.
    pub sensors: SensorParams,
    /// Actuator lags, rate limit and dead time (ideal by default).
    pub actuators: ActuatorParams,
    /// Observer gains.
    pub observer: ObserverParams,
    /// Desired-gap policy (shared by the reward and the reference controller).
    pub spacing: SpacingPolicy,
    /// The reference controller's gains.
    pub controller: ControllerParams,
    /// Reward weights.
    pub reward: RewardParams,
    /// When an episode ends early.
    pub termination: TerminationParams,
    /// Per-episode draws of physical parameters (none by default).
    pub randomize: RandomizeParams,
    /// The string of followers (one: the pair).
    pub platoon: PlatoonParams,
    /// Vehicle-to-vehicle communication (CACC platoons).
    pub v2v: V2vParams,
    /// What the agent observes.
    pub observation: ObservationMode,
    /// What the agent's action commands (the command itself by default, or its rate).
    pub action: ActionParams,
    /// A base controller the agent's action is added to (none by default).
    pub residual: Option<ResidualParams>,
    /// A control-barrier safety filter on the agents' commands inside the step (none by
    /// default): the torque lowered as little as the barrier on the gap needs.
    pub safety: Option<SafetyParams>,
}

impl Config {
    /// Checks every section.
    pub fn validate(&self) -> Result<()> {
        self.timing.validate("timing")?;
        self.vehicle.validate("vehicle")?;
        self.road.validate("road")?;
        self.random.validate("random")?;
        self.trajectory.validate("trajectory")?;
        self.excitation.validate("excitation")?;
        self.target.validate("target")?;
        self.protocol.validate("protocol", self.scenario, &self.vehicle, &self.road, |v| self.spacing.desired_gap(v))?;
        if matches!(self.scenario, ScenarioName::CutIn | ScenarioName::CutOut) && self.platoon.followers > 1 {
            return Err(inconsistent("platoon", "followers", format!("{:?} runs the pair: its other cars are tracked by one follower", self.scenario.as_str())));
        }
        self.sensors.validate("sensors", self.timing.physics_hz)?;
        self.actuators.validate("actuators")?;
        self.observer.validate("observer")?;
        self.spacing.validate("spacing")?;
        self.controller.validate("controller")?;
        self.controller_vehicle().validate("controller.model")?;
        self.reward.validate("reward")?;
        self.termination.validate("termination")?;
        self.randomize.validate("randomize")?;
        self.platoon.validate("platoon", self.spacing.standstill_gap, &self.vehicle)?;
        self.v2v.validate("v2v", self.timing.physics_hz)?;
        self.action.validate("action")?;
        if let Some(r) = &self.residual {
            r.validate("residual")?;
        }
        check_residual(self.residual.as_ref(), self.platoon.agent_index != Some(0))?;
        if let Some(f) = &self.safety {
            f.validate("safety")?;
            if self.platoon.agent_index == Some(0) {
                return Err(inconsistent("platoon", "agent_index", "the safety filter acts on an agent's commands, and 0 lets no agent drive"));
            }
        }
        if self.vehicle.tire_model == TireModel::Linear {
            if self.road.sets_friction() {
                let name = if self.road.friction.is_some() { "friction" } else { "surface" };
                return Err(inconsistent("road", name, NEEDS_FRICTION_TIRES));
            }
            if self.randomize.sets_friction() {
                let name = if self.randomize.friction.is_some() { "friction" } else { "surfaces" };
                return Err(inconsistent("randomize", name, NEEDS_FRICTION_TIRES));
            }
        }
        self.check_stiffness(&self.vehicle, "these tires")?;
        self.check_stiffness(&self.randomize.stiffest(&self.vehicle), "the stiffest tires that randomize draws")
    }

    /// The vehicle the model-based controllers (the reference, IDM, headway PD) believe they
    /// drive: the nominal `vehicle` with `controller.model`'s overrides.
    pub fn controller_vehicle(&self) -> VehicleParams {
        self.controller.model.over(&self.vehicle)
    }

    /// What the observation holds: the mode's features, then the configured extras.
    pub fn layout(&self) -> Layout {
        Layout { mode: self.observation, actuators: self.actuators.observed, residual: self.residual.is_some(), observer: self.observer.observed }
    }

    /// The simulation's sections: rates, the leader's car, the road's adhesion, the observers and
    /// (for a CACC platoon) V2V.
    pub fn sim_params(&self) -> SimParams {
        SimParams {
            timing: self.timing,
            leader: self.vehicle,
            adhesion: self.road.adhesion(),
            observer: self.observer,
            v2v: (self.platoon.controller == Autopilot::Cacc).then_some(self.v2v),
            target: self.target,
            lanes: (self.road.lane_width, self.road.lanes),
        }
    }

    /// The simulation of a pair running `scenario` in this configuration (validated first): the
    /// follower the configured car with its sensors and actuators, `seed` fixing the sensor noise.
    pub fn pair(&self, scenario: Scenario, seed: u64) -> Result<Sim> {
        self.validate()?;
        scenario.validate("scenario")?;
        let follower = FollowerParams { vehicle: self.vehicle, sensors: self.sensors, actuators: self.actuators };
        Sim::new(&self.sim_params(), &[follower], &[scenario.follower_start], scenario, seed)
    }

    /// RK4 is stable for `|lambda| dt <~ 2.78`. The stiffest mode of the tires is at low speed,
    /// where the slip denominators are floored at `low_speed`: require `|lambda| dt <= 2.5`.
    /// Checked for the nominal car and for the stiffest corner of the randomisation ranges.
    fn check_stiffness(&self, v: &VehicleParams, what: &str) -> Result<()> {
        let (cf2, cr2) = (2.0 * v.cornering_front, 2.0 * v.cornering_rear);
        let lateral = (cf2 + cr2) / (v.mass * v.low_speed);
        let yaw = (cf2 * v.lf * v.lf + cr2 * v.lr * v.lr) / (v.yaw_inertia * v.low_speed);
        let lambda = lateral.max(yaw);
        let needed = lambda / 2.5;
        if self.timing.physics_hz < needed {
            return Err(inconsistent("timing", "physics_hz", format!(
                "{} Hz is too slow for {what}: their fastest mode ({lambda:.0}/s at vehicle.low_speed) needs at least {needed:.0} Hz",
                self.timing.physics_hz
            )));
        }
        Ok(())
    }

    /// Reads a configuration from JSON (missing keys take their defaults) and validates it.
    pub fn from_json(text: &str) -> Result<Self> {
        let mut de = serde_json::Deserializer::from_str(text);
        let cfg: Self = deserialize(&mut de)?;
        de.end().map_err(|e| Error::Parse { path: ".".into(), reason: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The configuration as JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("plain data always serializes")
    }
}

/// Deserializes `T` from any serde source, reporting the dotted path of a failure.
pub fn deserialize<'de, T: Deserialize<'de>, D: serde::Deserializer<'de>>(de: D) -> Result<T>
where
    D::Error: std::fmt::Display,
{
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        Error::Parse { path, reason: e.into_inner().to_string() }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_round_trip_and_defaults() {
        let cfg = Config::from_json("{}").unwrap();
        assert_eq!(cfg, Config::default());
        let back = Config::from_json(&cfg.to_json()).unwrap();
        assert_eq!(back, cfg);
        let cfg = Config::from_json(r#"{"vehicle": {"mass": 1800}, "scenario": "stop-and-go"}"#).unwrap();
        assert_eq!(cfg.vehicle.mass, 1800.0);
        assert_eq!(cfg.scenario, ScenarioName::StopAndGo);
    }

    #[test]
    fn unknown_keys_and_wrong_types_name_their_path() {
        let e = Config::from_json(r#"{"vehicle": {"mas": 1800}}"#).unwrap_err().to_string();
        assert!(e.contains("vehicle") && e.contains("unknown field `mas`") && e.contains("mass"), "{e}");
        let e = Config::from_json(r#"{"timing": {"physics_hz": "fast"}}"#).unwrap_err().to_string();
        assert!(e.contains("timing.physics_hz") && e.contains("invalid type"), "{e}");
        let e = Config::from_json(r#"{"scenario": "highway"}"#).unwrap_err().to_string();
        assert!(e.contains("unknown variant `highway`") && e.contains("lane_change"), "{e}");
        let e = Config::from_json(r#"{"vehicle": {"mass": 1800}} trailing"#).unwrap_err().to_string();
        assert!(e.contains("trailing"), "{e}");
    }

    #[test]
    fn impossible_values_are_rejected() {
        let e = Config::from_json(r#"{"vehicle": {"mass": -5}}"#).unwrap_err().to_string();
        assert!(e.contains("vehicle.mass = -5"), "{e}");
        let e = Config::from_json(r#"{"timing": {"physics_hz": 1000, "control_hz": 300}}"#).unwrap_err().to_string();
        assert!(e.contains("timing.physics_hz") && e.contains("whole multiple"), "{e}");
        let e = Config::from_json(r#"{"timing": {"control_hz": 0}}"#).unwrap_err().to_string();
        assert!(e.contains("timing.control_hz = 0"), "{e}");
        let t = TimingParams { physics_hz: 1000.0, control_hz: 100.0 };
        assert_eq!(t.control_dt(), 0.01);
        assert_eq!(t.substeps(), 10);
        // Stiff tires at a low physics rate would make RK4 blow up: refused up front.
        let e = Config::from_json(r#"{"timing": {"physics_hz": 100, "control_hz": 100}, "vehicle": {"cornering_front": 300000, "cornering_rear": 300000}}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("timing.physics_hz") && e.contains("too slow for these tires"), "{e}");
        Config::from_json(r#"{"timing": {"physics_hz": 100, "control_hz": 100}}"#).unwrap();
    }
}
