//! The `carfollow._core` extension module: a thin PyO3 shell over the core. Arguments are
//! extracted first, numpy is touched only at the boundary, and the batch runs with the GIL
//! released.

mod errors;

use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};
use pythonize::{Depythonizer, pythonize};

mod controllers;

use self::errors::IntoPy;
use crate::batch::{Batch, BatchOut, TERMS_LEN};
use crate::task::config::{Config, deserialize};
use crate::control::smc::{CONTROLLER_STATE_LEN, ControllerTrace};
use crate::error::Error;
use crate::paper::check;
use crate::task::randomize::EpisodeParams;
use crate::leader::recorded::TrackData;
use crate::model::vehicle::VehicleParams;
use std::sync::Arc;
use crate::task::reward::RewardTerms;
use crate::leader::scenario::ScenarioName;
use crate::task::observation::{Layout, OBS_BOUND, OBS_CAP, ObservationMode};
use crate::task::info::{INFO_FIELDS, INFO_LEN};
use crate::task::record::{Driven, Record, Replay, run_to_end};
use crate::task::{Task, TaskState};
use crate::task::termination::TerminationReason;

/// A configuration from an optional dict (missing keys take their defaults), read but not yet
/// validated: what is made from it validates it, once.
pub(crate) fn config_from(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Config> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else { return Ok(Config::default()) };
    deserialize(&mut Depythonizer::from_object(obj)).py()
}

/// A configuration from an optional dict, validated.
pub(crate) fn valid_config_from(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Config> {
    let cfg = config_from(obj)?;
    cfg.validate().py()?;
    Ok(cfg)
}

pub(crate) fn to_python<'py, T: serde::Serialize>(py: Python<'py>, v: &T) -> PyResult<Bound<'py, PyAny>> {
    pythonize(py, v).map_err(|e| PyErr::new::<pyo3::exceptions::PyRuntimeError, _>(e.to_string()))
}

pub(crate) fn from_python<T: serde::de::DeserializeOwned>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<T> {
    deserialize(&mut Depythonizer::from_object(obj))
        .map_err(|e| match e {
            Error::Parse { path, reason } => Error::Parse { path: format!("{what}.{path}"), reason },
            e => e,
        })
        .py()
}

fn reason_name(r: Option<TerminationReason>) -> Option<&'static str> {
    r.map(TerminationReason::name)
}

/// The diagnostics of one env as a dict: `INFO_FIELDS`, `reward_terms` (a dict) and
/// `termination_reason` (a name or None).
fn info_dict<'py>(py: Python<'py>, task: &Task) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in INFO_FIELDS.iter().zip(task.info_values()) {
        d.set_item(PyString::intern(py, k), v)?;
    }
    let terms = PyDict::new(py);
    for (k, v) in RewardTerms::NAMES.iter().zip(task.terms().values()) {
        terms.set_item(PyString::intern(py, k), v)?;
    }
    d.set_item(pyo3::intern!(py, "reward_terms"), terms)?;
    // The follower's own failure, as every row of a vector env reports its own (a platoon's other
    // cars' failures end its episode with None here).
    d.set_item(pyo3::intern!(py, "termination_reason"), reason_name(task.row_reason(task.primary())))?;
    Ok(d)
}

/// The episode's physical parameters as `param_<name>` entries of `d`.
fn add_params(py: Python<'_>, d: &Bound<'_, PyDict>, task: &Task) -> PyResult<()> {
    for (k, v) in PARAM_FIELDS.iter().zip(task.params().values()) {
        d.set_item(PyString::intern(py, k), v)?;
    }
    Ok(())
}

/// `param_<name>` for every episode parameter.
static PARAM_FIELDS: std::sync::LazyLock<Vec<String>> =
    std::sync::LazyLock::new(|| EpisodeParams::NAMES.iter().map(|n| format!("param_{n}")).collect());

/// Trajectories to draw recorded leaders from, checked and splined once, shared by every env
/// made with them.
#[pyclass(module = "carfollow._core", frozen)]
struct TrajectorySet {
    set: Arc<crate::leader::recorded::TrajectorySet>,
}

#[pymethods]
impl TrajectorySet {
    /// `tracks`: dicts with `id`, `rows` (file rows, for errors), `t`, `x`, `y` and optionally
    /// `heading`, `speed`, `length`, `lanes` (`count`, `width`, `right_edge`) and `follower`
    /// (`x`, `y`, optional `heading`, `speed`, `length`); smoothed by `smoothing` seconds, for a
    /// car of the geometry of `vehicle` (a vehicle section; default the default car).
    #[new]
    #[pyo3(signature = (tracks, smoothing = 0.0, vehicle = None))]
    fn new(py: Python<'_>, tracks: &Bound<'_, PyAny>, smoothing: f64, vehicle: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let data: Vec<TrackData> = from_python(tracks, "tracks")?;
        let v: VehicleParams = match vehicle.filter(|v| !v.is_none()) {
            Some(v) => from_python(v, "vehicle")?,
            None => VehicleParams::default(),
        };
        crate::error::check("trajectory", "smoothing", smoothing, crate::error::Interval::closed(0.0, 5.0)).py()?;
        let set = py.detach(move || crate::leader::recorded::TrajectorySet::new(&data, smoothing, &v)).py()?;
        Ok(Self { set: Arc::new(set) })
    }

    fn __len__(&self) -> usize {
        self.set.tracks().len()
    }

    /// The trajectories' ids, in order.
    #[getter]
    fn ids(&self) -> Vec<String> {
        self.set.tracks().iter().map(|t| t.id.clone()).collect()
    }

    /// Each trajectory's duration [s].
    #[getter]
    fn durations(&self) -> Vec<f64> {
        self.set.tracks().iter().map(|t| t.duration()).collect()
    }

    /// Whether each trajectory has a recorded follower.
    #[getter]
    fn has_follower(&self) -> Vec<bool> {
        self.set.tracks().iter().map(|t| t.follower.is_some()).collect()
    }

    /// The smoothing the set was built with [s].
    #[getter]
    fn smoothing(&self) -> f64 {
        self.set.smoothing
    }
}

fn trajectories(t: Option<&Bound<'_, TrajectorySet>>) -> Option<Arc<crate::leader::recorded::TrajectorySet>> {
    t.map(|t| t.get().set.clone())
}

/// One car-following environment (the Gymnasium env wraps it).
#[pyclass(module = "carfollow._core")]
pub(crate) struct CoreEnv {
    pub(crate) task: Task,
}

#[pymethods]
impl CoreEnv {
    #[new]
    #[pyo3(signature = (config = None, seed = 0, trajectories = None))]
    fn new(config: Option<&Bound<'_, PyAny>>, seed: u64, trajectories: Option<&Bound<'_, TrajectorySet>>) -> PyResult<Self> {
        Ok(Self { task: Task::with_trajectories(&config_from(config)?, self::trajectories(trajectories), seed).py()? })
    }

    /// Starts an episode; returns `(observation, info)`, the info with the episode's physical
    /// parameters (`PARAM_FIELDS`) besides the diagnostics.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        self.task.reset(seed).py()?;
        let info = info_dict(py, &self.task)?;
        add_params(py, &info, &self.task)?;
        Ok((self.observation(py), info))
    }

    /// One control step with a normalized action; returns
    /// `(observation, reward, terminated, truncated, info)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(&mut self, py: Python<'py>, torque: f64, steering: f64) -> PyResult<(Bound<'py, PyArray1<f32>>, f64, bool, bool, Bound<'py, PyDict>)> {
        let out = self.task.step([torque, steering]).py()?;
        Ok((self.observation(py), out.reward, out.terminated, out.truncated, info_dict(py, &self.task)?))
    }

    /// Number of followers (rows).
    #[getter]
    fn rows(&self) -> usize {
        self.task.len()
    }

    /// The row the single-row methods read (the pair's follower, or the platoon's agent).
    #[getter]
    fn primary(&self) -> usize {
        self.task.primary()
    }

    /// One control step with one action per follower (`(rows, 2)` float64; rows that a
    /// controller drives are ignored); returns `(observations, rewards, terminated, truncated,
    /// info_rows, reward_terms)`, a row per follower.
    #[allow(clippy::type_complexity)]
    fn step_rows<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f64>>, bool, bool, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let a = contiguous(&actions, "actions")?;
        if actions.shape()[1] != 2 {
            return Err(errors::to_py(Error::Shape { field: "actions columns".into(), got: actions.shape()[1], expected: 2 }));
        }
        let (pairs, _) = a.as_chunks::<2>();
        let out = self.task.step_rows(pairs).py()?;
        let (obs, info, terms) = self.rows_now(py)?;
        let rewards: Vec<f64> = (0..self.task.len()).map(|i| self.task.row_terms(i).total()).collect();
        Ok((obs, PyArray1::from_vec(py, rewards), out.terminated, out.truncated, info, terms))
    }

    /// Every follower's observation, diagnostics and reward terms now, a row each.
    #[allow(clippy::type_complexity)]
    fn rows_now<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let (n, d) = (self.task.len(), self.task.config().layout().len());
        let mut obs = vec![0f32; n * d];
        let mut info = Vec::with_capacity(n * INFO_LEN);
        let mut terms = Vec::with_capacity(n * TERMS_LEN);
        for i in 0..n {
            self.task.observe_row(i, &mut obs[i * d..(i + 1) * d]);
            info.extend(self.task.info_row(i));
            terms.extend(self.task.row_terms(i).values());
        }
        Ok((PyArray1::from_vec(py, obs).reshape([n, d])?, PyArray1::from_vec(py, info).reshape([n, INFO_LEN])?, PyArray1::from_vec(py, terms).reshape([n, TERMS_LEN])?))
    }

    /// Every follower's privileged (`"full"`) observation, `(rows, 16)`: a centralised
    /// critic's state.
    fn full_observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (n, d) = (self.task.len(), ObservationMode::Full.len());
        let mut out = vec![0f32; n * d];
        for i in 0..n {
            self.task.observe_full(i, &mut out[i * d..(i + 1) * d]);
        }
        PyArray1::from_vec(py, out).reshape([n, d])
    }

    /// The current observation.
    fn observation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let mut obs = [0f32; OBS_CAP];
        let n = self.task.config().layout().len();
        self.task.observe(&mut obs[..n]);
        PyArray1::from_slice(py, &obs[..n])
    }

    /// The current diagnostics.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        info_dict(py, &self.task)
    }

    /// The current diagnostics as a float64 array in `INFO_FIELDS` order.
    fn info_row<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.task.info_values())
    }

    /// The effective configuration.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, self.task.config())
    }

    /// The episode's scenario (leader profiles and initial states).
    #[getter]
    fn scenario<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, self.task.sim().scenario())
    }

    /// The episode's recorded follower, replayed and scored as a record (see `run_autopilots`), or
    /// None if the episode's trajectory has none.
    fn replay_recorded<'py>(&self, py: Python<'py>) -> PyResult<Option<RecordArrays<'py>>> {
        let Some(mut replay) = Replay::new(&self.task) else { return Ok(None) };
        let rec = run_to_end(&mut replay).py()?;
        record_arrays(py, rec).map(Some)
    }

    /// Plays the episode from now to its end with every follower driven by its autopilot (a
    /// platoon with `platoon.agent_index = 0`); returns the record: `(rows, rewards, actions,
    /// reason)` with `rows` `(steps + 1, followers, len(INFO_FIELDS))` (the first step the state
    /// now), `rewards` `(steps, followers)`, `actions` `(steps, followers, 2)` and the first
    /// failure's name or None.
    fn run_autopilots<'py>(&mut self, py: Python<'py>) -> PyResult<RecordArrays<'py>> {
        if self.task.config().platoon.agent_index != Some(0) {
            return Err(errors::to_py(crate::error::inconsistent("platoon", "agent_index", "run_autopilots drives every follower by its autopilot: set platoon.agent_index = 0")));
        }
        let task = &mut self.task;
        let rec = py.detach(move || run_to_end(&mut Driven { task, driver: |_: &Task, _: &mut [[f64; 2]]| {} })).py()?;
        record_arrays(py, rec)
    }

    /// The road from `behind` metres behind the leader to `ahead` metres ahead (for drawing):
    /// `{"centre": [[x, y, heading], ...], "lines": [(offset, solid), ...]}`.
    fn road_outline<'py>(&self, py: Python<'py>, behind: f64, ahead: f64) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.task.road_outline(behind.clamp(0.0, 1e4), ahead.clamp(0.0, 1e4)))
    }

    /// Every car ahead of the follower, for drawing: `[(x, y, heading), ...]`, the scenario's
    /// leader first, then its other cars (`info["target"]` indexes this list).
    fn cars_ahead(&self) -> Vec<(f64, f64, f64)> {
        self.task.sim().env().cars_ahead()
    }

    /// The configuration the episode runs: the given one with its `randomize` draws.
    #[getter]
    fn episode_config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, self.task.episode_config())
    }

    /// Whether the episode has ended.
    #[getter]
    fn done(&self) -> bool {
        self.task.done()
    }

    /// The complete state, as plain Python data.
    fn get_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.task.state())
    }

    /// Restores a state from `get_state()` of an env with the same configuration.
    fn set_state(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let st: TaskState = from_python(state, "state")?;
        self.task.set_state(st).py()
    }
}

/// A record as numpy arrays: `(rows, rewards, actions, reason)`.
type RecordArrays<'py> = (Bound<'py, PyArray3<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray3<f64>>, Option<&'static str>);

fn record_arrays(py: Python<'_>, rec: Record) -> PyResult<RecordArrays<'_>> {
    let (n, steps) = (rec.followers, rec.steps());
    let rows = PyArray1::from_vec(py, rec.rows.into_iter().flatten().collect()).reshape([steps + 1, n, INFO_LEN])?;
    let rewards = PyArray1::from_vec(py, rec.rewards).reshape([steps, n])?;
    let actions = PyArray1::from_vec(py, rec.actions.into_iter().flatten().collect()).reshape([steps, n, 2])?;
    Ok((rows, rewards, actions, reason_name(rec.reason)))
}

/// `(obs, rewards, terminated, truncated, info, reward_terms)` of a batch call.
type BatchResult<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
);

/// Writes numpy outputs for `n` envs; returns them as Python arrays.
struct Outputs<'py> {
    obs: Bound<'py, PyArray2<f32>>,
    rewards: Bound<'py, PyArray1<f64>>,
    terminated: Bound<'py, PyArray1<bool>>,
    truncated: Bound<'py, PyArray1<bool>>,
    info: Bound<'py, PyArray2<f64>>,
    terms: Bound<'py, PyArray2<f64>>,
}

impl<'py> Outputs<'py> {
    fn new(py: Python<'py>, n: usize, obs_len: usize) -> Self {
        // SAFETY: uninitialized, but `Batch::run` writes every element of every row before the
        // arrays reach Python, and on an error they are dropped unseen.
        unsafe {
            Self {
                obs: PyArray2::new(py, [n, obs_len], false),
                rewards: PyArray1::new(py, n, false),
                terminated: PyArray1::new(py, n, false),
                truncated: PyArray1::new(py, n, false),
                info: PyArray2::new(py, [n, INFO_LEN], false),
                terms: PyArray2::new(py, [n, TERMS_LEN], false),
            }
        }
    }

    /// The arrays as the batch's output slices.
    ///
    /// # Safety
    /// The arrays were just created here, are contiguous and are not shared with Python code
    /// until this function's caller returns them.
    unsafe fn out(&self) -> BatchOut<'_> {
        unsafe {
            BatchOut {
                obs: self.obs.as_slice_mut().expect("fresh array is contiguous"),
                rewards: self.rewards.as_slice_mut().expect("fresh array is contiguous"),
                terminated: self.terminated.as_slice_mut().expect("fresh array is contiguous"),
                truncated: self.truncated.as_slice_mut().expect("fresh array is contiguous"),
                info: self.info.as_slice_mut().expect("fresh array is contiguous"),
                terms: self.terms.as_slice_mut().expect("fresh array is contiguous"),
            }
        }
    }

    fn into_tuple(self) -> BatchResult<'py> {
        (self.obs, self.rewards, self.terminated, self.truncated, self.info, self.terms)
    }
}

pub(crate) fn contiguous<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(a: &'a numpy::PyReadonlyArray<'_, T, D>, name: &str) -> PyResult<&'a [T]> {
    a.as_slice().map_err(|_| errors::shape(format!("{name} must be a C-contiguous array")))
}

/// Many independent environments stepped in parallel with the GIL released. Every call returns
/// `(obs, rewards, terminated, truncated, info, reward_terms)` as fresh arrays.
#[pyclass(module = "carfollow._core")]
pub(crate) struct CoreBatch {
    pub(crate) batch: Batch,
}

impl CoreBatch {
    /// Runs `f` on the batch with the GIL released, writing into fresh numpy outputs.
    fn run<'py>(&mut self, py: Python<'py>, f: impl FnOnce(&mut Batch, BatchOut<'_>) -> crate::Result<()> + Send) -> PyResult<BatchResult<'py>> {
        let out = Outputs::new(py, self.batch.len() * self.batch.rows(), self.batch.obs_len());
        {
            // SAFETY: fresh arrays, not yet visible to Python.
            let o = unsafe { out.out() };
            let batch = &mut self.batch;
            py.detach(move || f(batch, o)).py()?;
        }
        Ok(out.into_tuple())
    }
}

#[pymethods]
impl CoreBatch {
    /// `config` is one configuration dict for every env, or a list of one per env (all
    /// observing in the same mode).
    #[new]
    #[pyo3(signature = (config, seeds, threads = 0, trajectories = None))]
    fn new(config: Option<&Bound<'_, PyAny>>, seeds: Vec<u64>, threads: usize, trajectories: Option<&Bound<'_, TrajectorySet>>) -> PyResult<Self> {
        let cfgs = match config.and_then(|c| c.cast::<PyList>().ok()) {
            Some(list) => {
                let cfgs = list.iter().map(|c| config_from(Some(&c))).collect::<PyResult<Vec<_>>>()?;
                if cfgs.len() != seeds.len() {
                    return Err(errors::to_py(Error::Shape { field: "config".into(), got: cfgs.len(), expected: seeds.len() }));
                }
                cfgs
            }
            None => vec![config_from(config)?; seeds.len()],
        };
        Ok(Self { batch: Batch::with_trajectories(&cfgs, &seeds, threads, self::trajectories(trajectories)).py()? })
    }

    /// The episode parameters of the envs `envs` (default: every env), `(len(envs),
    /// len(PARAM_FIELDS))` float64.
    #[pyo3(signature = (envs = None))]
    fn episode_params<'py>(&self, py: Python<'py>, envs: Option<Vec<usize>>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let envs = envs.unwrap_or_else(|| (0..self.batch.len()).collect());
        let rows = envs.iter().map(|&i| self.batch.params(i).map(|p| p.values())).collect::<crate::Result<Vec<_>>>().py()?.concat();
        PyArray1::from_vec(py, rows).reshape([envs.len(), EpisodeParams::NAMES.len()])
    }

    /// Number of envs.
    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.len()
    }

    /// Rows (followers) of every env: the outputs have `num_envs * rows` rows, env by env.
    #[getter]
    fn rows(&self) -> usize {
        self.batch.rows()
    }

    /// Observation length.
    #[getter]
    fn obs_len(&self) -> usize {
        self.batch.obs_len()
    }

    /// Resets every env with its seed.
    fn reset<'py>(&mut self, py: Python<'py>, seeds: Vec<u64>) -> PyResult<BatchResult<'py>> {
        self.run(py, move |batch, out| batch.reset(&seeds, out))
    }

    /// Steps every env, except those flagged in `reset`, which restart with their `seeds` entry
    /// instead (next-step autoreset). `actions` is `(n * rows, 2)` float64, C-contiguous.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
        reset: PyReadonlyArray1<'py, bool>,
        seeds: PyReadonlyArray1<'py, u64>,
    ) -> PyResult<BatchResult<'py>> {
        let (a, r, s) = (contiguous(&actions, "actions")?, contiguous(&reset, "reset")?, contiguous(&seeds, "seeds")?);
        self.run(py, move |batch, out| batch.step_or_reset(a, r, s, out))
    }

    /// Restarts only the envs `envs` (indices), env `envs[j]` with `seeds[j]`; returns their
    /// observations, `(len(envs) * rows, obs_len)` float32, env by env in `envs`' order.
    fn restart<'py>(&mut self, py: Python<'py>, envs: Vec<usize>, seeds: Vec<u64>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (rows, d) = (self.batch.rows(), self.batch.obs_len());
        let envs_rows = envs.len() * rows;
        let mut obs = vec![0.0; envs_rows * d];
        let batch = &mut self.batch;
        let o = &mut obs;
        py.detach(move || batch.restart(&envs, &seeds, o)).py()?;
        PyArray1::from_vec(py, obs).reshape([envs_rows, d])
    }

    /// The complete state of env `i`.
    fn get_state<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.batch.state(i).py()?)
    }

    /// Restores env `i` from a state of an env with the same configuration.
    fn set_state(&mut self, i: usize, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let st: TaskState = from_python(state, "state")?;
        self.batch.set_state(i, st).py()
    }

    /// The effective configuration (of env 0).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, self.batch.config(0).py()?)
    }
}

/// The observation features as `(name, unit, scale, description)` tuples: of an observation
/// mode (a string), or of a configuration (a dict: its mode's, then the extras it configures).
#[pyfunction]
fn features(of: &Bound<'_, PyAny>) -> PyResult<Vec<(&'static str, &'static str, f64, &'static str)>> {
    let layout = if of.is_instance_of::<PyDict>() { valid_config_from(Some(of))?.layout() } else { Layout { mode: from_python(of, "observation")?, ..Layout::default() } };
    Ok(layout.features().iter().map(|f| (f.name, f.unit, f.scale, f.description)).collect())
}

/// The default configuration as a dict.
#[pyfunction]
fn default_config(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    to_python(py, &Config::default())
}

/// Validates a configuration dict; returns the effective configuration.
#[pyfunction]
#[pyo3(signature = (config = None))]
fn validate_config<'py>(py: Python<'py>, config: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyAny>> {
    to_python(py, &valid_config_from(config)?)
}

/// The paper's bounds for `scenario` measured on `rows` (`(T, len(INFO_FIELDS))` float64, one
/// row per control step): a list of dicts with `name`, `bound`, `value`, `pass`.
#[pyfunction]
fn paper_check<'py>(py: Python<'py>, scenario: &str, rows: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyAny>> {
    let name = ScenarioName::parse(scenario).py()?;
    if rows.shape()[1] != INFO_LEN {
        return Err(errors::to_py(Error::Shape { field: "rows columns".into(), got: rows.shape()[1], expected: INFO_LEN }));
    }
    let data = contiguous(&rows, "rows")?;
    let rec = Record::of_rows(data.chunks_exact(INFO_LEN).map(|r| r.try_into().expect("row length")).collect());
    to_python(py, &check(name, &rec).py()?)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<CoreEnv>()?;
    m.add_class::<TrajectorySet>()?;
    m.add_class::<CoreBatch>()?;
    controllers::register(m)?;
    m.add_function(wrap_pyfunction!(features, m)?)?;
    m.add_function(wrap_pyfunction!(default_config, m)?)?;
    m.add_function(wrap_pyfunction!(validate_config, m)?)?;
    m.add_function(wrap_pyfunction!(paper_check, m)?)?;
    m.add("INFO_FIELDS", PyList::new(py, INFO_FIELDS)?)?;
    m.add("REWARD_TERMS", PyList::new(py, RewardTerms::NAMES)?)?;
    m.add("TRACE_FIELDS", PyList::new(py, ControllerTrace::NAMES)?)?;
    m.add("TERMINATION_REASONS", PyList::new(py, TerminationReason::ALL.iter().map(|r| r.name()))?)?;
    m.add("SCENARIOS", PyList::new(py, ScenarioName::ALL)?)?;
    m.add("PARAM_FIELDS", PyList::new(py, PARAM_FIELDS.iter())?)?;
    m.add("SURFACES", PyList::new(py, crate::road::Surface::NAMES)?)?;
    m.add("TIRE_MODELS", PyList::new(py, crate::model::tire::TireModel::ALL)?)?;
    m.add("FRONT_OVERHANG", crate::model::vehicle::FRONT_OVERHANG)?;
    m.add("MAX_FOLLOWERS", crate::sim::platoon::MAX_FOLLOWERS)?;
    m.add("AUTOPILOTS", PyList::new(py, crate::control::autopilot::Autopilot::ALL)?)?;
    m.add("REAR_OVERHANG", crate::model::vehicle::REAR_OVERHANG)?;
    m.add("WIDTH", crate::model::vehicle::WIDTH)?;
    m.add("OBS_BOUND", OBS_BOUND)?;
    m.add("CONTROLLER_STATE_LEN", CONTROLLER_STATE_LEN)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("SIMD", crate::sim::lane_isa())?;
    Ok(())
}
