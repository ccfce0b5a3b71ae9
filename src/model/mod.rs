//! The forecasting networks: the encoder-decoder as a composition of layers with their
//! own backward passes, its loss, training, the deep ensemble and MC dropout
//! forecasters, model files and the store of trained and shipped models.

pub mod activations;
pub mod features;
pub mod file;
pub mod forecaster;
mod gemm512;
pub mod kernels;
pub mod layers;
pub mod loss;
pub mod network;
mod ops;
pub mod scope;
pub mod store;
pub mod train;
