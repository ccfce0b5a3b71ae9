//! pedcast from Python: windows read as `pedcast eval` reads them, the measured
//! positions it feeds the models, the models (shipped, trained, a model file, or the
//! `kf` / `cv` baselines), their forecasts as NumPy arrays, and the metrics. The
//! package `python/pedcast` re-exports this module (`pedcast._pedcast`).

use numpy::ndarray::Array;
use numpy::{IntoPyArray, PyArray3, PyArray4, PyReadonlyArray3};
use pedcast::data::{windows_of, DataDir, Protocol, Split, Window, OBS_LEN};
use pedcast::error::Check;
use pedcast::filter::{fit_noise, RLevel, RLevelChoice};
use pedcast::forecast::record::ForecastRecord;
use pedcast::forecast::{noise_fit_sample, Pipeline, Sensing};
use pedcast::forecast::{Forecast as Fc, Forecaster, ModelKind, Observation, Region, DEFAULT_NOISE_SEED, DEFAULT_Q};
use pedcast::metrics::MetricsAccumulator as Sums;
use pedcast::request::ForecastRequest;
use pedcast::source::{external_q, Source};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList, PySlice};
use std::path::Path;
use std::sync::Arc;

/// pedcast's errors as Python's `ValueError`, with the message the CLI gives.
fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Windows as `pedcast eval` reads them: 8 observed and 12 future positions each
/// (metres, 0.4 s apart), their keys, and the filter's `q` that eval uses for them.
#[pyclass(frozen, module = "pedcast")]
struct Windows {
    windows: Vec<Window>,
    /// The filter's process noise eval uses for these windows (m^2/s^3).
    #[pyo3(get)]
    q: f64,
}

fn positions<'py>(py: Python<'py>, rows: Vec<f64>, n: usize, steps: usize) -> Bound<'py, PyArray3<f64>> {
    Array::from_shape_vec((n, steps, 2), rows).expect("rows of whole windows").into_pyarray(py)
}

#[pymethods]
impl Windows {
    fn __len__(&self) -> usize {
        self.windows.len()
    }

    /// The clean observed positions, `[N, 8, 2]` (float64).
    #[getter]
    fn observed<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let rows = self.windows.iter().flat_map(|w| w.observed().iter().flatten().copied()).collect();
        positions(py, rows, self.windows.len(), OBS_LEN)
    }

    /// The future positions, `[N, 12, 2]` (float64).
    #[getter]
    fn future<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let rows: Vec<f64> = self.windows.iter().flat_map(|w| w.future().iter().flatten().copied()).collect();
        let steps = self.windows.first().map_or(12, |w| w.future().len());
        positions(py, rows, self.windows.len(), steps)
    }

    /// `(scene, pedestrian, start_frame)` of each window, as `eval --per window` keys them.
    #[getter]
    fn keys(&self) -> Vec<(String, String, i64)> {
        self.windows.iter().map(|w| (w.scene.clone(), w.ped_id.clone(), w.start_frame)).collect()
    }

    /// Each window's identity, which seeds its simulated noise and its dropout masks.
    #[getter]
    fn ids(&self) -> Vec<u64> {
        self.windows.iter().map(|w| w.noise_seed(0)).collect()
    }

    /// The 8 positions `pedcast eval` feeds the model at R level `r_level` (percent):
    /// the clean track plus the seeded simulated noise for ETH/UCY and scenarios (the
    /// same draw as eval's for the same seed), the recorded positions for VRU and CSV
    /// tracks. `[N, 8, 2]`.
    #[pyo3(signature = (r_level = 5.0, seed = DEFAULT_NOISE_SEED))]
    fn measured<'py>(&self, py: Python<'py>, r_level: f64, seed: u64) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let level = RLevel::from_percent(r_level).map_err(value_error)?;
        let sensing = Sensing::new(self.q, level, seed).map_err(value_error)?;
        let rows = self.windows.iter().flat_map(|w| sensing.measure(w).into_iter().take(OBS_LEN).flatten()).collect();
        Ok(positions(py, rows, self.windows.len(), OBS_LEN))
    }

    fn __repr__(&self) -> String {
        format!("Windows({} windows, q = {:.4})", self.windows.len(), self.q)
    }

    /// `w[a:b]` (a slice, with its step): those windows, with the same q (shards of a
    /// source for tasks of their own).
    fn __getitem__(&self, index: &Bound<'_, PySlice>) -> PyResult<Windows> {
        let picked = sliced(index, self.windows.len())?.map(|i| self.windows[i].clone());
        Ok(Windows { windows: picked.collect(), q: self.q })
    }

    /// Pickled by their data (every window and q), so that a task on another process
    /// or machine gets the same windows.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let state = to_cbor(&(&self.windows, self.q))?;
        Ok((py.import("pedcast._pedcast")?.getattr("_windows_from_state")?, (PyBytes::new(py, &state),)))
    }
}

/// The positions a Python slice picks from `len` items, in its order.
fn sliced(index: &Bound<'_, PySlice>, len: usize) -> PyResult<impl Iterator<Item = usize>> {
    let s = index.indices(len as isize)?;
    Ok((0..s.slicelength).map(move |k| (s.start + k as isize * s.step) as usize))
}

/// `value` in CBOR (what pickled windows and accumulators hold: every float as it is).
fn to_cbor(value: &impl serde::Serialize) -> PyResult<Vec<u8>> {
    let mut out = Vec::new();
    ciborium::into_writer(value, &mut out).map_err(value_error)?;
    Ok(out)
}

fn from_cbor<T: serde::de::DeserializeOwned>(bytes: &[u8], what: &str) -> PyResult<T> {
    ciborium::from_reader(bytes).map_err(|e| {
        value_error(format!("not a pickled {what} of this pedcast ({e}): pickle it again with this version"))
    })
}

#[pyfunction]
fn _forecasts_from_state(state: &[u8]) -> PyResult<Forecasts> {
    let (forecasts, ids): (Vec<Fc>, Vec<u64>) = from_cbor(state, "Forecasts")?;
    Ok(Forecasts { forecasts, ids })
}

#[pyfunction]
fn _windows_from_state(state: &[u8]) -> PyResult<Windows> {
    let (windows, q): (Vec<Window>, f64) = from_cbor(state, "Windows")?;
    Ok(Windows { windows, q })
}

/// The windows of the groups a request resolves to (eval's windows, in eval's order),
/// with their filter q (one q: every group of a CSV folder, and one source, share it).
fn request_windows(request: &ForecastRequest, data_dir: &str, what: &str) -> PyResult<Windows> {
    request.problems().map_err(value_error)?;
    let groups = request.groups(&DataDir::new(data_dir), false).map_err(value_error)?;
    let q = groups.first().map_or(DEFAULT_Q, |g| g.q);
    let windows: Vec<Window> = groups.iter().flat_map(|g| g.windows()).collect();
    if windows.is_empty() {
        return Err(value_error(format!(
            "{what}: every track is too short for one window (20 samples at 0.4 s = 7.6 s): give longer tracks"
        )));
    }
    Ok(Windows { windows, q })
}

/// Reads a user CSV file or a folder of them (a header naming `id,t,x,y`: seconds and
/// metres; resampled to 0.4 s as `pedcast eval --csv` does) into windows.
#[pyfunction]
#[pyo3(signature = (path, data_dir = "data"))]
fn read_csv(py: Python<'_>, path: &str, data_dir: &str) -> PyResult<Windows> {
    py.detach(|| {
        let request = ForecastRequest { csv: Some(path.into()), ..ForecastRequest::new(ModelKind::Kf) };
        request_windows(&request, data_dir, path)
    })
}

/// Reads the tracked people of a ROS 2 bag in MCAP storage (a `.mcap` file or the
/// bag's folder) into windows, as `pedcast eval --mcap` reads them: `topic`, or the one
/// topic of a known type (spencer TrackedPersons, people_msgs People, PoseArray,
/// MarkerArray).
#[pyfunction]
#[pyo3(signature = (path, topic = None, data_dir = "data"))]
fn read_mcap(py: Python<'_>, path: &str, topic: Option<String>, data_dir: &str) -> PyResult<Windows> {
    py.detach(|| {
        let request = ForecastRequest { mcap: Some(path.into()), topic, ..ForecastRequest::new(ModelKind::Kf) };
        request_windows(&request, data_dir, path)
    })
}

/// Reads one source's windows: an ETH/UCY scene (`eth`, `hotel`, `univ`, `zara1`,
/// `zara2`; `split` test, train or val under `protocol`), a VRU behaviour (`walking`,
/// `starting`, ...) or a built-in scenario (`turn_left`, ...), as `pedcast eval --scene`
/// reads them (the same request, so the same names and refusals).
#[pyfunction]
#[pyo3(signature = (name, split = "test", data_dir = "data", protocol = "loo"))]
fn read_scene(py: Python<'_>, name: &str, split: &str, data_dir: &str, protocol: &str) -> PyResult<Windows> {
    py.detach(|| {
        let protocol: Protocol = protocol.parse().map_err(value_error)?;
        let split = match split {
            "test" => Split::Test,
            "train" => Split::Train,
            "val" => Split::Val,
            other => return Err(value_error(format!("split '{other}': give test, train or val"))),
        };
        let request = ForecastRequest { scene: name.to_string(), protocol, ..ForecastRequest::new(ModelKind::Kf) };
        let sources = request.sources().map_err(value_error)?;
        let [source] = sources.as_slice() else {
            return Err(value_error(format!("'{name}' names {} sources: give one scene", sources.len())));
        };
        match (source, split) {
            (_, Split::Test) => request_windows(&request, data_dir, name),
            (Source::Split { scene, protocol }, s) => {
                let dir = DataDir::new(data_dir);
                let q = source.q(&dir).map_err(value_error)?;
                Ok(Windows { windows: windows_of(&dir.load_split(*scene, s, *protocol).map_err(value_error)?), q })
            }
            _ => Err(value_error(format!("'{name}' has a test split only"))),
        }
    })
}

/// A forecaster: a shipped or trained network by name, a model file, or a baseline.
#[pyclass(frozen, module = "pedcast")]
struct Model {
    forecaster: Arc<dyn Forecaster>,
    /// What the model is, as the app and the recordings name it.
    #[pyo3(get)]
    label: String,
    /// The q the network was trained with (`None` for the baselines).
    #[pyo3(get)]
    train_q: Option<f64>,
    /// What [`load`] was given (a path and the data folder made absolute), to load the
    /// model again where it is unpickled.
    loaded_as: (String, String),
}

/// Loads a model: `kf` or `cv`; a model name (`loo-hotel-ensemble`, `all-dropout`, ...:
/// from `DATA_DIR/models` when trained there, else shipped); or the path of a model's
/// `NAME.json`.
#[pyfunction]
#[pyo3(signature = (name, data_dir = "data"))]
fn load(name: &str, data_dir: &str) -> PyResult<Model> {
    let absolute = |p: &str| std::path::absolute(p).map_or_else(|_| p.to_string(), |a| a.display().to_string());
    let baseline = match name {
        "kf" => ModelKind::Kf.baseline(),
        "cv" => ModelKind::Cv.baseline(),
        _ => None,
    };
    if let Some(f) = baseline {
        return Ok(Model {
            label: f.name().to_string(),
            forecaster: f.into(),
            train_q: None,
            loaded_as: (name.into(), absolute(data_dir)),
        });
    }
    let path = Path::new(name);
    let is_file = name.ends_with(".json") || path.with_extension("json").is_file();
    let (f, settings, label) = if is_file {
        let (f, s) = pedcast::model::file::load(path).map_err(value_error)?;
        let label = path.file_stem().map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned());
        (f, s, label)
    } else {
        let models = DataDir::new(data_dir).root.join("models");
        let (f, s, origin) = pedcast::model::store::load_by_name(&models, name).map_err(value_error)?;
        let label = pedcast::model::store::describe(name, &f, &origin);
        (f, s, label)
    };
    Ok(Model {
        forecaster: Arc::new(f),
        label,
        train_q: Some(settings.train.q),
        loaded_as: (if is_file { absolute(name) } else { name.into() }, absolute(data_dir)),
    })
}

/// A model unpickled: loaded again as it was, and refused where this process loads
/// another model under that name (another data folder, a shipped model for a trained
/// one), which would forecast differently without a word.
#[pyfunction]
fn _model_from_state(name: &str, data_dir: &str, label: &str) -> PyResult<Model> {
    let m = load(name, data_dir)?;
    if m.label != label {
        return Err(value_error(format!(
            "the pickled model was {label}, but here '{name}' loads {}: give this process the same data folder \
             ({data_dir}) or model file",
            m.label
        )));
    }
    Ok(m)
}

/// `work` on a pool of one thread: Python threads then forecast side by side.
fn one_thread<T: Send>(work: impl FnOnce() -> T + Send) -> PyResult<T> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().map_err(value_error)?;
    Ok(pool.install(work))
}

/// The rows of an `[N, 8, 2]` array of positions (float64 or float32), read in place.
fn rows_of(measured: &Bound<'_, PyAny>) -> PyResult<Vec<Vec<[f64; 2]>>> {
    let read = |a: numpy::ndarray::ArrayView3<'_, f64>| -> PyResult<Vec<Vec<[f64; 2]>>> {
        check_shape(a.shape())?;
        a.outer_iter().map(|w| Ok(w.outer_iter().map(|p| [p[0], p[1]]).collect())).collect()
    };
    if let Ok(a) = measured.extract::<PyReadonlyArray3<'_, f64>>() {
        return read(a.as_array());
    }
    if let Ok(a) = measured.extract::<PyReadonlyArray3<'_, f32>>() {
        return read(a.as_array().mapv(f64::from).view());
    }
    Err(value_error("measured: give a float64 or float32 array of shape [N, 8, 2] (8 positions in metres per window)"))
}

fn check_shape(shape: &[usize]) -> PyResult<()> {
    if shape.len() != 3 || shape[1] != OBS_LEN || shape[2] != 2 {
        return Err(value_error(format!(
            "measured has shape {shape:?}: give [N, 8, 2] (8 positions in metres per window)"
        )));
    }
    Ok(())
}

#[pymethods]
impl Model {
    /// Forecasts windows. Given a `Windows` (from `read_scene`, `read_csv`), the answer is
    /// `pedcast eval`'s on those windows: the same simulated noise (`seed`), the windows'
    /// own q (`Windows.q`) unless `q` is given, and `auto` estimated from the same
    /// windows. Given measured positions instead (`[N, 8, 2]`, metres, float64 or
    /// float32), those are what the filter sees; `q` then defaults to the network's
    /// training q (pedcast's default for the baselines), and `ids` (`Windows.ids`) seed
    /// MC dropout's masks as eval does (by default the row numbers). `r_level`: the R
    /// level the filter is told, in percent, or `"auto"` (R and q estimated by maximum
    /// likelihood); the settings are checked as the command line checks them (`q` with
    /// `"auto"` is refused). Runs on one thread with the GIL released.
    #[pyo3(signature = (measured, r_level = None, q = None, ids = None, seed = DEFAULT_NOISE_SEED))]
    fn forecast(
        &self,
        py: Python<'_>,
        measured: &Bound<'_, PyAny>,
        r_level: Option<&Bound<'_, PyAny>>,
        q: Option<f64>,
        ids: Option<Vec<u64>>,
        seed: u64,
    ) -> PyResult<Forecasts> {
        let r_level = match r_level {
            None => RLevelChoice::Fixed(RLevel::DEFAULT),
            Some(v) => {
                let text = match v.extract::<f64>() {
                    Ok(x) => x.to_string(),
                    Err(_) => v
                        .extract::<String>()
                        .map_err(|_| value_error("r_level: give a percentage from 0 to 20 (e.g. 5) or 'auto'"))?,
                };
                text.parse::<RLevelChoice>().map_err(|e| value_error(format!("r_level '{text}': {e}")))?
            }
        };
        // The command line's request, for its settings and their refusals.
        let request = ForecastRequest { r_level, q, seed, ..ForecastRequest::new(ModelKind::Kf) };
        request.problems().map_err(|e| value_error(pedcast::error::as_keys(&e.to_string())))?;
        if let Ok(w) = measured.extract::<PyRef<'_, Windows>>() {
            if ids.is_some() {
                return Err(value_error("ids has no effect with Windows, which have their own: drop it"));
            }
            let windows = w.windows.clone();
            let window_q = w.q;
            let forecasts = py.detach(|| -> PyResult<Vec<Fc>> {
                let (sensing, _) = request
                    .sensing_with(window_q, || noise_fit_sample(windows.len()).map(|i| windows[i].clone()).collect())
                    .map_err(value_error)?;
                one_thread(|| Pipeline::new(self.forecaster.as_ref(), &sensing).map(&windows, |_, _, f| f.clone()))
            })?;
            let ids = w.windows.iter().map(|w| w.noise_seed(0)).collect();
            return Ok(Forecasts { forecasts, ids });
        }
        let rows = rows_of(measured)?;
        if let Some((i, _)) = rows.iter().enumerate().find(|(_, r)| r.iter().flatten().any(|v| !v.is_finite())) {
            return Err(value_error(format!("measured[{i}] holds a NaN or an infinity: give finite positions")));
        }
        if let Some(ids) = &ids {
            if ids.len() != rows.len() {
                return Err(value_error(format!("ids has {} entries for {} windows", ids.len(), rows.len())));
            }
        }
        let q = q.or(self.train_q).unwrap_or(DEFAULT_Q);
        let window_ids: Vec<u64> = (0..rows.len()).map(|i| ids.as_ref().map_or(i as u64, |ids| ids[i])).collect();
        let forecasts = py.detach(|| -> PyResult<Vec<Fc>> {
            let (level, q) = match r_level {
                RLevelChoice::Auto => {
                    let sample: Vec<Vec<[f64; 2]>> = noise_fit_sample(rows.len()).map(|i| rows[i].clone()).collect();
                    let e = fit_noise(&sample).map_err(value_error)?;
                    (e.r_level(), e.q)
                }
                RLevelChoice::Fixed(level) => (level, q),
            };
            let sensing = Sensing::new(q, level, seed).map_err(value_error)?;
            let obs: Vec<Observation> =
                rows.into_iter().zip(&window_ids).map(|(measured, &id)| sensing.observation(measured, id)).collect();
            one_thread(|| {
                obs.chunks(pedcast::forecast::BATCH).flat_map(|c| self.forecaster.forecast_batch(c)).collect()
            })
        })?;
        Ok(Forecasts { forecasts, ids: window_ids })
    }

    fn __repr__(&self) -> String {
        format!("Model({})", self.label)
    }

    /// Pickled by what it was loaded from (its name or path, and the data folder): the
    /// process that unpickles it loads it again, so a name or path must be what that
    /// process can load (the shipped models always are).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String, String, String))> {
        let (name, data_dir) = self.loaded_as.clone();
        Ok((py.import("pedcast._pedcast")?.getattr("_model_from_state")?, (name, data_dir, self.label.clone())))
    }
}

/// Forecasts of N windows, 12 future steps each (0.4 to 4.8 s), in metres.
#[pyclass(frozen, module = "pedcast")]
struct Forecasts {
    forecasts: Vec<Fc>,
    /// The windows' identities, which seed their draws (sampled paths, a mixture's HDR
    /// levels) as eval's.
    ids: Vec<u64>,
}

fn covs<'py>(
    py: Python<'py>,
    f: &[Fc],
    of: impl Fn(&pedcast::forecast::StepForecast) -> [f64; 3],
) -> Bound<'py, PyArray4<f64>> {
    let steps = f.first().map_or(12, |x| x.steps.len());
    let v: Vec<f64> = f
        .iter()
        .flat_map(|fc| {
            fc.steps.iter().flat_map(|s| {
                let [xx, xy, yy] = of(s);
                [xx, xy, xy, yy]
            })
        })
        .collect();
    Array::from_shape_vec((f.len(), steps, 2, 2), v).expect("whole forecasts").into_pyarray(py)
}

fn entries(c: pedcast::uncertainty::Cov2) -> [f64; 3] {
    [c.xx, c.xy, c.yy]
}

#[pymethods]
impl Forecasts {
    fn __len__(&self) -> usize {
        self.forecasts.len()
    }

    /// `fc[a:b]`: those windows' forecasts (with their ids).
    fn __getitem__(&self, index: &Bound<'_, PySlice>) -> PyResult<Forecasts> {
        let picked: Vec<usize> = sliced(index, self.forecasts.len())?.collect();
        Ok(Forecasts {
            forecasts: picked.iter().map(|&i| self.forecasts[i].clone()).collect(),
            ids: picked.iter().map(|&i| self.ids[i]).collect(),
        })
    }

    /// Pickled by their data (every field of every forecast, and the ids), so that a task
    /// can return them.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let state = to_cbor(&(&self.forecasts, &self.ids))?;
        Ok((py.import("pedcast._pedcast")?.getattr("_forecasts_from_state")?, (PyBytes::new(py, &state),)))
    }

    /// The mean, `[N, 12, 2]`.
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let steps = self.forecasts.first().map_or(12, |x| x.steps.len());
        let v = self.forecasts.iter().flat_map(|f| f.steps.iter().flat_map(|s| s.mean)).collect();
        positions(py, v, self.forecasts.len(), steps)
    }

    /// The aleatoric covariance (m^2), `[N, 12, 2, 2]`.
    #[getter]
    fn aleatoric<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray4<f64>> {
        covs(py, &self.forecasts, |s| entries(s.aleatoric))
    }

    /// The epistemic covariance (the members' or passes' spread), `[N, 12, 2, 2]`.
    #[getter]
    fn epistemic<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray4<f64>> {
        covs(py, &self.forecasts, |s| entries(s.epistemic))
    }

    /// The predictive covariance (aleatoric plus epistemic), `[N, 12, 2, 2]`.
    #[getter]
    fn predictive<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray4<f64>> {
        covs(py, &self.forecasts, |s| entries(s.predictive))
    }

    /// The future sensing covariance, `[N, 12, 2, 2]`.
    #[getter]
    fn sensing<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray4<f64>> {
        covs(py, &self.forecasts, |s| entries(s.sensing))
    }

    /// The tight outer ellipse of the total region (the Minkowski sum of the sensing
    /// and predictive ellipses), `[N, 12, 2, 2]`.
    #[getter]
    fn total_outer<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray4<f64>> {
        covs(py, &self.forecasts, |s| entries(s.total_outer()))
    }

    /// The forecasts' mixtures, every member's (or pass's) modes pooled: `(weights [N,
    /// K'], means [N, K', 12, 2], covs [N, K', 12, 2, 2])`, K' the components per window
    /// (M x K; 1 for kf, 0 for cv).
    #[getter]
    #[allow(clippy::type_complexity)]
    fn modes<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, numpy::PyArray2<f64>>, Bound<'py, PyArray4<f64>>, Bound<'py, numpy::PyArray5<f64>>)> {
        let mixtures: Vec<Vec<pedcast::modes::Component>> =
            self.forecasts.iter().map(|f| f.mixture().into_owned()).collect();
        let k = mixtures.first().map_or(0, |m| m.len());
        if mixtures.iter().any(|m| m.len() != k) {
            return Err(value_error("the forecasts have mixtures of different sizes"));
        }
        let (n, steps) = (mixtures.len(), self.forecasts.first().map_or(12, |f| f.steps.len()));
        let weights: Vec<f64> = mixtures.iter().flat_map(|m| m.iter().map(|c| c.weight)).collect();
        let means: Vec<f64> = mixtures.iter().flatten().flat_map(|c| c.steps.iter().flat_map(|s| s.0)).collect();
        let covs: Vec<f64> = mixtures
            .iter()
            .flatten()
            .flat_map(|c| c.steps.iter().flat_map(|s| [s.1.xx, s.1.xy, s.1.xy, s.1.yy]))
            .collect();
        Ok((
            Array::from_shape_vec((n, k), weights).expect("weights").into_pyarray(py),
            Array::from_shape_vec((n, k, steps, 2), means).expect("means").into_pyarray(py),
            Array::from_shape_vec((n, k, steps, 2, 2), covs).expect("covs").into_pyarray(py),
        ))
    }

    /// `n` paths per window drawn from its mixture, `[N, n, 12, 2]`: a component by its
    /// weight, then one standard normal shared by the 12 steps. `seed=None` draws eval's
    /// paths (seeded by the windows' identities); another seed draws others.
    #[pyo3(signature = (n = 20, seed = None))]
    fn samples<'py>(&self, py: Python<'py>, n: usize, seed: Option<u64>) -> PyResult<Bound<'py, PyArray4<f64>>> {
        pedcast::modes::check_samples(n).map_err(value_error)?;
        if self.forecasts.iter().any(|f| !f.has_uncertainty) {
            return Err(value_error("this model has no uncertainty (cv): there is nothing to draw paths from"));
        }
        let steps = self.forecasts.first().map_or(12, |f| f.steps.len());
        let v: Vec<f64> = self
            .forecasts
            .iter()
            .zip(&self.ids)
            .flat_map(|(f, &id)| {
                let id = seed.map_or(id, |s| pedcast::modes::reseeded(id, s));
                pedcast::modes::sample_paths(&f.mixture(), n, id).into_iter().flatten().flatten()
            })
            .collect();
        Ok(Array::from_shape_vec((self.forecasts.len(), n, steps, 2), v).expect("whole paths").into_pyarray(py))
    }

    /// The exact boundary of the total region at 1 sigma, `points` points per step,
    /// `[N, 12, points, 2]`.
    #[pyo3(signature = (points = 64))]
    fn total_boundary<'py>(&self, py: Python<'py>, points: usize) -> PyResult<Bound<'py, PyArray4<f64>>> {
        if points < 3 {
            return Err(value_error(format!("points {points}: give at least 3")));
        }
        let steps = self.forecasts.first().map_or(12, |x| x.steps.len());
        let v: Vec<f64> = self
            .forecasts
            .iter()
            .flat_map(|f| {
                f.steps.iter().flat_map(|s| {
                    let mut b = s.region_boundary(Region::Total, points);
                    b.resize(points, *b.last().unwrap_or(&s.mean));
                    b.into_iter().flatten()
                })
            })
            .collect();
        Ok(Array::from_shape_vec((self.forecasts.len(), steps, points, 2), v)
            .expect("whole boundaries")
            .into_pyarray(py))
    }
}

/// Live tracks in, forecasts out, as `pedcast stream` serves them: each agent's samples
/// (any rate, irregular; a gap over 0.5 s ends its track) are resampled to 0.4 s from
/// its first, and once a track has 8 samples, and at every 0.4 s grid point after,
/// its forecast falls due. `model` as for [`load`] (default the all-scene ensemble, as
/// the stream uses); the filter's q is the stream's.
#[pyclass(module = "pedcast")]
struct Predictor {
    streamer: pedcast::stream::Streamer,
    label: String,
}

#[pymethods]
impl Predictor {
    #[new]
    #[pyo3(signature = (model = "all-ensemble", r_level = 5.0, data_dir = "data", scene = "stream"))]
    fn new(model: &str, r_level: f64, data_dir: &str, scene: &str) -> PyResult<Self> {
        let m = load(model, data_dir)?;
        let level = RLevel::from_percent(r_level).map_err(value_error)?;
        let q = external_q(&DataDir::new(data_dir)).map_err(value_error)?;
        let sensing = Sensing::new(q, level, DEFAULT_NOISE_SEED).map_err(value_error)?;
        let streamer = pedcast::stream::Streamer::new(m.forecaster.clone(), sensing, scene);
        Ok(Predictor { streamer, label: m.label })
    }

    /// One frame at time `t` (s, increasing) with each agent's position,
    /// `{"7": (x, y), ...}`: the forecasts that fall due, as dicts with the fields of
    /// `pedcast stream`'s lines (`scene`, `pedestrian`, `start_frame`, `t`, `model`,
    /// `mean`, `aleatoric`, ...). A sample refused (time not after the agent's last, a
    /// non-finite number) is skipped with a warning, as the stream does.
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        agents: std::collections::BTreeMap<String, (f64, f64)>,
    ) -> PyResult<Bound<'py, PyList>> {
        let samples: Vec<(String, [f64; 2])> = agents.into_iter().map(|(id, (x, y))| (id, [x, y])).collect();
        let streamer = &mut self.streamer;
        let (due, mut refused) = py.detach(|| streamer.frame(t, &samples));
        refused.extend(streamer.take_warning());
        for why in refused {
            PyErr::warn(
                py,
                &py.get_type::<pyo3::exceptions::PyUserWarning>(),
                &std::ffi::CString::new(why).unwrap_or_default(),
                1,
            )?;
        }
        let out = PyList::empty(py);
        for (w, f) in &due {
            out.append(record_dict(py, &ForecastRecord::live(w, f, &self.label))?)?;
        }
        Ok(out)
    }
}

/// A forecast record as a dict with the fields of `pedcast stream`'s lines, built from
/// the library's record field by field (no JSON text in between).
fn record_dict<'py>(py: Python<'py>, r: &ForecastRecord) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("scene", &r.scene)?;
    d.set_item("pedestrian", &r.pedestrian)?;
    d.set_item("start_frame", r.start_frame)?;
    d.set_item("t", r.t)?;
    d.set_item("model", &r.model)?;
    d.set_item("mean", r.mean.clone())?;
    d.set_item("aleatoric", r.aleatoric.clone())?;
    d.set_item("epistemic", r.epistemic.clone())?;
    d.set_item("predictive", r.predictive.clone())?;
    d.set_item("sensing", r.sensing.clone())?;
    d.set_item("total_outer", r.total_outer.clone())?;
    if let Some(truth) = &r.truth {
        d.set_item("truth", truth.clone())?;
    }
    if let Some(n) = r.truth_steps {
        d.set_item("truth_steps", n)?;
    }
    let modes = PyList::empty(py);
    for m in &r.modes {
        let md = PyDict::new(py);
        md.set_item("weight", m.weight)?;
        md.set_item("mean", m.mean.clone())?;
        md.set_item("cov", m.cov.clone())?;
        modes.append(md)?;
    }
    d.set_item("modes", modes)?;
    d.set_item("modes_per_member", r.modes_per_member)?;
    if r.passes > 0 {
        d.set_item("passes", r.passes)?;
    }
    if let Some(samples) = &r.samples {
        d.set_item("samples", samples.clone())?;
    }
    Ok(d)
}

/// A JSON value as the Python object `json.loads` would give.
fn to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use pyo3::IntoPyObjectExt;
    Ok(match v {
        serde_json::Value::Null => py.None().into_bound(py),
        serde_json::Value::Bool(b) => b.into_bound_py_any(py)?,
        serde_json::Value::Number(n) => match n.as_i64() {
            Some(i) => i.into_bound_py_any(py)?,
            None => n.as_f64().unwrap_or(f64::NAN).into_bound_py_any(py)?,
        },
        serde_json::Value::String(s) => s.into_bound_py_any(py)?,
        serde_json::Value::Array(a) => {
            let list = PyList::empty(py);
            for x in a {
                list.append(to_py(py, x)?)?;
            }
            list.into_any()
        }
        serde_json::Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// The metrics of forecasts, added shard by shard and merged: the sums and counts
/// `pedcast eval` computes its metrics from (no means), so that the accumulators of
/// shards, merged, give eval's metrics of their union (MACE and the calibration curve
/// included). Pickles by its data, for tasks on other processes or machines.
#[pyclass(module = "pedcast")]
struct MetricsAccumulator {
    sums: Sums,
    /// Paths drawn per window for the best-of-N keys (0: none).
    #[pyo3(get)]
    samples: usize,
}

#[pymethods]
impl MetricsAccumulator {
    #[new]
    #[pyo3(signature = (samples = 20))]
    fn new(samples: usize) -> PyResult<Self> {
        pedcast::modes::check_samples(samples).map_err(value_error)?;
        Ok(MetricsAccumulator { sums: Sums::new().with_samples(samples), samples })
    }

    /// Adds forecasts against the true future positions (`[N, 12, 2]`), each window's
    /// paths drawn from its identity as eval draws them.
    fn add(&mut self, py: Python<'_>, forecasts: &Forecasts, future: PyReadonlyArray3<'_, f64>) -> PyResult<()> {
        let fut = future.as_array();
        let shape = fut.shape();
        let want = forecasts.forecasts.first().map_or(12, |f| f.steps.len());
        if shape[0] != forecasts.forecasts.len() || shape[1] != want || shape[2] != 2 {
            return Err(value_error(format!(
                "future has shape {shape:?}: give [{}, {want}, 2], one row per forecast window",
                forecasts.forecasts.len()
            )));
        }
        let truths: Vec<Vec<[f64; 2]>> =
            fut.outer_iter().map(|w| w.outer_iter().map(|p| [p[0], p[1]]).collect()).collect();
        let sums = &mut self.sums;
        py.detach(|| {
            for ((f, truth), &id) in forecasts.forecasts.iter().zip(&truths).zip(&forecasts.ids) {
                sums.add_with_id(f, truth, id);
            }
        });
        Ok(())
    }

    /// Adds another accumulator's windows (drawn with the same `samples`).
    fn merge(&mut self, other: &MetricsAccumulator) -> PyResult<()> {
        if other.samples != self.samples {
            return Err(value_error(format!(
                "merge: samples {} and {}: give accumulators that draw the same number of paths",
                self.samples, other.samples
            )));
        }
        self.sums.merge(&other.sums);
        Ok(())
    }

    /// The metrics of every window added or merged, as a dict: `pedcast eval`'s keys
    /// (ade, fde, nll, picp_pred, picp_total, mace, the calibration curve, the best-of-N
    /// keys, ...; None where the model has no uncertainty).
    fn result<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let value = serde_json::to_value(self.sums.finish()).map_err(value_error)?;
        to_py(py, &value)
    }

    fn __len__(&self) -> usize {
        self.sums.windows()
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let state = to_cbor(&(&self.sums, self.samples))?;
        Ok((py.import("pedcast._pedcast")?.getattr("_accumulator_from_state")?, (PyBytes::new(py, &state),)))
    }

    fn __repr__(&self) -> String {
        format!("MetricsAccumulator({} windows, samples = {})", self.sums.windows(), self.samples)
    }
}

#[pyfunction]
fn _accumulator_from_state(state: &[u8]) -> PyResult<MetricsAccumulator> {
    let (sums, samples): (Sums, usize) = from_cbor(state, "MetricsAccumulator")?;
    Ok(MetricsAccumulator { sums, samples })
}

/// The metrics of forecasts against the true future positions (`[N, 12, 2]`), as
/// `pedcast eval` reports them (a [`MetricsAccumulator`] of these forecasts alone): ade,
/// fde, nll, picp_pred, picp_total, mace, the calibration curve, and from `samples`
/// paths per window (eval's draws; 0 for none) nll_mixture, min_ade, min_fde,
/// min_ade_modes, min_fde_modes, miss_rate, miss_rate_modes, brier_min_fde and nll_kde (None where the
/// model has no uncertainty).
#[pyfunction]
#[pyo3(signature = (forecasts, future, samples = 20))]
fn metrics<'py>(
    py: Python<'py>,
    forecasts: &Forecasts,
    future: PyReadonlyArray3<'_, f64>,
    samples: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let mut acc = MetricsAccumulator::new(samples)?;
    acc.add(py, forecasts, future)?;
    acc.result(py)
}

#[pymodule]
fn _pedcast(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Windows>()?;
    m.add_class::<Model>()?;
    m.add_class::<Forecasts>()?;
    m.add_class::<Predictor>()?;
    m.add_class::<MetricsAccumulator>()?;
    m.add_function(wrap_pyfunction!(_windows_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(_forecasts_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(_model_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(_accumulator_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(read_csv, m)?)?;
    m.add_function(wrap_pyfunction!(read_mcap, m)?)?;
    m.add_function(wrap_pyfunction!(read_scene, m)?)?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(metrics, m)?)?;
    Ok(())
}
