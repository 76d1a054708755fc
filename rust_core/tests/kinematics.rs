//! Eq. (5)-(8) against geometry: integrating both cars in the global frame and computing
//! (dxr, dyr, psi_r) geometrically must agree with the relative-kinematics equations. The
//! derivatives of the geometric signals are taken by central finite differences over random
//! states and inputs.

use carfollow_core::model::integrate::rk4;
use carfollow_core::model::pose::Pose;
use carfollow_core::model::relative::{PairMotion, Relative, geometry, rates, second_order};
use carfollow_core::model::vehicle::{self, Canonical, Command, VehicleParams, VehicleState};
use nalgebra::SVector;
use proptest::prelude::*;

/// The leader as a kinematic car with constant acceleration and yaw acceleration:
/// state [X, Y, psi, v, r].
fn leader_at(l0: [f64; 5], a: f64, rdot: f64, t: f64) -> (f64, f64, f64) {
    let f = |_t: f64, x: &SVector<f64, 5>| SVector::<f64, 5>::new(x[3] * x[2].cos(), x[3] * x[2].sin(), x[4], a, rdot);
    let n = 200;
    let dt = t / n as f64;
    let mut x = SVector::<f64, 5>::from(l0);
    for k in 0..n {
        x = rk4(&f, k as f64 * dt, &x, dt);
    }
    (x[0], x[1], x[2])
}

fn follower_at(f0: VehicleState, cmd: Command, p: &VehicleParams, t: f64) -> VehicleState {
    let n = 200;
    let dt = t / n as f64;
    let mut x = f0.to_vector();
    for k in 0..n {
        x = rk4(&|_t, v: &SVector<f64, 6>| vehicle::derivative(&VehicleState::from_vector(v), &cmd, p).to_vector(), k as f64 * dt, &x, dt);
    }
    VehicleState::from_vector(&x)
}

fn rel_at(f0: VehicleState, cmd: Command, l0: [f64; 5], a: f64, rdot: f64, p: &VehicleParams, t: f64) -> Relative {
    let (xl, yl, psil) = leader_at(l0, a, rdot, t);
    geometry(&follower_at(f0, cmd, p, t).pose(), &Pose::new(xl, yl, psil), p)
}

prop_compose! {
    fn case()(
        gap in 5.0..60.0f64, lat in -4.0..4.0f64, psi_l in -3.0..3.0f64, dpsi in -0.3..0.3f64,
        vl in 0.5..35.0f64, al in -4.0..3.0f64, rl in -0.3..0.3f64, rl_dot in -0.5..0.5f64,
        vxs in 5.0..35.0f64, beta in -0.05..0.05f64, rs in -0.3..0.3f64,
        torque in -4500.0..2000.0f64, steering in -0.35..0.35f64,
    ) -> (VehicleState, Command, [f64; 5], f64, f64) {
        let p = VehicleParams::default();
        // Put the leader `gap` ahead and `lat` to the side of the follower, in its own frame.
        let psi_s = psi_l - dpsi;
        let (xl, yl) = (gap * psi_l.cos() - lat * psi_l.sin(), gap * psi_l.sin() + lat * psi_l.cos());
        // Sideslip beta = vy/vx within what linear tires describe.
        let f = VehicleState { x: -p.lf, y: 0.0, psi: psi_s, vx: vxs, vy: beta * vxs, r: rs };
        (f, Command { torque, steering }, [xl, yl, psi_l, vl, rl], al, rl_dot)
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn eq5_to_8_match_finite_differences_of_the_geometry((f, cmd, l0, a, rdot) in case()) {
        let p = VehicleParams::default();
        let h = 1e-3;
        let at = |t: f64| rel_at(f, cmd, l0, a, rdot, &p, t);
        let (m2, m1, z, p1, p2) = (at(-2.0 * h), at(-h), at(0.0), at(h), at(2.0 * h));
        let d1 = |g: fn(&Relative) -> f64| (g(&m2) - 8.0 * g(&m1) + 8.0 * g(&p1) - g(&p2)) / (12.0 * h);
        let d2 = |g: fn(&Relative) -> f64| (-g(&m2) + 16.0 * g(&m1) - 30.0 * g(&z) + 16.0 * g(&p1) - g(&p2)) / (12.0 * h * h);

        let motion = PairMotion { vxl: l0[3], rl: l0[4], vxl_dot: a, rl_dot: rdot, vxs: f.vx, vys: f.vy, rs: f.r, vyl: 0.0 };
        let r = rates(&z, &motion, &p);
        // eq. (5) and psi_r' = rl - rs
        prop_assert!((r.dxr - d1(|x| x.dxr)).abs() < 1e-7, "dxr': eq5 {} vs fd {}", r.dxr, d1(|x| x.dxr));
        prop_assert!((r.dyr - d1(|x| x.dyr)).abs() < 1e-7, "dyr': eq5 {} vs fd {}", r.dyr, d1(|x| x.dyr));
        prop_assert!((r.psi_r - d1(|x| x.psi_r)).abs() < 1e-7, "psi_r': {} vs fd {}", r.psi_r, d1(|x| x.psi_r));

        // eq. (6)-(8)
        let c = Canonical::at(f.vx, f.vy, f.r, &p);
        let so = second_order(&z, &r, &motion, &c, &p);
        let ddx = so.a0 + so.b0 * cmd.torque + so.c0 * cmd.steering;
        let ddy = so.a1 + so.b1 * cmd.torque + so.c1 * cmd.steering;
        let ddpsi = so.ap + so.cp * cmd.steering;
        prop_assert!((ddx - d2(|x| x.dxr)).abs() < 2e-4, "dxr'': eq6 {ddx} vs fd {}", d2(|x| x.dxr));
        prop_assert!((ddy - d2(|x| x.dyr)).abs() < 2e-4, "dyr'': eq6 {ddy} vs fd {}", d2(|x| x.dyr));
        prop_assert!((ddpsi - d2(|x| x.psi_r)).abs() < 2e-4, "psi_r'': eq8 {ddpsi} vs fd {}", d2(|x| x.psi_r));
    }
}

#[test]
fn the_printed_a1_sign_is_caught() {
    // The paper prints "+dxr rl'" in a1; MODEL.md derives "(lr - dxr) rl'". With a yaw
    // acceleration the two differ by 2 dxr rl', which the geometry test above would see.
    let p = VehicleParams::default();
    let z = Relative { dxr: -30.0, dyr: 0.5, psi_r: 0.02 };
    let m = PairMotion { vxl: 15.0, rl: 0.05, vxl_dot: 0.0, rl_dot: 0.2, vxs: 15.0, vys: 0.1, rs: 0.04, vyl: 0.0 };
    let c = Canonical::at(m.vxs, m.vys, m.rs, &p);
    let r = rates(&z, &m, &p);
    let so = second_order(&z, &r, &m, &c, &p);
    let printed = so.a1 - (p.lr - z.dxr) * m.rl_dot + z.dxr * m.rl_dot;
    assert!((so.a1 - printed).abs() > 1.0);
}

#[test]
fn a_point_is_located_on_the_road_whatever_the_curves_between_it_and_the_leader() {
    // Points a known offset off the right lane's centre line (as `road_centre` integrates it
    // forward from the start) are found at that offset and station from the leader as the
    // simulation advances it, hundreds of metres ahead through curves and lane changes, from a
    // guess metres off.
    use carfollow_core::leader::random::RandomScenarioParams;
    use carfollow_core::leader::{LeaderModel, Scenario, ScenarioName};
    use carfollow_core::road::RoadParams;
    let mut turned = 0.0f64;
    for seed in 0..6 {
        let sc = Scenario::build(ScenarioName::Random, &VehicleParams::default(), &RoadParams::default(), &RandomScenarioParams::default(), seed).unwrap();
        let LeaderModel::Scripted(path) = &sc.leader else { panic!("a scripted leader") };
        let (mut leader, mut h, mut t) = (sc.leader_start, path.heading.at(0.0), 0.0);
        while leader.s < 1200.0 {
            (leader, h, _) = path.advance(t, 0.01, &leader, &h);
            t += 0.01;
        }
        let centre = path.road_centre(&sc.leader_start, sc.leader_lateral, 0.0, leader.s, 0.5);
        let road = h.psi - h.psi_lane;
        for (k, offset) in [(1500usize, 2.0), (1800, -1.0), (2100, 4.5), (2390, 0.3)] {
            let [x, y, heading] = centre[k];
            turned = turned.max((heading - road).abs());
            let point = (x - offset * heading.sin(), y + offset * heading.cos());
            let (got, station, along) = path.locate(&leader, sc.leader_lateral, point, k as f64 * 0.5 + 7.0);
            let want = k as f64 * 0.5;
            assert!((got - offset).abs() < 1e-3 && (station - want).abs() < 1e-3 && (along - heading).abs() < 1e-6, "seed {seed} at {want} m: {got} m across at {station} m, {along} rad");
        }
    }
    assert!(turned > 0.05, "the road must turn between the points and the leader: {turned}");
}
