//! Observers: Bartolini's sub-optimal second-order sliding-mode algorithm (paper sec. III),
//! one per measured relative signal `y` in {`psi_r`, `dxr`, `dyr`}, giving its derivative.
//!
//! `yhat' = vhat`, `vhat' = eta`, `e = y - yhat`;
//! `gamma = gamma*` if `(e - e_M/2)(e_M - e) > 0` else 1; `eta = gamma U sign(e - e_M/2)`,
//! with `e_M` the last extremum of `e` (MODEL.md: the printed minus sign diverges).
//! Run at the physics rate: the discrete-time derivative error scales with `U dt`.

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, join};
use crate::model::lanes::Real;
use crate::sensing::sensors::Measurement;

/// Gains of one observer channel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelParams {
    /// `gamma*` in (0, 1].
    pub gamma_star: f64,
    /// `U_max` [unit/s^2]; must exceed `max(M/gamma*, 4M/(3 - gamma*))` for `|y''| <= M`.
    pub gain: f64,
    /// Initial observation error `e(0) = y(0) - yhat(0)` [unit] (the paper's table entry).
    pub initial_error: f64,
    /// The derivative estimate counts as converged while the error bound implied by the last
    /// extremum and the current error, `sqrt(2 U max(|e_M|, |e|))`, is below this [unit/s].
    /// It drops again when the observer loses the sliding mode (`|y''|` beyond what `U`
    /// can follow), so a controller can stop trusting the estimate.
    pub convergence_tol: f64,
}

impl ChannelParams {
    fn validate(&self, prefix: &str) -> Result<()> {
        check(prefix, "gamma_star", self.gamma_star, Interval::open_closed(0.0, 1.0))?;
        check(prefix, "gain", self.gain, Interval::open_closed(0.0, 1e4))?;
        check(prefix, "initial_error", self.initial_error, Interval::closed(-1e3, 1e3))?;
        check(prefix, "convergence_tol", self.convergence_tol, Interval::open_closed(0.0, 1e3))
    }
}

/// One [`ChannelParams`] per observed signal. Defaults: the paper's gains (Tables 2-3) for
/// `dxr` and `dyr`; for `psi_r` the paper prints none and `U = 2 rad/s^2` is MODEL.md's choice.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "ObserverOverrides")]
pub struct ObserverParams {
    /// Longitudinal offset `dxr` [m]: gives `dxr'`.
    pub dxr: ChannelParams,
    /// Lateral offset `dyr` [m]: gives `dyr'`.
    pub dyr: ChannelParams,
    /// Relative heading `psi_r` [rad]: gives `psi_r'` and, with the gyro, `rl`.
    pub psi_r: ChannelParams,
    /// Whether the agent observes the lateral observers' estimates of their signals (two entries
    /// after the configured extras: `dyr` and `psi_r` themselves as the observers track them, the
    /// camera's and stereo heading's readings filtered).
    pub observed: bool,
}

impl Default for ObserverParams {
    fn default() -> Self {
        Self {
            dxr: ChannelParams { gamma_star: 0.75, gain: 15.0, initial_error: 10.0, convergence_tol: 0.1 },
            dyr: ChannelParams { gamma_star: 0.75, gain: 5.0, initial_error: 0.05, convergence_tol: 0.05 },
            psi_r: ChannelParams { gamma_star: 0.75, gain: 2.0, initial_error: 0.01, convergence_tol: 0.01 },
            observed: false,
        }
    }
}

/// What a configuration may say about the observers: any field of any channel, each missing
/// one taking that channel's own default (the channels' defaults differ).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObserverOverrides {
    dxr: Option<ChannelOverrides>,
    dyr: Option<ChannelOverrides>,
    psi_r: Option<ChannelOverrides>,
    #[serde(default, deserialize_with = "crate::error::strict_bool")]
    observed: bool,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ChannelOverrides {
    gamma_star: Option<f64>,
    gain: Option<f64>,
    initial_error: Option<f64>,
    convergence_tol: Option<f64>,
}

impl ChannelOverrides {
    fn over(self, d: ChannelParams) -> ChannelParams {
        ChannelParams {
            gamma_star: self.gamma_star.unwrap_or(d.gamma_star),
            gain: self.gain.unwrap_or(d.gain),
            initial_error: self.initial_error.unwrap_or(d.initial_error),
            convergence_tol: self.convergence_tol.unwrap_or(d.convergence_tol),
        }
    }
}

impl From<ObserverOverrides> for ObserverParams {
    fn from(o: ObserverOverrides) -> Self {
        let d = Self::default();
        Self {
            dxr: o.dxr.unwrap_or_default().over(d.dxr),
            dyr: o.dyr.unwrap_or_default().over(d.dyr),
            psi_r: o.psi_r.unwrap_or_default().over(d.psi_r),
            observed: o.observed,
        }
    }
}

impl ObserverParams {
    /// Checks every channel.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        self.dxr.validate(&join(prefix, "dxr"))?;
        self.dyr.validate(&join(prefix, "dyr"))?;
        self.psi_r.validate(&join(prefix, "psi_r"))
    }
}

/// The sign with `sgn(0) = 0`, as the sliding-mode laws use it.
#[inline]
pub(crate) fn sgn(x: f64) -> f64 {
    Real::sgn(x)
}

/// The sub-optimal algorithm on one signal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SubOptimalObserver {
    params: ChannelParams,
    /// Estimate of the signal.
    pub y_hat: f64,
    /// Estimate of its derivative.
    pub v_hat: f64,
    e_max: f64,
    e_prev: f64,
    de_prev: f64,
    converged: bool,
}

impl SubOptimalObserver {
    /// Starts at `yhat(0) = y0 - e(0)`, `vhat(0) = 0`, `e_M = e(0)`.
    pub fn new(params: ChannelParams, y0: f64) -> Self {
        let e0 = params.initial_error;
        let mut o = Self { params, y_hat: y0 - e0, v_hat: 0.0, e_max: e0, e_prev: e0, de_prev: 0.0, converged: false };
        o.update_converged();
        o
    }

    fn update_converged(&mut self) {
        let tol = self.params.convergence_tol;
        self.converged = 2.0 * self.params.gain * self.e_max.abs().max(self.e_prev.abs()) <= tol * tol;
    }

    /// One step of length `dt` with the measurement `y`; returns the derivative estimate.
    #[inline]
    pub fn update(&mut self, y: f64, dt: f64) -> f64 {
        let g = Gains::of(&self.params);
        let mut c = Channel::<f64>::of(self);
        let v = c.update(&g, y, dt);
        c.write(self);
        v
    }

    /// Whether the derivative estimate is converged now.
    pub fn converged(&self) -> bool {
        self.converged
    }
}

/// One channel's gains in the number type of the physics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains<L = f64> {
    gamma_star: L,
    gain: L,
    /// `convergence_tol^2`.
    tol2: L,
}

impl Gains {
    /// The gains of `p`.
    pub fn of(p: &ChannelParams) -> Self {
        Self { gamma_star: p.gamma_star, gain: p.gain, tol2: p.convergence_tol * p.convergence_tol }
    }
}

impl<L: Real> Gains<L> {
    /// Lane `i` is `gains[i]`.
    pub fn gather(gains: &[Gains]) -> Self {
        Self { gamma_star: L::from_fn(|i| gains[i].gamma_star), gain: L::from_fn(|i| gains[i].gain), tol2: L::from_fn(|i| gains[i].tol2) }
    }
}

/// The state of one observer channel, in the number type of the physics: what
/// [`SubOptimalObserver`] holds besides its gains, one channel per lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Channel<L: Real = f64> {
    y_hat: L,
    v_hat: L,
    e_max: L,
    e_prev: L,
    de_prev: L,
    converged: L::Mask,
}

impl Channel {
    /// The state of `o`.
    pub fn of(o: &SubOptimalObserver) -> Self {
        Self { y_hat: o.y_hat, v_hat: o.v_hat, e_max: o.e_max, e_prev: o.e_prev, de_prev: o.de_prev, converged: o.converged }
    }

    /// Writes the state into `o`.
    pub fn write(&self, o: &mut SubOptimalObserver) {
        (o.y_hat, o.v_hat, o.e_max, o.e_prev, o.de_prev, o.converged) = (self.y_hat, self.v_hat, self.e_max, self.e_prev, self.de_prev, self.converged);
    }
}

impl<L: Real> Channel<L> {
    /// Lane `i`'s state.
    pub fn lane(&self, i: usize) -> Channel {
        Channel { y_hat: self.y_hat.lane(i), v_hat: self.v_hat.lane(i), e_max: self.e_max.lane(i), e_prev: self.e_prev.lane(i), de_prev: self.de_prev.lane(i), converged: L::mask_lane(self.converged, i) }
    }

    /// Lane `i` is `states[i]`.
    pub fn gather(states: &[Channel]) -> Self {
        Self {
            y_hat: L::from_fn(|i| states[i].y_hat),
            v_hat: L::from_fn(|i| states[i].v_hat),
            e_max: L::from_fn(|i| states[i].e_max),
            e_prev: L::from_fn(|i| states[i].e_prev),
            de_prev: L::from_fn(|i| states[i].de_prev),
            converged: L::mask_from_fn(|i| states[i].converged),
        }
    }

    /// The estimate of the signal.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn y_hat(&self) -> L {
        self.y_hat
    }

    /// The derivative estimate.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn v_hat(&self) -> L {
        self.v_hat
    }

    /// Where the derivative estimate is converged.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn converged(&self) -> L::Mask {
        self.converged
    }

    /// Sets lane `i`.
    pub fn set_lane(&mut self, i: usize, c: &Channel) {
        self.y_hat.set_lane(i, c.y_hat);
        self.v_hat.set_lane(i, c.v_hat);
        self.e_max.set_lane(i, c.e_max);
        self.e_prev.set_lane(i, c.e_prev);
        self.de_prev.set_lane(i, c.de_prev);
        let others = self.converged;
        self.converged = L::mask_from_fn(|k| if k == i { c.converged } else { L::mask_lane(others, k) });
    }

    /// One step of length `dt` with the measurement `y` (sec. III's sub-optimal algorithm, the
    /// switching of every lane a mask); returns the derivative estimate.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn update(&mut self, g: &Gains<L>, y: L, dt: f64) -> L {
        let (zero, dt) = (L::splat(0.0), L::splat(dt));
        let e = y - self.y_hat;
        let de = e - self.e_prev;
        // Where the successive differences change sign, the previous sample was an extremum.
        let moved = de.ne(zero);
        let turned = moved & (de * self.de_prev).lt(zero);
        self.e_max = L::select(turned, self.e_prev, self.e_max);
        self.de_prev = L::select(moved, de, self.de_prev);
        self.e_prev = e;
        self.converged = (L::splat(2.0) * g.gain * self.e_max.abs().max(self.e_prev.abs())).le(g.tol2);
        let half = L::splat(0.5) * self.e_max;
        let gamma = L::select(((e - half) * (self.e_max - e)).gt(zero), g.gamma_star, L::splat(1.0));
        let eta = gamma * g.gain * (e - half).sgn();
        // Exact for eta held over the step.
        self.y_hat = self.y_hat + (self.v_hat + L::splat(0.5) * eta * dt) * dt;
        self.v_hat = self.v_hat + eta * dt;
        self.v_hat
    }
}

/// The observers' output: estimates of the unmeasured rates of the pair.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Estimates {
    /// `dxr'` [m/s].
    pub dxr_dot: f64,
    /// `dyr'` [m/s].
    pub dyr_dot: f64,
    /// `psi_r'` [rad/s].
    pub psi_r_dot: f64,
    /// Leader yaw rate `rl = psi_r' + rs` [rad/s] (eq. 15).
    pub yaw_rate_leader: f64,
    /// Leader heading `psi_l = psi_r + psi_s` [rad].
    pub heading_leader: f64,
    /// Convergence of the `dxr`, `dyr`, `psi_r` channels.
    pub converged: [bool; 3],
}

/// The three observers of one follower.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observers {
    /// On `dxr`.
    pub dxr: SubOptimalObserver,
    /// On `dyr`.
    pub dyr: SubOptimalObserver,
    /// On `psi_r`.
    pub psi_r: SubOptimalObserver,
    estimates: Estimates,
}

impl Observers {
    /// Observers started from the first measurement.
    pub fn new(params: &ObserverParams, m: &Measurement) -> Self {
        let mut o = Self {
            dxr: SubOptimalObserver::new(params.dxr, m.dxr),
            dyr: SubOptimalObserver::new(params.dyr, m.dyr),
            psi_r: SubOptimalObserver::new(params.psi_r, m.psi_r),
            estimates: Estimates::default(),
        };
        o.estimates = o.collect(m);
        o
    }

    fn collect(&self, m: &Measurement) -> Estimates {
        Estimates {
            dxr_dot: self.dxr.v_hat,
            dyr_dot: self.dyr.v_hat,
            psi_r_dot: self.psi_r.v_hat,
            yaw_rate_leader: self.psi_r.v_hat + m.rs,
            heading_leader: m.psi_r + m.psi_s,
            converged: [self.dxr.converged(), self.dyr.converged(), self.psi_r.converged()],
        }
    }

    /// One step with a new measurement.
    #[inline]
    pub fn update(&mut self, m: &Measurement, dt: f64) -> Estimates {
        self.dxr.update(m.dxr, dt);
        self.dyr.update(m.dyr, dt);
        self.psi_r.update(m.psi_r, dt);
        self.estimates = self.collect(m);
        self.estimates
    }

    /// The latest estimates.
    pub fn estimates(&self) -> Estimates {
        self.estimates
    }

    /// The observers with their channels' state `channels` and the estimates of measurement `m`.
    pub fn with_state(&self, channels: [Channel; 3], m: &Measurement) -> Self {
        let mut o = *self;
        channels[0].write(&mut o.dxr);
        channels[1].write(&mut o.dyr);
        channels[2].write(&mut o.psi_r);
        o.estimates = o.collect(m);
        o
    }
}

/// The three observers of a follower in each lane, in the number type of the physics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverLanes<L: Real> {
    /// On `dxr`, `dyr`, `psi_r`.
    pub channels: [Channel<L>; 3],
    gains: [Gains<L>; 3],
}

impl<L: Real> ObserverLanes<L> {
    /// Lane `i` is `observers[i]`.
    pub fn gather(observers: &[&Observers]) -> Self {
        let ch = |k: usize| -> Vec<Channel> { observers.iter().map(|o| Channel::of([&o.dxr, &o.dyr, &o.psi_r][k])).collect() };
        let gains = |k: usize| -> Vec<Gains> { observers.iter().map(|o| Gains::of(&[&o.dxr, &o.dyr, &o.psi_r][k].params)).collect() };
        Self {
            channels: [Channel::gather(&ch(0)), Channel::gather(&ch(1)), Channel::gather(&ch(2))],
            gains: [Gains::gather(&gains(0)), Gains::gather(&gains(1)), Gains::gather(&gains(2))],
        }
    }

    /// Lane `i`'s channels.
    pub fn lane(&self, i: usize) -> [Channel; 3] {
        [self.channels[0].lane(i), self.channels[1].lane(i), self.channels[2].lane(i)]
    }

    /// Sets lane `i`'s channels.
    pub fn set_lane(&mut self, i: usize, c: &[Channel; 3]) {
        for (mine, c) in self.channels.iter_mut().zip(c) {
            mine.set_lane(i, c);
        }
    }

    /// One step with new measurements `(dxr, dyr, psi_r)`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn update(&mut self, (dxr, dyr, psi_r): (L, L, L), dt: f64) {
        self.channels[0].update(&self.gains[0], dxr, dt);
        self.channels[1].update(&self.gains[1], dyr, dt);
        self.channels[2].update(&self.gains[2], psi_r, dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs one channel on `y(t)` at 1 kHz for `T` seconds; returns (t, v_hat - y'(t)) pairs.
    fn run(params: ChannelParams, y: impl Fn(f64) -> f64, dy: impl Fn(f64) -> f64, t_end: f64) -> (Vec<(f64, f64)>, SubOptimalObserver) {
        let dt = 1e-3;
        let mut o = SubOptimalObserver::new(params, y(0.0));
        let n = (t_end / dt) as usize;
        let mut out = Vec::with_capacity(n);
        for k in 1..=n {
            let t = k as f64 * dt;
            let v = o.update(y(t), dt);
            out.push((t, v - dy(t)));
        }
        (out, o)
    }

    fn max_err_after(errs: &[(f64, f64)], t0: f64) -> f64 {
        errs.iter().filter(|(t, _)| *t >= t0).map(|(_, e)| e.abs()).fold(0.0, f64::max)
    }

    #[test]
    fn converges_in_finite_time_on_a_ramp_from_the_papers_initial_error() {
        let p = ObserverParams::default().dxr; // e(0) = 10 m, U = 15
        let (errs, o) = run(p, |t| -20.0 + 2.0 * t, |_| 2.0, 8.0);
        // The error reaches a small band in finite time and stays there.
        assert!(max_err_after(&errs, 4.0) < 0.05, "{}", max_err_after(&errs, 4.0));
        assert!(max_err_after(&errs, 0.0) > 5.0, "starts far off (e0 = 10 m)");
        assert!(o.converged());
        // After the sample at t, the state predicts t + dt.
        assert!((o.y_hat - (-20.0 + 2.0 * 8.001)).abs() < 1e-4, "{}", o.y_hat);
    }

    #[test]
    fn tracks_a_sine_with_bounded_second_derivative() {
        // |y''| = 0.5 * 1.5^2 = 1.125 <= M; U = 5 > max(M/0.75, 4M/2.25) = 2.
        let p = ChannelParams { gamma_star: 0.75, gain: 5.0, initial_error: 0.05, convergence_tol: 0.05 };
        let (errs, _) = run(p, |t| 0.5 * (1.5 * t).sin(), |t| 0.75 * (1.5 * t).cos(), 20.0);
        let late = max_err_after(&errs, 3.0);
        assert!(late < 0.02, "derivative error after 3 s: {late}");
        // Discrete chattering scales with U dt (here 5e-3).
        assert!(late > 1e-4);
    }

    #[test]
    fn convergence_flag_waits_for_the_error_to_contract() {
        let p = ObserverParams::default().dxr;
        let dt = 1e-3;
        let mut o = SubOptimalObserver::new(p, 0.0);
        assert!(!o.converged());
        let mut t_conv = None;
        for k in 1..=6000 {
            o.update(0.0, dt);
            if o.converged() && t_conv.is_none() {
                t_conv = Some(k as f64 * dt);
            }
        }
        let t = t_conv.expect("converges");
        assert!(t > 1.0 && t < 5.0, "converged at {t}");
        assert!(o.converged(), "and stays converged on a signal it can follow");
        // A jump it cannot follow drops the flag until the observer slides again.
        o.update(1.0, dt);
        assert!(!o.converged());
        for _ in 0..6000 {
            o.update(1.0, dt);
        }
        assert!(o.converged());
        // A zero initial error counts as converged from the start.
        let o = SubOptimalObserver::new(ChannelParams { initial_error: 0.0, ..p }, 3.0);
        assert!(o.converged());
    }

    #[test]
    fn a_step_in_the_signal_is_caught_from_either_side() {
        // The sign of eta (MODEL.md: the printed minus diverges) must pull the estimate toward
        // the measurement whatever the sign of the initial error.
        for e0 in [0.05, -0.05] {
            let p = ChannelParams { initial_error: e0, ..ObserverParams::default().dyr };
            let (errs, o) = run(p, |_| 1.0, |_| 0.0, 5.0);
            assert!(max_err_after(&errs, 3.0) < 0.01);
            assert!((o.y_hat - 1.0).abs() < 1e-4);
        }
        let p = ObserverParams::default().dyr;
        let (errs, _) = run(p, |_| 1.0, |_| 0.0, 5.0);
        assert!(max_err_after(&errs, 3.0) < 0.01);
    }

    #[test]
    fn a_partial_override_keeps_the_channels_own_defaults() {
        let p: ObserverParams = serde_json::from_str(r#"{"psi_r": {"convergence_tol": 0.02}}"#).unwrap();
        let d = ObserverParams::default();
        assert_eq!(p.psi_r, ChannelParams { convergence_tol: 0.02, ..d.psi_r });
        assert_eq!((p.dxr, p.dyr), (d.dxr, d.dyr));
        let e = serde_json::from_str::<ObserverParams>(r#"{"dyr": {"gian": 1}}"#).unwrap_err().to_string();
        assert!(e.contains("unknown field `gian`"), "{e}");
    }

    #[test]
    fn validation() {
        let d = ObserverParams::default();
        let p = ObserverParams { dyr: ChannelParams { gamma_star: 1.5, ..d.dyr }, ..d };
        let msg = p.validate("observer").unwrap_err().to_string();
        assert!(msg.contains("observer.dyr.gamma_star = 1.5") && msg.contains("(0, 1]"), "{msg}");
    }
}
