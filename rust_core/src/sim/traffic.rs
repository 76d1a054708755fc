//! The other cars ahead of a scenario's first follower (a test protocol's cut-in or revealed
//! car): advanced lane by lane beside the leader, and the target selection and switch of
//! [`crate::sensing::target`] that aims the follower's sensors at one of them.

use crate::leader::LeaderState;
use crate::leader::scripted::HeadingSample;
use crate::model::lanes::Real;
use crate::model::pose::Pose;
use crate::sensing::observer::{Channel, Observers};
use crate::sim::{Leaders, Sim};

/// One of the scenario's other cars ahead: its state, its heading there and its speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Car {
    pub(super) st: LeaderState,
    pub(super) h: HeadingSample,
    pub(super) v: f64,
}

/// The position across the road of `point`, from a car at `car` whose centre is at `lateral`
/// across the road where the road's heading is `road` (exact on straight roads).
pub(super) fn across_road(lateral: f64, car: (f64, f64), road: f64, point: (f64, f64)) -> f64 {
    let (sin, cos) = road.sin_cos();
    lateral - (point.0 - car.0) * sin + (point.1 - car.1) * cos
}

impl<L: Real> Sim<L> {
    /// Advances the other cars ahead of the lanes in `active` from their times `t` by a physics
    /// step, lane by lane (they are a test scenario's few, [`crate::leader::scripted::LeaderPath::advance`]'s numbers).
    #[cold]
    #[inline(never)]
    pub(super) fn advance_traffic(&mut self, t: L, active: L::Mask) {
        for (j, env) in self.envs.iter_mut().enumerate().filter(|(j, _)| L::mask_lane(active, *j)) {
            for (car, c) in env.traffic.iter_mut().zip(&env.scenario.traffic) {
                let (st, h, v) = c.path.advance(t.lane(j), self.dt, &car.st, &car.h);
                *car = Car { st, h, v };
            }
        }
    }

    /// The leaders' poses and speeds `vxl` as the first follower's sensors aim at each lane's
    /// target: the lanes tracking another car than the leader take its pose and speed.
    #[cold]
    #[inline(never)]
    pub(super) fn aim(&self, mut leaders: Leaders<L>, mut vxl: L) -> (Leaders<L>, L) {
        for (j, env) in self.envs.iter().enumerate().filter(|(_, e)| e.target > 0) {
            let car = &env.traffic[env.target - 1];
            let p = &mut leaders.pose;
            for (v, x) in [(&mut p.x, car.st.x), (&mut p.y, car.st.y), (&mut p.psi, car.h.psi), (&mut p.sin, car.h.sin), (&mut p.cos, car.h.cos), (&mut vxl, car.v)] {
                v.set_lane(j, x);
            }
        }
        (leaders, vxl)
    }

    /// Every car ahead of lane `j`'s first follower (the leader, then the traffic): CG pose,
    /// position across the road and the road's heading there.
    pub(super) fn cars_ahead(&self, j: usize) -> Vec<(Pose<f64>, f64, f64)> {
        let env = &self.envs[j];
        let car = |st: &LeaderState, h: &HeadingSample, lateral: f64| (Pose { x: st.x, y: st.y, psi: h.psi, sin: h.sin, cos: h.cos }, lateral + st.lane_offset, h.psi - h.psi_lane);
        let (st, h) = self.leaders.lane(j);
        let mut cars = vec![car(&st, &h, env.scenario.leader_lateral)];
        cars.extend(env.traffic.iter().zip(&env.scenario.traffic).map(|(c, s)| car(&c.st, &c.h, s.lateral)));
        cars
    }

    /// Lane `j`'s first follower's front axle and heading `(sin, cos)`.
    fn front(&self, j: usize) -> ((f64, f64), (f64, f64)) {
        let r = &self.rows[0];
        let f = r.vehicle.lane(j);
        let (sin, cos) = (r.trig.0.lane(j), r.trig.1.lane(j));
        ((f.x + r.lf.lane(j) * cos, f.y + r.lf.lane(j) * sin), (sin, cos))
    }

    /// The centre across the road of the lane lane `j`'s first follower's front axle is in (from
    /// the car it tracks: the road's heading there).
    pub(super) fn lane_of_follower(&self, j: usize) -> f64 {
        let env = &self.envs[j];
        let (front, _) = self.front(j);
        let (c, lateral, road) = self.cars_ahead(j)[env.target];
        let me = across_road(lateral, (c.x, c.y), road, front);
        let (width, lanes) = env.p.lanes;
        (me / width).round().clamp(0.0, f64::from(lanes.max(1) - 1)) * width
    }

    /// Lane `j`'s target by [`TargetParams::select`] now, in the lane the follower started in.
    pub(super) fn select(&self, j: usize) -> usize {
        let env = &self.envs[j];
        let (front, heading) = self.front(j);
        let poses: Vec<(Pose<f64>, f64)> = self.cars_ahead(j).iter().map(|&(p, l, _)| (p, l)).collect();
        env.p.target.select(front, heading, env.path_lane, &poses, env.p.leader.lr, env.target)
    }

    /// Lane `j` selects its target at the end of a control period; on a switch, the first
    /// follower's sensors start a new track and its observers restart from its first reading.
    #[cold]
    #[inline(never)]
    pub(super) fn retarget(&mut self, j: usize) {
        if self.envs[j].traffic.is_empty() {
            return;
        }
        let target = self.select(j);
        if target == self.envs[j].target {
            return;
        }
        let env = &mut self.envs[j];
        env.target = target;
        env.switched_at = Some(env.step);
        let vxl = L::splat(if target == 0 { self.lane(j).kinematics().v } else { self.envs[j].traffic[target - 1].v });
        let (leaders, vxl) = self.aim(self.leaders(), vxl);
        let truth = self.measurable(&leaders, 0, vxl).lane(j);
        let env = &mut self.envs[j];
        let first = env.sensors[0].restart_track(&truth);
        let observers = Observers::new(&env.p.observer, &first);
        let row = &mut self.rows[0];
        row.held.set_lane(j, &first);
        row.observers.set_lane(j, &[Channel::of(&observers.dxr), Channel::of(&observers.dyr), Channel::of(&observers.psi_r)]);
    }
}

