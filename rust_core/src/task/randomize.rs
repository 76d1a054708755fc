//! Domain randomisation: per-episode draws of the plant's parameters, the road's friction, the
//! sensors' noise and delay and the actuators' lags, within configured ranges.
//!
//! The draws come from the episode's seed (itself drawn from the env's `np_random`), on a stream
//! of their own, one uniform number per randomisable field in a fixed order whether or not the
//! field is randomised: the same seed gives the same episode in the single env, the batch and
//! after a restore, and randomising one more field leaves the others' draws unchanged. The
//! reference controller is not told: it keeps believing the nominal `vehicle` section (and its
//! own `controller.model`).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, inconsistent};
use crate::model::actuator::{LAG_RANGE, MAX_DELAY};
use crate::model::vehicle::VehicleParams;
use crate::rng::{stream, unit};
use crate::road::{FRICTION_RANGE, RoadParams, Surface};
use crate::sensing::sensors::{CHANNELS, Channel, SensorParams};
use crate::sim::platoon::FollowerParams;

/// Seed of the randomisation stream of an episode seed.
fn stream_seed(seed: u64) -> u64 {
    stream(seed, 0xD1B5_4A32_D192_ED03)
}

/// A set of surfaces to draw from, written as a list of names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "Vec<Surface>", into = "Vec<Surface>")]
pub struct SurfaceSet(u8);

impl From<Vec<Surface>> for SurfaceSet {
    fn from(v: Vec<Surface>) -> Self {
        Self(v.iter().fold(0, |m, s| m | (1 << s.code())))
    }
}

impl From<SurfaceSet> for Vec<Surface> {
    fn from(s: SurfaceSet) -> Self {
        s.members().collect()
    }
}

impl SurfaceSet {
    fn members(self) -> impl Iterator<Item = Surface> {
        Surface::ALL.into_iter().filter(move |s| self.0 & (1 << s.code()) != 0)
    }
}

/// Ranges `[low, high]` of the parameters drawn per episode (uniformly); `None` keeps the
/// configured value. Nothing is randomised by default.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomizeParams {
    /// Vehicle mass [kg]; the effective longitudinal inertia scales with it (`Ieff = m rw +
    /// J/rw` is mostly `m rw`), so a heavier car accelerates less for the same torque.
    pub mass: Option<(f64, f64)>,
    /// Yaw moment of inertia [kg m^2].
    pub yaw_inertia: Option<(f64, f64)>,
    /// Cornering stiffness of one front tire [N/rad].
    pub cornering_front: Option<(f64, f64)>,
    /// Cornering stiffness of one rear tire [N/rad].
    pub cornering_rear: Option<(f64, f64)>,
    /// Surfaces to draw one from (uniformly): sets the Magic Formula shape and the friction.
    pub surfaces: Option<SurfaceSet>,
    /// Peak road friction (replaces the surface's).
    pub friction: Option<(f64, f64)>,
    /// Factor on every sensor channel's `noise_std`.
    pub sensor_noise_scale: Option<(f64, f64)>,
    /// Transport delay of the sensors aimed at the leader (`leader_speed`, `lidar`, `camera`,
    /// `stereo`) [s].
    pub sensor_delay: Option<(f64, f64)>,
    /// Torque lag time constant [s].
    pub torque_lag: Option<(f64, f64)>,
    /// Steering lag time constant [s].
    pub steering_lag: Option<(f64, f64)>,
    /// Actuators' dead time [s].
    pub dead_time: Option<(f64, f64)>,
    /// Steering rate limit [rad/s].
    pub steering_rate_max: Option<(f64, f64)>,
    /// Probability that an episode has the paper's ideal sensors (noise-free, undelayed, at
    /// every physics step) instead of the configured ones, so that a policy trained on
    /// degraded sensors also meets perfect ones.
    pub ideal_sensors: Option<f64>,
}

/// The sensor channels aimed at the leader, which `sensor_delay` sets.
const LEADER_FACING: [usize; 4] = [0, 5, 6, 7];

/// The episode's physical parameters, drawn or as configured (reported in `info` at reset).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeParams {
    /// Vehicle mass [kg].
    pub mass: f64,
    /// Yaw inertia [kg m^2].
    pub yaw_inertia: f64,
    /// Front tire cornering stiffness [N/rad].
    pub cornering_front: f64,
    /// Rear tire cornering stiffness [N/rad].
    pub cornering_rear: f64,
    /// Index of the road surface in [`Surface::ALL`].
    pub surface: f64,
    /// Peak road friction.
    pub friction: f64,
    /// Factor on the sensors' noise.
    pub sensor_noise_scale: f64,
    /// LiDAR delay [s] (the delay of every leader-facing sensor when randomised).
    pub sensor_delay: f64,
    /// Torque lag [s].
    pub torque_lag: f64,
    /// Steering lag [s].
    pub steering_lag: f64,
}

impl EpisodeParams {
    /// Names, in the order of [`EpisodeParams::values`] (prefixed `param_` in `info`).
    pub const NAMES: [&'static str; 10] = [
        "mass",
        "yaw_inertia",
        "cornering_front",
        "cornering_rear",
        "surface",
        "friction",
        "sensor_noise_scale",
        "sensor_delay",
        "torque_lag",
        "steering_lag",
    ];

    /// The values in [`EpisodeParams::NAMES`] order.
    pub fn values(&self) -> [f64; 10] {
        [
            self.mass,
            self.yaw_inertia,
            self.cornering_front,
            self.cornering_rear,
            self.surface,
            self.friction,
            self.sensor_noise_scale,
            self.sensor_delay,
            self.torque_lag,
            self.steering_lag,
        ]
    }

    /// The parameters of a follower and its road as they stand.
    pub fn of(f: &FollowerParams, road: &RoadParams, noise_scale: f64) -> Self {
        let v = &f.vehicle;
        Self {
            mass: v.mass,
            yaw_inertia: v.yaw_inertia,
            cornering_front: v.cornering_front,
            cornering_rear: v.cornering_rear,
            surface: road.surface.code() as f64,
            friction: road.adhesion().mu,
            sensor_noise_scale: noise_scale,
            sensor_delay: f.sensors.lidar.delay,
            torque_lag: f.actuators.torque_lag,
            steering_lag: f.actuators.steering_lag,
        }
    }
}

fn check_range(p: &str, name: &str, range: Option<(f64, f64)>, allowed: Interval) -> Result<()> {
    let Some((lo, hi)) = range else { return Ok(()) };
    check(p, format_args!("{name}[0]"), lo, allowed)?;
    check(p, format_args!("{name}[1]"), hi, allowed)?;
    if lo > hi {
        return Err(inconsistent(p, name, format!("low {lo} exceeds high {hi}")));
    }
    Ok(())
}

impl RandomizeParams {
    /// Whether nothing is randomised.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// Whether the road's friction is randomised.
    pub fn sets_friction(&self) -> bool {
        self.surfaces.is_some() || self.friction.is_some()
    }

    /// Checks every range against its field's own range.
    pub fn validate(&self, p: &str) -> Result<()> {
        check_range(p, "mass", self.mass, Interval::closed(50.0, 100_000.0))?;
        check_range(p, "yaw_inertia", self.yaw_inertia, Interval::closed(10.0, 1e6))?;
        check_range(p, "cornering_front", self.cornering_front, Interval::closed(100.0, 1e6))?;
        check_range(p, "cornering_rear", self.cornering_rear, Interval::closed(100.0, 1e6))?;
        if self.surfaces.is_some_and(|s| s.0 == 0) {
            return Err(inconsistent(p, "surfaces", format!("needs at least one surface; allowed: {}", Surface::NAMES.join(", "))));
        }
        check_range(p, "friction", self.friction, FRICTION_RANGE)?;
        check_range(p, "sensor_noise_scale", self.sensor_noise_scale, Interval::closed(0.0, 10.0))?;
        check_range(p, "sensor_delay", self.sensor_delay, Interval::closed(0.0, MAX_DELAY))?;
        check_range(p, "torque_lag", self.torque_lag, LAG_RANGE)?;
        check_range(p, "steering_lag", self.steering_lag, LAG_RANGE)?;
        check_range(p, "dead_time", self.dead_time, Interval::closed(0.0, MAX_DELAY))?;
        check_range(p, "steering_rate_max", self.steering_rate_max, Interval::open_closed(0.0, 100.0))?;
        if let Some(q) = self.ideal_sensors {
            check(p, "ideal_sensors", q, Interval::closed(0.0, 1.0))?;
        }
        Ok(())
    }

    /// The car of the worst case for RK4's stability (stiffest tires, lightest car), to validate
    /// the ranges up front rather than at some reset.
    pub fn stiffest(&self, vehicle: &VehicleParams) -> VehicleParams {
        let hi = |r: Option<(f64, f64)>, v: f64| r.map_or(v, |r| r.1);
        let lo = |r: Option<(f64, f64)>, v: f64| r.map_or(v, |r| r.0);
        VehicleParams {
            mass: lo(self.mass, vehicle.mass),
            yaw_inertia: lo(self.yaw_inertia, vehicle.yaw_inertia),
            cornering_front: hi(self.cornering_front, vehicle.cornering_front),
            cornering_rear: hi(self.cornering_rear, vehicle.cornering_rear),
            ..*vehicle
        }
    }

    /// The episode's follower and road for episode seed `seed`: `f` and `road` with the drawn
    /// values, and the episode's parameters.
    pub fn apply(&self, f: &FollowerParams, road: &RoadParams, seed: u64) -> (FollowerParams, RoadParams, EpisodeParams) {
        let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed));
        let mut draw = |range: Option<(f64, f64)>| {
            let u = unit(&mut rng);
            range.map(|(lo, hi)| lo + (hi - lo) * u)
        };
        let (mut f, mut road) = (*f, *road);
        let v = &mut f.vehicle;
        if let Some(m) = draw(self.mass) {
            v.effective_inertia *= m / v.mass;
            v.mass = m;
        }
        v.yaw_inertia = draw(self.yaw_inertia).unwrap_or(v.yaw_inertia);
        v.cornering_front = draw(self.cornering_front).unwrap_or(v.cornering_front);
        v.cornering_rear = draw(self.cornering_rear).unwrap_or(v.cornering_rear);
        let u = draw(Some((0.0, 1.0))).unwrap_or(0.0);
        if let Some(set) = self.surfaces {
            let members: Vec<Surface> = set.into();
            road.surface = members[((u * members.len() as f64) as usize).min(members.len() - 1)];
            road.friction = None;
        }
        if let Some(mu) = draw(self.friction) {
            road.friction = Some(mu);
        }
        let scale = draw(self.sensor_noise_scale);
        let delay = draw(self.sensor_delay);
        let mut channels: [Channel; CHANNELS] = f.sensors.channels();
        for (i, ch) in channels.iter_mut().enumerate() {
            if let Some(k) = scale {
                ch.noise_std *= k;
            }
            if let Some(d) = delay.filter(|_| LEADER_FACING.contains(&i)) {
                ch.delay = d;
            }
        }
        f.sensors = SensorParams::from_channels(channels);
        let a = &mut f.actuators;
        a.torque_lag = draw(self.torque_lag).unwrap_or(a.torque_lag);
        a.steering_lag = draw(self.steering_lag).unwrap_or(a.steering_lag);
        a.dead_time = draw(self.dead_time).unwrap_or(a.dead_time);
        if let Some(r) = draw(self.steering_rate_max) {
            a.steering_rate_max = Some(r);
        }
        let ideal = draw(Some((0.0, 1.0))).unwrap_or(1.0) < self.ideal_sensors.unwrap_or(0.0);
        if ideal {
            f.sensors = SensorParams::default();
        }
        let scale = if ideal { Some(0.0) } else { scale };
        let params = EpisodeParams::of(&f, &road, scale.unwrap_or(1.0));
        (f, road, params)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ranges() -> RandomizeParams {
        RandomizeParams {
            mass: Some((1200.0, 2000.0)),
            surfaces: Some(vec![Surface::Wet, Surface::Snow].into()),
            sensor_delay: Some((0.0, 0.1)),
            torque_lag: Some((0.1, 0.5)),
            ..Default::default()
        }
    }

    fn nominal() -> (FollowerParams, RoadParams) {
        (FollowerParams { vehicle: VehicleParams::default(), sensors: SensorParams::default(), actuators: Default::default() }, RoadParams::default())
    }

    #[test]
    fn draws_lie_in_their_ranges_and_repeat_per_seed() {
        let (f, road) = nominal();
        let r = ranges();
        let mut surfaces = [0; 4];
        for seed in 0..400 {
            let (c, cr, p) = r.apply(&f, &road, seed);
            assert_eq!((c, cr, p), r.apply(&f, &road, seed));
            assert!((1200.0..=2000.0).contains(&p.mass) && (0.1..=0.5).contains(&p.torque_lag));
            assert!((c.vehicle.effective_inertia / c.vehicle.mass - 500.0 / 1500.0).abs() < 1e-12, "Ieff scales with m");
            assert!(cr.friction.is_none() && matches!(cr.surface, Surface::Wet | Surface::Snow));
            assert_eq!(p.friction, cr.surface.peak_mu());
            surfaces[cr.surface.code()] += 1;
            assert_eq!((c.sensors.lidar.delay, c.sensors.camera.delay, c.sensors.leader_speed.delay), (p.sensor_delay, p.sensor_delay, p.sensor_delay));
            assert_eq!(c.sensors.yaw_rate.delay, 0.0, "the gyro is not aimed at the leader");
            assert_eq!(p.sensor_noise_scale, 1.0);
        }
        assert!(surfaces[1] > 150 && surfaces[2] > 150, "{surfaces:?}");
        let (a, _, _) = r.apply(&f, &road, 1);
        let (b, _, _) = r.apply(&f, &road, 2);
        assert_ne!(a, b);
    }

    #[test]
    fn randomising_one_more_field_leaves_the_others_draws() {
        let (f, road) = nominal();
        let more = RandomizeParams { yaw_inertia: Some((2000.0, 3000.0)), ..ranges() };
        let (a, _, pa) = ranges().apply(&f, &road, 9);
        let (b, _, pb) = more.apply(&f, &road, 9);
        assert_eq!((pa.mass, pa.torque_lag, pa.surface), (pb.mass, pb.torque_lag, pb.surface));
        assert_ne!(a.vehicle.yaw_inertia, b.vehicle.yaw_inertia);
    }

    #[test]
    fn nothing_randomised_is_the_configuration_itself() {
        let (f, road) = nominal();
        let (c, cr, p) = RandomizeParams::default().apply(&f, &road, 3);
        assert_eq!((c, cr), (f, road));
        assert_eq!(p, EpisodeParams::of(&f, &road, 1.0));
    }

    #[test]
    fn bad_ranges_name_the_field_and_the_range() {
        let e = RandomizeParams { mass: Some((2000.0, 1000.0)), ..Default::default() }.validate("randomize").unwrap_err().to_string();
        assert!(e.contains("randomize.mass") && e.contains("exceeds"), "{e}");
        let e = RandomizeParams { friction: Some((0.0, 1.0)), ..Default::default() }.validate("randomize").unwrap_err().to_string();
        assert!(e.contains("randomize.friction[0] = 0") && e.contains("(0, 1.5]"), "{e}");
        let e = RandomizeParams { sensor_delay: Some((0.0, 2.0)), ..Default::default() }.validate("randomize").unwrap_err().to_string();
        assert!(e.contains("randomize.sensor_delay[1] = 2") && e.contains("[0, 1]"), "{e}");
        let e = RandomizeParams { surfaces: Some(Vec::new().into()), ..Default::default() }.validate("randomize").unwrap_err().to_string();
        assert!(e.contains("randomize.surfaces") && e.contains("dry, wet, snow, ice"), "{e}");
        let set: SurfaceSet = serde_json::from_str(r#"["ice", "dry"]"#).unwrap();
        assert_eq!(Vec::<Surface>::from(set), vec![Surface::Dry, Surface::Ice]);
        assert!(serde_json::from_str::<SurfaceSet>(r#"["mud"]"#).unwrap_err().to_string().contains("unknown variant `mud`"));
    }
}
