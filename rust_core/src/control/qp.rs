//! The quadratic program of a linear time-varying MPC, condensed onto its inputs and solved with
//! Clarabel (an interior-point solver in pure Rust).
//!
//! The plant is linearised about a nominal trajectory `X̄_0 = x0, X̄_1, …, X̄_N` under nominal
//! inputs `Ū_0, …, Ū_{N-1}`: the deviation `D_k = X_k − X̄_k` obeys
//! `D_{k+1} = A_k D_k + B_k (U_k − Ū_k)`, `D_0 = 0`. Unrolled, every predicted state is affine in
//! the stacked inputs, `X_k = X̄_k + M_k z + e_k` with `M_0 = 0`, `e_0 = 0`,
//! `M_{k+1} = A_k M_k + B_k S_k` (`S_k` picks `U_k` out of `z`) and `e_{k+1} = A_k e_k − B_k Ū_k`,
//! so the states leave the problem and only `z = [U_0 … U_{N−1}, s]` remains (`s` ≥ 0 the slack of
//! the soft state constraints).
//!
//! Cost: `Σ_{k=1..N} τ_{k−1} (C X_k + d)ᵀ Q (C X_k + d) + Σ_{k=0..N−1} τ_k U_kᵀ R U_k
//! + Σ_k (U_k − U_{k−1})ᵀ R_Δ (U_k − U_{k−1}) / τ_k + ρ₂ s² + ρ₁ s` (weights diagonal; `τ_k` the
//! length of interval `k`, so that the sums approximate integrals over a non-uniform grid and
//! `U_{−1}` is the input applied last). Constraints: boxes on every `U_k`, on its rate
//! `|U_k − U_{k−1}| ≤ rate τ_k`, and soft linear state constraints `g·X_k ≤ h + s`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

/// One soft state constraint `g·X_k ≤ h + s` at step `k` (1..=N).
#[derive(Debug, Clone)]
pub struct SoftRow {
    /// The step it holds at.
    pub k: usize,
    /// Its row over the state.
    pub g: DVector<f64>,
    /// Its bound.
    pub h: f64,
}

/// A linearised horizon and what is asked of it.
#[derive(Debug, Clone)]
pub struct Problem {
    /// Interval lengths `τ_k` [s], one per step.
    pub tau: Vec<f64>,
    /// The nominal states `X̄_0 … X̄_N`.
    pub nominal: Vec<DVector<f64>>,
    /// The nominal inputs `Ū_0 … Ū_{N−1}`.
    pub nominal_inputs: Vec<DVector<f64>>,
    /// The discrete `A_k`.
    pub a: Vec<DMatrix<f64>>,
    /// The discrete `B_k`.
    pub b: Vec<DMatrix<f64>>,
    /// Outputs `y = C X + d` that the cost drives to zero.
    pub c: DMatrix<f64>,
    /// Offsets of the outputs.
    pub d: DVector<f64>,
    /// Weights of the outputs (diagonal of `Q`).
    pub q: DVector<f64>,
    /// Weights of the inputs (diagonal of `R`).
    pub r: DVector<f64>,
    /// Weights of the inputs' rates (diagonal of `R_Δ`).
    pub r_rate: DVector<f64>,
    /// The input applied last, `U_{−1}`.
    pub last_input: DVector<f64>,
    /// Lower and upper bounds of each input at each step.
    pub bounds: Vec<(DVector<f64>, DVector<f64>)>,
    /// Largest rate of each input [unit/s].
    pub rate_max: DVector<f64>,
    /// The soft state constraints.
    pub soft: Vec<SoftRow>,
    /// Quadratic and linear weights of the slack `(ρ₂, ρ₁)`.
    pub slack_weights: (f64, f64),
}

/// The solution: the planned inputs, the slack and the predicted states.
#[derive(Debug, Clone)]
pub struct Plan {
    /// `U_0 … U_{N−1}`.
    pub inputs: Vec<DVector<f64>>,
    /// The slack of the soft constraints (0 when they all hold).
    pub slack: f64,
    /// The predicted `X_1 … X_N` under the plan (linearised model).
    pub states: Vec<DVector<f64>>,
}

/// Why a QP gave no plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotSolved(pub SolverStatus);

/// A sparse matrix being built from `(row, column, value)` entries (duplicates add up).
#[derive(Default)]
struct Triplets(Vec<(usize, usize, f64)>);

impl Triplets {
    fn add(&mut self, i: usize, j: usize, v: f64) {
        if v != 0.0 {
            self.0.push((i, j, v));
        }
    }

    /// As Clarabel's compressed sparse columns, `rows x cols`.
    fn csc(mut self, rows: usize, cols: usize) -> CscMatrix<f64> {
        self.0.sort_unstable_by_key(|&(i, j, _)| (j, i));
        let (mut colptr, mut rowval, mut nzval) = (vec![0; cols + 1], Vec::<usize>::new(), Vec::<f64>::new());
        let mut last = None;
        for (i, j, v) in self.0 {
            if last == Some((i, j)) {
                *nzval.last_mut().expect("an entry before") += v;
            } else {
                rowval.push(i);
                nzval.push(v);
                colptr[j + 1] += 1;
                last = Some((i, j));
            }
        }
        for j in 0..cols {
            colptr[j + 1] += colptr[j];
        }
        CscMatrix::new(rows, cols, colptr, rowval, nzval)
    }
}

impl Problem {
    /// Number of steps `N`.
    pub fn horizon(&self) -> usize {
        self.tau.len()
    }

    /// Forms the QP and solves it. It is posed sparse, the deviations `D_1 … D_N` kept as
    /// variables tied by the dynamics as equality constraints: `z = [U_0 … U_{N−1}, D_1 … D_N, s]`.
    /// Eliminating them (the condensed form of the module's notes) gives the same optimum, but
    /// dense blocks whose factorisation costs several times more at these sizes.
    pub fn solve(&self) -> Result<Plan, NotSolved> {
        let (nn, m, n) = (self.horizon(), self.last_input.len(), self.nominal[0].len());
        let (u0, d0) = (0, m * nn);
        let slack = d0 + n * nn;
        let nz = slack + 1;
        let (u, dk) = (|k: usize, i: usize| u0 + m * k + i, |k: usize, i: usize| d0 + n * (k - 1) + i);

        // Cost ½ zᵀ P z + pᵀ z: P's upper triangle.
        let mut p = Triplets::default();
        let mut lin = vec![0.0; nz];
        let ctqc = self.c.transpose() * DMatrix::from_diagonal(&self.q) * &self.c;
        for k in 1..=nn {
            let w = 2.0 * self.tau[k - 1];
            let y0 = &self.c * &self.nominal[k] + &self.d;
            let g = self.c.transpose() * self.q.component_mul(&y0);
            for j in 0..n {
                for i in 0..=j {
                    p.add(dk(k, i), dk(k, j), w * ctqc[(i, j)]);
                }
                lin[dk(k, j)] += w * g[j];
            }
        }
        for k in 0..nn {
            for i in 0..m {
                let rd = self.r_rate[i] / self.tau[k];
                p.add(u(k, i), u(k, i), 2.0 * (self.tau[k] * self.r[i] + rd));
                if k > 0 {
                    p.add(u(k - 1, i), u(k - 1, i), 2.0 * rd);
                    p.add(u(k - 1, i), u(k, i), -2.0 * rd);
                } else {
                    lin[u(k, i)] -= 2.0 * rd * self.last_input[i];
                }
            }
        }
        p.add(slack, slack, 2.0 * self.slack_weights.0);
        lin[slack] += self.slack_weights.1;

        // Equalities first (Clarabel's zero cone): D_{k+1} − A_k D_k − B_k U_k = −B_k Ū_k.
        let mut a = Triplets::default();
        let mut b = Vec::new();
        for k in 0..nn {
            let rhs = -(&self.b[k] * &self.nominal_inputs[k]);
            for r in 0..n {
                let row = b.len();
                a.add(row, dk(k + 1, r), 1.0);
                if k > 0 {
                    for j in 0..n {
                        a.add(row, dk(k, j), -self.a[k][(r, j)]);
                    }
                }
                for i in 0..m {
                    a.add(row, u(k, i), -self.b[k][(r, i)]);
                }
                b.push(rhs[r]);
            }
        }
        let equalities = b.len();
        // Inequalities A z ≤ b (the nonnegative cone on b − A z); infinite bounds give no row
        // (a huge one would ruin the solver's scaling).
        let mut row_le = |a: &mut Triplets, entries: &[(usize, f64)], bound: f64| {
            let row = b.len();
            for &(j, v) in entries {
                a.add(row, j, v);
            }
            b.push(bound);
        };
        for k in 0..nn {
            let (lo, hi) = &self.bounds[k];
            for i in 0..m {
                let step = self.rate_max[i] * self.tau[k];
                for (sign, bound) in [(1.0, hi[i]), (-1.0, -lo[i])] {
                    if bound.is_finite() {
                        row_le(&mut a, &[(u(k, i), sign)], bound);
                    }
                    // sign (U_k − U_{k−1}) ≤ rate τ_k
                    if step.is_finite() {
                        if k > 0 {
                            row_le(&mut a, &[(u(k, i), sign), (u(k - 1, i), -sign)], step);
                        } else {
                            row_le(&mut a, &[(u(k, i), sign)], step + sign * self.last_input[i]);
                        }
                    }
                }
            }
        }
        for s in &self.soft {
            let mut entries: Vec<(usize, f64)> = (0..n).map(|j| (dk(s.k, j), s.g[j])).collect();
            entries.push((slack, -1.0));
            row_le(&mut a, &entries, s.h - s.g.dot(&self.nominal[s.k]));
        }
        row_le(&mut a, &[(slack, -1.0)], 0.0);
        let rows = b.len();

        // Tolerances of 1e-6 (Clarabel's default is 1e-8): a command is applied for 10 ms and
        // re-planned; the last digits of the optimum do not change what the car does.
        let settings = DefaultSettings {
            verbose: false,
            max_iter: 100,
            tol_gap_abs: 1e-6,
            tol_gap_rel: 1e-6,
            tol_feas: 1e-6,
            tol_ktratio: 1e-5,
            iterative_refinement_max_iter: 2,
            ..DefaultSettings::default()
        };
        let cones = [SupportedConeT::ZeroConeT(equalities), SupportedConeT::NonnegativeConeT(rows - equalities)];
        let mut solver = DefaultSolver::new(&p.csc(nz, nz), &lin, &a.csc(rows, nz), &b, &cones, settings).map_err(|_| NotSolved(SolverStatus::NumericalError))?;
        solver.solve();
        let status = solver.solution.status;
        let x = &solver.solution.x;
        if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) || x.iter().any(|v| !v.is_finite()) {
            return Err(NotSolved(status));
        }
        let inputs = (0..nn).map(|k| DVector::from_column_slice(&x[u(k, 0)..u(k, 0) + m])).collect();
        let states = (1..=nn).map(|k| &self.nominal[k] + DVector::from_column_slice(&x[dk(k, 0)..dk(k, 0) + n])).collect();
        Ok(Plan { inputs, slack: x[slack].max(0.0), states })
    }
}

/// The zero-order-hold discretisation over `tau` of `x' = J_x x + J_u u + f`: `(A, B, w)` with
/// `x(tau) = A x(0) + B u + w`, from the exponential of the augmented matrix
/// `[[J_x, J_u, f], [0, 0, 0]] tau` (exact for the affine model, stable for any `tau`). `None`
/// if an entry is not finite.
pub fn zero_order_hold(jx: &DMatrix<f64>, ju: &DMatrix<f64>, f: &DVector<f64>, tau: f64) -> Option<(DMatrix<f64>, DMatrix<f64>, DVector<f64>)> {
    let (n, m) = (jx.nrows(), ju.ncols());
    let mut aug = DMatrix::<f64>::zeros(n + m + 1, n + m + 1);
    aug.view_mut((0, 0), (n, n)).copy_from(&(jx * tau));
    aug.view_mut((0, n), (n, m)).copy_from(&(ju * tau));
    aug.view_mut((0, n + m), (n, 1)).copy_from(&(f * tau));
    // nalgebra's exponential does not return on non-finite input.
    if aug.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let e = aug.exp();
    Some((e.view((0, 0), (n, n)).into_owned(), e.view((0, n), (n, m)).into_owned(), e.view((0, n + m), (n, 1)).column(0).into_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A double integrator `(position, speed)` driven by acceleration, sampled every `dt`.
    fn double_integrator(dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let (a, b, _) = zero_order_hold(&DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]), &DMatrix::from_row_slice(2, 1, &[0.0, 1.0]), &DVector::zeros(2), dt).unwrap();
        (a, b)
    }

    fn problem(x0: [f64; 2], n: usize, dt: f64, bound: f64) -> Problem {
        let (a, b) = double_integrator(dt);
        let zero = DVector::zeros(1);
        Problem {
            tau: vec![dt; n],
            nominal: vec![DVector::zeros(2); n + 1].into_iter().enumerate().map(|(k, v)| if k == 0 { DVector::from_column_slice(&x0) } else { v }).collect(),
            nominal_inputs: vec![zero.clone(); n],
            a: vec![a.clone(); n],
            b: vec![b.clone(); n],
            c: DMatrix::identity(2, 2),
            d: DVector::zeros(2),
            q: DVector::from_column_slice(&[1.0, 0.5]),
            r: DVector::from_column_slice(&[0.2]),
            r_rate: zero.clone(),
            last_input: zero,
            bounds: vec![(DVector::from_element(1, -bound), DVector::from_element(1, bound)); n],
            rate_max: DVector::from_element(1, f64::INFINITY),
            soft: vec![],
            slack_weights: (1e3, 1e4),
        }
        .with_consistent_nominal()
    }

    impl Problem {
        /// The nominal trajectory of the linear model under the nominal inputs.
        fn with_consistent_nominal(mut self) -> Self {
            for k in 0..self.horizon() {
                self.nominal[k + 1] = &self.a[k] * &self.nominal[k] + &self.b[k] * &self.nominal_inputs[k];
            }
            self
        }
    }

    #[test]
    fn an_unconstrained_long_horizon_is_the_lqr_gain() {
        let dt = 0.1;
        let (a, b) = double_integrator(dt);
        // The infinite-horizon LQR of Σ dt (xᵀQx + uᵀRu): iterate the Riccati equation.
        let (q, r) = (DMatrix::from_diagonal(&DVector::from_column_slice(&[dt, 0.5 * dt])), 0.2 * dt);
        let mut pk = q.clone();
        for _ in 0..5000 {
            let s = r + (b.transpose() * &pk * &b)[(0, 0)];
            let k = (b.transpose() * &pk * &a) / s;
            pk = &q + a.transpose() * &pk * &a - (a.transpose() * &pk * &b) * &k;
        }
        let s = r + (b.transpose() * &pk * &b)[(0, 0)];
        let gain = (b.transpose() * &pk * &a) / s;
        for x0 in [[-3.0, 0.5], [2.0, -1.0], [0.1, 0.0]] {
            let plan = problem(x0, 300, dt, f64::INFINITY).solve().unwrap();
            let lqr = -(&gain * DVector::from_column_slice(&x0))[0];
            assert!((plan.inputs[0][0] - lqr).abs() < 1e-5 * (1.0 + lqr.abs()), "x0 {x0:?}: MPC {} LQR {lqr}", plan.inputs[0][0]);
        }
    }

    #[test]
    fn active_bounds_and_soft_constraints_hold() {
        // Far from the origin, the unconstrained answer would exceed the bound: it saturates.
        let plan = problem([-50.0, 0.0], 40, 0.1, 1.0).solve().unwrap();
        assert!((plan.inputs[0][0] - 1.0).abs() < 1e-6, "{}", plan.inputs[0][0]);
        assert!(plan.inputs.iter().all(|u| u[0].abs() <= 1.0 + 1e-7));
        // Keep the position below -20 throughout: the plan stops short of the origin.
        let mut p = problem([-50.0, 0.0], 40, 0.1, 1.0);
        p.soft = (1..=40).map(|k| SoftRow { k, g: DVector::from_column_slice(&[1.0, 0.0]), h: -20.0 }).collect();
        let plan = p.solve().unwrap();
        assert!(plan.slack < 1e-6, "feasible: no slack, got {}", plan.slack);
        assert!(plan.states.iter().all(|x| x[0] <= -20.0 + 1e-6), "{:?}", plan.states.iter().map(|x| x[0]).fold(f64::MIN, f64::max));
        // A constraint that cannot hold (already violated at the start) is softened, not failed.
        p.soft = vec![SoftRow { k: 1, g: DVector::from_column_slice(&[1.0, 0.0]), h: -60.0 }];
        let plan = p.solve().unwrap();
        assert!(plan.slack > 9.0, "{}", plan.slack);
    }

    #[test]
    fn the_hold_is_exact_for_a_double_integrator_with_drift() {
        // x'' = u + g: over tau, x gains v tau + (u + g) tau²/2 and v gains (u + g) tau.
        let (a, b, w) = zero_order_hold(&DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]), &DMatrix::from_row_slice(2, 1, &[0.0, 1.0]), &DVector::from_column_slice(&[0.0, -9.81]), 0.5).unwrap();
        let x = &a * DVector::from_column_slice(&[1.0, 2.0]) + &b * DVector::from_element(1, 3.0) + w;
        assert!((x[0] - (1.0 + 2.0 * 0.5 + (3.0 - 9.81) * 0.125)).abs() < 1e-12 && (x[1] - (2.0 + (3.0 - 9.81) * 0.5)).abs() < 1e-12, "{x:?}");
        assert!(zero_order_hold(&DMatrix::from_element(2, 2, f64::NAN), &DMatrix::zeros(2, 1), &DVector::zeros(2), 0.1).is_none());
    }

    #[test]
    fn rate_limits_bind_from_the_last_input() {
        let mut p = problem([-50.0, 0.0], 20, 0.1, 1.0);
        p.rate_max = DVector::from_element(1, 2.0);
        p.last_input = DVector::from_element(1, -0.5);
        let plan = p.solve().unwrap();
        // From -0.5 at most 0.2 per step: -0.3, -0.1, 0.1, ...
        assert!((plan.inputs[0][0] + 0.3).abs() < 1e-6, "{}", plan.inputs[0][0]);
        for w in plan.inputs.windows(2) {
            assert!((w[1][0] - w[0][0]).abs() <= 0.2 + 1e-7);
        }
    }
}
