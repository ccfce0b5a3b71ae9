//! pedcast: pedestrian trajectory forecasting with uncertainty that includes the noise
//! of the sensor that did the tracking (Nayak et al., deep ensembles under sensing
//! uncertainty). The layers, bottom up: a module imports only those above it in this
//! list (`scripts/import-cycles.py` finds any import cycle among the files).
//!
//! - [`error`], [`atomic`]: the error types; files written whole or not at all.
//! - [`uncertainty`]: 2x2 covariances, ellipses, mixture moments, Minkowski sums.
//! - [`filter`]: R levels, simulated measurements, the constant-velocity Kalman filter,
//!   the smoother, CTS and FFBS trajectory sampling, the q fit.
//! - [`data`]: ETH/UCY, VRU, user CSV, robot-log (ROS 2 bag and MCAP) and built-in
//!   scenario tracks; windows; protocols.
//! - [`job`]: the one background-job type: cancel and progress ([`job::Control`]), the
//!   latest request wins ([`job::Slot`]), Ctrl-C as a cancel.
//! - [`modes`]: several futures: a forecast's mixture of paths ([`modes::Component`]),
//!   its highest-density levels, sampled paths and their best-of-N scores.
//! - [`forecast`]: the one forecasting pipeline ([`forecast::Pipeline`]: window ->
//!   observation -> batch -> forecast -> the caller), the `Forecaster` trait, the
//!   baselines, the forecast records and their MCAP output.
//! - [`metrics`]: ADE, FDE, PICP, MPIW, NLL, calibration and MACE of forecasts, and the
//!   pipeline's `evaluate`.
//! - [`imported`]: forecasts from other models: a forecasts file read, checked, matched
//!   to a source's windows and served as a forecaster.
//! - [`combine`]: the online weighting of the filter and a network along a stream.
//! - [`model`]: the networks as layers, their training, ensembles, MC dropout, model
//!   files and the store of trained and shipped models.
//! - [`calibration`]: what is fitted on validation windows (the shrink toward the
//!   filter, offline recalibration).
//! - [`source`]: what to forecast: a source's test windows, the filter's q, the model
//!   scope that serves it ([`model::store::ModelScope`]).
//! - [`stream`]: the stream engine under every live front end: agents' samples in,
//!   the forecasts that fall due out, online weighting and recalibration.
//! - [`request`]: a forecast request (sources, model, R level or `auto`, simulated
//!   level, seed, q) resolved once into groups of windows with their sensing, forecaster
//!   and provenance: what eval, forecast, log, plans and report build.
//! - [`figure`], [`record`]: SVG/PNG figures; Rerun recordings of forecasts and training
//!   runs.
//! - [`tui`]: the terminal app.
//! - [`cli`]: the command-line front end.

pub mod atomic;
pub mod calibration;
pub mod cli;
pub mod combine;
pub mod data;
pub mod error;
pub mod figure;
pub mod filter;
pub mod forecast;
pub mod imported;
pub mod job;
pub mod metrics;
pub mod model;
pub mod modes;
pub mod record;
pub mod request;
pub mod source;
pub mod stream;
pub mod tui;
pub mod uncertainty;

pub use error::{Error, ParamError, Result};
