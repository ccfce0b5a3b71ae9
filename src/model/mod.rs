//! The forecasting networks (SPEC 3 and 4): the LSTM encoder-decoder in candle, its
//! loss, training, the deep ensemble and MC dropout forecasters, model files and the
//! store of trained and shipped models.

pub mod activations;
pub mod features;
pub mod file;
pub mod forecaster;
mod gemm512;
pub mod kernels;
pub mod loss;
pub mod network;
pub mod store;
pub mod train;
