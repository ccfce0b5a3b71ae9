//! The forecasting networks (SPEC 3 and 4): the LSTM encoder-decoder in candle, its
//! loss, and (to come) training, the deep ensemble and MC dropout forecasters and
//! model files.

pub mod features;
pub mod file;
pub mod forecaster;
pub mod loss;
pub mod network;
pub mod train;
