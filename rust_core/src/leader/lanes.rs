//! The leaders of a lane group ([`crate::model::lanes`]) advanced together over a physics step.
//!
//! Over most physics steps a scripted leader stays on one linear piece of its speed profile and
//! either on a straight stretch or inside one heading step; there its step is the same few
//! operations for every lane, on the piece's and the step's parameters (cached per lane when the
//! lane enters them), and those lanes advance together. The others (a knot or a step's end
//! inside the step, a recorded leader) are left to [`crate::leader::LeaderModel::advance`], lane
//! by lane, by the caller. Either way each lane's numbers are [`LeaderPath::advance`]'s, bit
//! for bit: the lane code is its arithmetic, operation by operation.

use std::f64::consts::TAU;

use crate::leader::LeaderState;
use crate::leader::scripted::{HeadingSample, LeaderPath};
use crate::model::lanes::Real;
use crate::model::pose::sin_cos_near;

/// A heading sample in every lane ([`HeadingSample`]'s fields).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Heading<L: Real> {
    psi: L,
    dpsi: L,
    d2psi: L,
    psi_lane: L,
    sin: L,
    cos: L,
    sin_lane: L,
    cos_lane: L,
    u: L,
    su: L,
    cu: L,
}

/// The leaders of `L::LANES` envs: their state and heading, and the pieces of their profiles
/// they are on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderLanes<L: Real> {
    x: L,
    y: L,
    s: L,
    lane_offset: L,
    h: Heading<L>,
    /// The heading samples' step counts (whole numbers).
    index: L,
    /// The speed piece: `va + a (t - ta)` for `lo <= t < hi`.
    lo: L,
    hi: L,
    ta: L,
    va: L,
    a: L,
    /// The heading step the sample is in: start, `1 / length`, delta, the heading and its
    /// lane-change part before it, whether a lane change; where the next step begins.
    start: L,
    inv_len: L,
    delta: L,
    psi0: L,
    lane0: L,
    is_lane: L::Mask,
    next: L,
    /// Lanes whose leader is scripted (the others always advance lane by lane).
    scripted: L::Mask,
}

impl<L: Real> Default for LeaderLanes<L> {
    fn default() -> Self {
        let (zero, one) = (L::splat(0.0), L::splat(1.0));
        let h = Heading { psi: zero, dpsi: zero, d2psi: zero, psi_lane: zero, sin: zero, cos: one, sin_lane: zero, cos_lane: one, u: one, su: zero, cu: one };
        let none = L::mask_from_fn(|_| false);
        #[rustfmt::skip]
        let lanes = Self {
            x: zero, y: zero, s: zero, lane_offset: zero, h, index: zero,
            lo: zero, hi: zero, ta: zero, va: zero, a: zero,
            start: zero, inv_len: zero, delta: zero, psi0: zero, lane0: zero, is_lane: none, next: zero,
            scripted: none,
        };
        lanes
    }
}

/// `sin_cos_near(x, x0, trig)` where `valid`, `trig` elsewhere (whose lanes hold no angle of
/// their own: they must not send every lane to the exact function).
#[cfg_attr(not(debug_assertions), inline(always))]
fn near<L: Real>(x: L, x0: L, trig: (L, L), valid: L::Mask) -> (L, L) {
    sin_cos_near(L::select(valid, x, x0), x0, trig)
}

/// Sets lane `j` of a mask.
#[cfg_attr(not(debug_assertions), inline(always))]
fn set_mask<L: Real>(m: &mut L::Mask, j: usize, v: bool) {
    let old = *m;
    *m = L::mask_from_fn(|k| if k == j { v } else { L::mask_lane(old, k) });
}

impl<L: Real> LeaderLanes<L> {
    /// Lane `j` becomes a leader on `path` (`None`: recorded) at time `t` in state `st` with
    /// heading `h`.
    pub fn set_lane(&mut self, j: usize, path: Option<&LeaderPath>, t: f64, st: &LeaderState, h: &HeadingSample) {
        self.set_state(j, st);
        self.set_heading(j, h);
        set_mask::<L>(&mut self.scripted, j, path.is_some());
        let Some(path) = path else { return };
        self.set_pieces(j, path, t, h, false);
    }

    /// Lane `j`'s state.
    fn set_state(&mut self, j: usize, st: &LeaderState) {
        for (v, x) in [(&mut self.x, st.x), (&mut self.y, st.y), (&mut self.s, st.s), (&mut self.lane_offset, st.lane_offset)] {
            v.set_lane(j, x);
        }
    }

    /// Lane `j`'s heading sample.
    fn set_heading(&mut self, j: usize, h: &HeadingSample) {
        let g = &mut self.h;
        for (v, x) in [
            (&mut g.psi, h.psi),
            (&mut g.dpsi, h.dpsi),
            (&mut g.d2psi, h.d2psi),
            (&mut g.psi_lane, h.psi_lane),
            (&mut g.sin, h.sin),
            (&mut g.cos, h.cos),
            (&mut g.sin_lane, h.sin_lane),
            (&mut g.cos_lane, h.cos_lane),
            (&mut g.u, h.u),
            (&mut g.su, h.su),
            (&mut g.cu, h.cu),
        ] {
            v.set_lane(j, x);
        }
        self.index.set_lane(j, h.index as f64);
    }

    /// Lane `j`, whose leader on `path` left its state here at time `t`, takes up its exact heading
    /// `h` there (the speed piece it is on kept while it lasts).
    pub fn restart_lane(&mut self, j: usize, path: Option<&LeaderPath>, t: f64, st: &LeaderState, h: &HeadingSample) {
        match path {
            Some(path) => {
                self.set_state(j, st);
                self.set_pieces(j, path, t, h, true);
                self.set_heading(j, h);
            }
            None => self.set_lane(j, None, t, st, h),
        }
    }

    /// Lane `j`'s pieces of `path` at time `t` and heading `h`: the speed piece and the heading
    /// step (if `keep`, those it holds while they last: before its heading is set).
    fn set_pieces(&mut self, j: usize, path: &LeaderPath, t: f64, h: &HeadingSample, keep: bool) {
        if !(keep && self.lo.lane(j) <= t && t < self.hi.lane(j)) {
            let (lo, hi, ta, va, a) = path.speed.piece(t);
            for (v, x) in [(&mut self.lo, lo), (&mut self.hi, hi), (&mut self.ta, ta), (&mut self.va, va), (&mut self.a, a)] {
                v.set_lane(j, x);
            }
        }
        if keep && self.index.lane(j) == h.index as f64 && L::mask_lane(self.scripted, j) {
            return;
        }
        let (step, next) = path.heading.step_of(h.index);
        let (start, inv_len, delta, psi0, lane0, lane) = step.unwrap_or((0.0, 0.0, 0.0, 0.0, 0.0, false));
        for (v, x) in [(&mut self.start, start), (&mut self.inv_len, inv_len), (&mut self.delta, delta), (&mut self.psi0, psi0), (&mut self.lane0, lane0), (&mut self.next, next)] {
            v.set_lane(j, x);
        }
        set_mask::<L>(&mut self.is_lane, j, lane);
    }

    /// Lane `j`'s speed and acceleration at time `t`, as [`crate::leader::scripted::SpeedProfile::at`]
    /// gives them, if `t` lies on the piece it holds.
    pub fn speed_at(&self, j: usize, t: f64) -> Option<(f64, f64)> {
        let (lo, hi) = (self.lo.lane(j), self.hi.lane(j));
        if !(L::mask_lane(self.scripted, j) && lo <= t && t < hi) {
            return None;
        }
        let (va, a) = (self.va.lane(j), self.a.lane(j));
        // The profile's ends hold their speed exactly; inside, the piece's line.
        Some(if lo == f64::NEG_INFINITY || hi == f64::INFINITY { (va, 0.0) } else { (va + a * (t - self.ta.lane(j)), a) })
    }

    /// Lane `j`'s state and heading.
    pub fn lane(&self, j: usize) -> (LeaderState, HeadingSample) {
        let st = LeaderState { x: self.x.lane(j), y: self.y.lane(j), s: self.s.lane(j), lane_offset: self.lane_offset.lane(j) };
        let g = &self.h;
        let h = HeadingSample {
            psi: g.psi.lane(j),
            dpsi: g.dpsi.lane(j),
            d2psi: g.d2psi.lane(j),
            psi_lane: g.psi_lane.lane(j),
            sin: g.sin.lane(j),
            cos: g.cos.lane(j),
            sin_lane: g.sin_lane.lane(j),
            cos_lane: g.cos_lane.lane(j),
            index: self.index.lane(j) as usize,
            u: g.u.lane(j),
            su: g.su.lane(j),
            cu: g.cu.lane(j),
        };
        (st, h)
    }

    /// Position `(x, y)` and heading `(psi, sin, cos)` of every lane's leader.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn pose(&self) -> (L, L, L, L, L) {
        (self.x, self.y, self.h.psi, self.h.sin, self.h.cos)
    }

    /// The heading sample at distance `s` inside the cached step, near `b` (where `valid`):
    /// [`crate::leader::scripted::HeadingProfile::at_near`]'s arithmetic.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sample(&self, s: L, b: &Heading<L>, valid: L::Mask) -> Heading<L> {
        let u = (s - self.start) * self.inv_len;
        let (su, cu) = near(L::splat(TAU) * u, L::splat(TAU) * b.u, (b.su, b.cu), valid);
        let dpsi_step = self.delta * (u - su * L::splat(1.0 / TAU));
        let psi = self.psi0 + dpsi_step;
        let psi_lane = L::select(self.is_lane, self.lane0 + dpsi_step, self.lane0);
        let (sin, cos) = near(psi, b.psi, (b.sin, b.cos), valid);
        let zero = L::splat(0.0);
        let straight = !psi_lane.ne(zero);
        let (sl, cl) = near(psi_lane, b.psi_lane, (b.sin_lane, b.cos_lane), valid & !straight);
        Heading {
            psi,
            dpsi: self.delta * self.inv_len * (L::splat(1.0) - cu),
            d2psi: self.delta * self.inv_len * self.inv_len * L::splat(TAU) * su,
            psi_lane,
            sin,
            cos,
            sin_lane: L::select(straight, zero, sl),
            cos_lane: L::select(straight, L::splat(1.0), cl),
            u,
            su,
            cu,
        }
    }

    /// Advances the lanes in `active` from their times `t` by `dt` where they can
    /// ([`LeaderPath::advance`], exactly); returns the speeds at `t + dt` and the active lanes
    /// left to advance lane by lane (their state untouched).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn advance(&mut self, t: L, dt: f64, active: L::Mask) -> (L, L::Mask) {
        let (zero, one) = (L::splat(0.0), L::splat(1.0));
        let t1 = t + L::splat(dt);
        // One linear piece over the step: the distance in closed form.
        let on_piece = self.lo.le(t) & t.lt(self.hi) & t1.le(self.hi);
        let v0 = self.va + self.a * (t - self.ta);
        let v1 = self.va + self.a * (t1 - self.ta);
        let ds = L::splat(0.5) * (v0 + v1) * (t1 - t);
        let still = !ds.ne(zero);
        let s1 = self.s + ds;
        // Straight: the heading holds over the whole step.
        let straight = self.h.u.ge(one) & s1.lt(self.next);
        // Inside one heading step from start to end: Simpson's rule on two samples in it.
        let sm = self.s + L::splat(0.5) * ds;
        let inside = |s: L| self.start.le(s) & s.lt(self.next) & ((s - self.start) * self.inv_len).lt(one);
        let in_step = self.index.ge(one) & self.h.u.lt(one) & inside(sm) & inside(s1);
        let fast = active & self.scripted & on_piece & (still | straight | in_step);
        let moving = fast & !still;
        if L::any(moving & in_step & !straight) {
            let valid = moving & in_step & !straight;
            let h0 = self.h;
            let hm = self.sample(sm, &h0, valid);
            let h1 = self.sample(s1, &hm, valid);
            let w = ds / L::splat(6.0);
            let four = L::splat(4.0);
            let m = valid;
            self.x = L::select(m, self.x + w * (h0.cos + four * hm.cos + h1.cos), self.x);
            self.y = L::select(m, self.y + w * (h0.sin + four * hm.sin + h1.sin), self.y);
            self.lane_offset = L::select(m, self.lane_offset + w * (h0.sin_lane + four * hm.sin_lane + h1.sin_lane), self.lane_offset);
            #[rustfmt::skip]
            let h = Heading {
                psi: L::select(m, h1.psi, h0.psi), dpsi: L::select(m, h1.dpsi, h0.dpsi), d2psi: L::select(m, h1.d2psi, h0.d2psi),
                psi_lane: L::select(m, h1.psi_lane, h0.psi_lane), sin: L::select(m, h1.sin, h0.sin), cos: L::select(m, h1.cos, h0.cos),
                sin_lane: L::select(m, h1.sin_lane, h0.sin_lane), cos_lane: L::select(m, h1.cos_lane, h0.cos_lane),
                u: L::select(m, h1.u, h0.u), su: L::select(m, h1.su, h0.su), cu: L::select(m, h1.cu, h0.cu),
            };
            self.h = h;
        }
        let m = moving & straight;
        self.x = L::select(m, self.x + ds * self.h.cos, self.x);
        self.y = L::select(m, self.y + ds * self.h.sin, self.y);
        self.lane_offset = L::select(m, self.lane_offset + ds * self.h.sin_lane, self.lane_offset);
        self.s = L::select(moving, s1, self.s);
        (v1, active & !fast)
    }
}
