//! The controllers as Python classes acting on batches of observations: the reference
//! sliding-mode controller, the classical baselines, the MPC and the safety filter. Each is stateless itself; a
//! stateful controller's per-env state travels in an array the caller keeps.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use rayon::prelude::*;

use super::errors::{self, IntoPy};
use super::{CoreBatch, CoreEnv, config_from, contiguous, from_python, valid_config_from};
use crate::batch::plan::{Planner, PlannerParams};
use crate::control::mpc::{MPC_STATE_LEN, Mpc, MpcParams, MpcState};
use crate::control::safety::SafetyParams;
use crate::control::smc::{CONTROLLER_STATE_LEN, ControllerState, ControllerTrace, SlidingModeController};
use crate::error::Error;
use crate::task::action::{action_to_command, command_to_action};
use crate::task::config::Config;
use crate::task::observation::{self, OBS_MAX, ObservationMode};

/// The validated configuration of a controller that acts on the `"estimated"` observation
/// (`who` names it in the error otherwise).
fn estimated_config(config: Option<&Bound<'_, PyAny>>, who: &str) -> PyResult<Config> {
    let cfg = valid_config_from(config)?;
    if cfg.observation != ObservationMode::Estimated {
        return Err(errors::to_py(crate::error::inconsistent("", "observation", format!("{who} acts on the \"estimated\" observation, not {:?}", cfg.observation))));
    }
    Ok(cfg)
}

/// A parameter section `what` from `params` (`None` or Python's `None`: its defaults).
fn section<T: serde::de::DeserializeOwned + Default>(params: Option<&Bound<'_, PyAny>>, what: &str) -> PyResult<T> {
    Ok(params.filter(|p| !p.is_none()).map(|p| from_python::<T>(p, what)).transpose()?.unwrap_or_default())
}

/// Checks a stateful controller's arrays: `n` observation rows of `OBS_MAX` columns, an
/// `(n, width)` state and `n` episode starts.
fn check_rows(obs: &PyReadonlyArray2<'_, f32>, state: &Bound<'_, PyArray2<f64>>, episode_start: &PyReadonlyArray1<'_, bool>, width: usize) -> PyResult<()> {
    let n = obs.shape()[0];
    for (field, got, expected) in [("observation columns", obs.shape()[1], OBS_MAX), ("state rows", state.shape()[0], n), ("state columns", state.shape()[1], width), ("episode_start", episode_start.len(), n)] {
        if got != expected {
            return Err(errors::to_py(Error::Shape { field: field.into(), got, expected }));
        }
    }
    Ok(())
}

/// The reference sliding-mode controller acting on batches of `"estimated"` observations.
/// Stateless itself: the per-env controller state travels in an `(n, CONTROLLER_STATE_LEN)`
/// float64 array.
#[pyclass(module = "carfollow._core")]
pub(crate) struct ReferenceController {
    cfg: Config,
    template: SlidingModeController,
}

#[pymethods]
impl ReferenceController {
    #[new]
    #[pyo3(signature = (config = None))]
    fn new(config: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let cfg = estimated_config(config, "the reference controller")?;
        let template = SlidingModeController::from_valid(cfg.controller, cfg.spacing, cfg.controller_vehicle(), cfg.timing.control_dt());
        Ok(Self { cfg, template })
    }

    /// Actions `(n, 2)` float32 for observations `(n, obs_len)` float32; updates `state`
    /// `(n, CONTROLLER_STATE_LEN)` in place, first resetting the rows where `episode_start` is
    /// set. If `trace` (an `(n, len(TRACE_FIELDS))` float64 array) is given, it receives the
    /// controller's internal signals, in `TRACE_FIELDS` order.
    #[pyo3(signature = (obs, state, episode_start, trace = None))]
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        state: &Bound<'py, PyArray2<f64>>,
        episode_start: PyReadonlyArray1<'py, bool>,
        trace: Option<&Bound<'py, PyArray2<f64>>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let n = obs.shape()[0];
        let d = obs.shape()[1];
        check_rows(&obs, state, &episode_start, CONTROLLER_STATE_LEN)?;
        let o = contiguous(&obs, "obs")?;
        let starts = contiguous(&episode_start, "episode_start")?;
        let k_tr = ControllerTrace::NAMES.len();
        if let Some(tr) = trace
            && (tr.shape() != [n, k_tr] || !tr.is_c_contiguous())
        {
            return Err(errors::shape(format!("trace must be a C-contiguous ({n}, {k_tr}) array")));
        }
        let mut st = state.readwrite();
        let st = st.as_slice_mut().map_err(|_| errors::shape("state must be a C-contiguous array".into()))?;
        let mut tr = trace.map(|t| t.readwrite());
        let mut actions = vec![0f32; 2 * n];
        for i in 0..n {
            let input = observation::decode_estimated(&o[i * d..(i + 1) * d], self.cfg.observation).py()?;
            let mut ctl = self.template;
            let k = CONTROLLER_STATE_LEN;
            let row = &mut st[k * i..k * (i + 1)];
            if !starts[i] {
                ctl.set_state(ControllerState::from_array(row.try_into().expect("row length")));
            }
            let a = command_to_action(ctl.step(&input), &self.cfg.vehicle);
            row.copy_from_slice(&ctl.state().to_array());
            if let Some(tr) = tr.as_mut() {
                let out = tr.as_slice_mut().expect("checked contiguous");
                out[k_tr * i..k_tr * (i + 1)].copy_from_slice(&ctl.trace().values());
            }
            actions[2 * i] = a[0] as f32;
            actions[2 * i + 1] = a[1] as f32;
        }
        PyArray1::from_vec(py, actions).reshape([n, 2])
    }
}

/// A classical baseline (`"idm"` or `"pd"`, both with pure-pursuit steering) acting on the
/// sensor entries of any observation mode. Stateless.
#[pyclass(module = "carfollow._core")]
pub(crate) struct ClassicalController {
    cfg: Config,
    ctl: crate::control::classical::ClassicalController,
}

#[pymethods]
impl ClassicalController {
    #[new]
    #[pyo3(signature = (kind, config = None, params = None))]
    fn new(kind: &str, config: Option<&Bound<'_, PyAny>>, params: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        use crate::control::classical::{HeadwayPdParams, IdmParams, Longitudinal};
        let cfg = config_from(config)?;
        let law = match kind {
            "idm" => Longitudinal::Idm(section::<IdmParams>(params, "idm")?),
            "pd" => Longitudinal::HeadwayPd(section::<HeadwayPdParams>(params, "pd")?, cfg.spacing),
            _ => return Err(errors::to_py(crate::error::inconsistent("", "kind", format!("unknown baseline {kind:?}; allowed: idm, pd")))),
        };
        law.validate().py()?;
        Ok(Self { ctl: crate::control::classical::ClassicalController::from_valid(law, &cfg.controller_vehicle()), cfg })
    }

    /// Actions `(n, 2)` float32 for observations `(n, obs_len)` float32.
    fn act<'py>(&self, py: Python<'py>, obs: PyReadonlyArray2<'py, f32>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (n, d) = (obs.shape()[0], obs.shape()[1]);
        let o = contiguous(&obs, "obs")?;
        let mut actions = vec![0f32; 2 * n];
        for i in 0..n {
            let m = observation::decode_measurement(&o[i * d..(i + 1) * d], self.cfg.observation).py()?;
            let a = command_to_action(self.ctl.step(&m), &self.cfg.vehicle);
            actions[2 * i] = a[0] as f32;
            actions[2 * i + 1] = a[1] as f32;
        }
        PyArray1::from_vec(py, actions).reshape([n, 2])
    }
}

/// The linear time-varying MPC ([`crate::control::mpc`]) acting on batches of `"estimated"`
/// observations, the rows solved in parallel with the GIL released. Its per-env state (the last
/// inputs, the lagged acceleration it estimates) travels in an `(n, MPC_STATE_LEN)` float64
/// array.
#[pyclass(module = "carfollow._core")]
pub(crate) struct MpcController {
    cfg: Config,
    mpc: Mpc,
}

#[pymethods]
impl MpcController {
    #[new]
    #[pyo3(signature = (config = None, params = None))]
    fn new(config: Option<&Bound<'_, PyAny>>, params: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let cfg = estimated_config(config, "the MPC")?;
        let params: MpcParams = section(params, "mpc")?;
        let mpc = Mpc::new(params, cfg.controller, cfg.spacing, &cfg.controller_vehicle(), cfg.timing.control_dt()).py()?;
        Ok(Self { cfg, mpc })
    }

    /// The effective MPC parameters.
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        super::to_python(py, self.mpc.params())
    }

    /// Actions `(n, 2)` float32 for observations `(n, obs_len)` float32; updates `state`
    /// `(n, MPC_STATE_LEN)` in place, first resetting the rows where `episode_start` is set. If
    /// `stats` (an `(n, 3)` float64 array) is given, it receives per row the solve's wall time
    /// [s], whether the QP was solved (1.0), the fallback braked (0.0) or the plan was held
    /// between solves (-1.0, `every`), and the slack of the gap constraints [m].
    #[pyo3(signature = (obs, state, episode_start, stats = None))]
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        state: &Bound<'py, PyArray2<f64>>,
        episode_start: PyReadonlyArray1<'py, bool>,
        stats: Option<&Bound<'py, PyArray2<f64>>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (n, d) = (obs.shape()[0], obs.shape()[1]);
        check_rows(&obs, state, &episode_start, MPC_STATE_LEN)?;
        if let Some(s) = stats
            && (s.shape() != [n, 3] || !s.is_c_contiguous())
        {
            return Err(errors::shape(format!("stats must be a C-contiguous ({n}, 3) array")));
        }
        let o = contiguous(&obs, "obs")?;
        let starts = contiguous(&episode_start, "episode_start")?;
        let inputs = (0..n).map(|i| observation::decode_estimated(&o[i * d..(i + 1) * d], self.cfg.observation)).collect::<crate::error::Result<Vec<_>>>().py()?;
        let mut st = state.readwrite();
        let st = st.as_slice_mut().map_err(|_| errors::shape("state must be a C-contiguous array".into()))?;
        if let Some((i, v)) = st.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!("state[{}, {}] must be finite, got {v}", i / MPC_STATE_LEN, i % MPC_STATE_LEN)));
        }
        let mut actions = vec![0f32; 2 * n];
        let mut out = vec![0f64; 3 * n];
        let (mpc, vehicle) = (&self.mpc, &self.cfg.vehicle);
        py.detach(|| {
            st.par_chunks_mut(MPC_STATE_LEN)
                .zip(actions.par_chunks_mut(2))
                .zip(out.par_chunks_mut(3))
                .enumerate()
                .for_each(|(i, ((row, a), s))| {
                    let last = if starts[i] { MpcState::default() } else { MpcState::from_array(row.try_into().expect("row length")) };
                    let clock = std::time::Instant::now();
                    let step = mpc.step(&inputs[i], last);
                    s.copy_from_slice(&[clock.elapsed().as_secs_f64(), step.solved.map_or(-1.0, |ok| f64::from(u8::from(ok))), step.slack]);
                    let act = command_to_action(step.command, vehicle);
                    a.copy_from_slice(&[act[0] as f32, act[1] as f32]);
                    row.copy_from_slice(&step.state.to_array());
                });
        });
        if let Some(s) = stats {
            s.readwrite().as_slice_mut().expect("checked contiguous").copy_from_slice(&out);
        }
        PyArray1::from_vec(py, actions).reshape([n, 2])
    }
}

/// The control-barrier safety filter ([`crate::control::safety`]) on batches of actions, from
/// the sensor entries of any observation mode. Stateless.
#[pyclass(module = "carfollow._core")]
pub(crate) struct SafetyFilter {
    cfg: Config,
    filter: crate::control::safety::SafetyFilter,
}

#[pymethods]
impl SafetyFilter {
    #[new]
    #[pyo3(signature = (config = None, params = None))]
    fn new(config: Option<&Bound<'_, PyAny>>, params: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let cfg = valid_config_from(config)?;
        let params: SafetyParams = section(params, "safety")?;
        if params.lane.is_some() {
            let why = "the lane barrier reads the lane camera inside the step: pass safety={'lane': {...}} to the env instead";
            return Err(errors::to_py(crate::error::inconsistent("safety", "lane", why)));
        }
        let filter = crate::control::safety::SafetyFilter::new(params, &cfg.controller_vehicle()).py()?;
        Ok(Self { cfg, filter })
    }

    /// The effective parameters.
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        super::to_python(py, self.filter.params())
    }

    /// For observations `(n, obs_len)` and actions `(n, 2)` (float32): the filtered actions
    /// `(n, 2)` float32, whether the filter changed each row `(n,)` bool, and the barrier
    /// before the step `(n,)` float64 [m].
    #[allow(clippy::type_complexity)]
    fn filter<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<bool>>, Bound<'py, PyArray1<f64>>)> {
        let (n, d) = (obs.shape()[0], obs.shape()[1]);
        for (field, got, expected) in [("actions rows", actions.shape()[0], n), ("actions columns", actions.shape()[1], 2)] {
            if got != expected {
                return Err(errors::to_py(Error::Shape { field: field.into(), got, expected }));
            }
        }
        let (o, a) = (contiguous(&obs, "obs")?, contiguous(&actions, "actions")?);
        let (mut out, mut active, mut barrier) = (vec![0f32; 2 * n], vec![false; n], vec![0f64; n]);
        for i in 0..n {
            let action = [f64::from(a[2 * i]), f64::from(a[2 * i + 1])];
            for (j, v) in action.iter().enumerate() {
                if !v.is_finite() {
                    return Err(errors::to_py(Error::NonFiniteAction { field: format!("actions[{i}, {j}]"), value: *v }));
                }
            }
            let m = observation::decode_measurement(&o[i * d..(i + 1) * d], self.cfg.observation).py()?;
            let f = self.filter.filter(&m, None, action_to_command(action, &self.cfg.vehicle));
            let back = command_to_action(f.command, &self.cfg.vehicle);
            (out[2 * i], out[2 * i + 1]) = (back[0] as f32, back[1] as f32);
            (active[i], barrier[i]) = (f.active, f.barrier);
        }
        Ok((PyArray1::from_vec(py, out).reshape([n, 2])?, PyArray1::from_vec(py, active), PyArray1::from_vec(py, barrier)))
    }
}

/// The privileged sampling planner ([`crate::batch::plan`]): one planner per env of a native
/// vector env (or of one env), reading the env's complete state, the planners run in parallel
/// with the GIL released.
#[pyclass(module = "carfollow._core")]
pub(crate) struct Oracle {
    /// One per env (at least one), all with the same parameters.
    planners: Vec<Planner>,
}

impl Oracle {
    fn check_envs(&self, n: usize) -> PyResult<()> {
        if n != self.planners.len() {
            return Err(errors::to_py(Error::Shape { field: "envs".into(), got: n, expected: self.planners.len() }));
        }
        Ok(())
    }
}

#[pymethods]
impl Oracle {
    #[new]
    #[pyo3(signature = (num_envs, params = None))]
    fn new(num_envs: usize, params: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let params: PlannerParams = section(params, "oracle")?;
        let planners = (0..num_envs.max(1)).map(|_| Planner::new(params)).collect::<crate::error::Result<Vec<_>>>().py()?;
        Ok(Self { planners })
    }

    /// The effective parameters.
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        super::to_python(py, self.planners[0].params())
    }

    /// The predicted return of each env's kept plan over its horizon and tail.
    #[getter]
    fn values(&self) -> Vec<f64> {
        self.planners.iter().map(Planner::value).collect()
    }

    /// Forgets every env's plan.
    fn reset(&mut self) {
        self.planners.iter_mut().for_each(Planner::reset);
    }

    /// Actions `(n, 2)` float32 for the envs of `batch` (zeros where an episode has ended).
    fn act_batch<'py>(&mut self, py: Python<'py>, batch: PyRef<'py, CoreBatch>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let b = &batch.batch;
        self.check_envs(b.len())?;
        let planners = &mut self.planners;
        let actions = py.detach(|| planners.par_iter_mut().enumerate().map(|(i, p)| p.act(&b.task(i)?)).collect::<crate::error::Result<Vec<_>>>()).py()?;
        let flat = actions.iter().flat_map(|a| a.map(|v| v as f32)).collect();
        PyArray1::from_vec(py, flat).reshape([b.len(), 2])
    }

    /// The action `(2,)` float32 for the one env `env`.
    fn act_env<'py>(&mut self, py: Python<'py>, env: PyRef<'py, CoreEnv>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.check_envs(1)?;
        let (planner, task) = (&mut self.planners[0], &env.task);
        let a = py.detach(|| planner.act(task)).py()?;
        Ok(PyArray1::from_vec(py, a.map(|v| v as f32).to_vec()))
    }
}

/// Adds the controllers to the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ReferenceController>()?;
    m.add_class::<ClassicalController>()?;
    m.add_class::<MpcController>()?;
    m.add_class::<SafetyFilter>()?;
    m.add_class::<Oracle>()?;
    m.add("MPC_STATE_LEN", MPC_STATE_LEN)
}
