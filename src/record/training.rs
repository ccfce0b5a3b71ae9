//! `pedcast train --record`: a training run as time series on the `epoch` timeline.
//!
//! Entities: `train/loss/ensemble`, `train/loss/member_I` (beta-NLL plus sensing term,
//! mean over the epoch's batches), `train/sensing_mse/ensemble` and `.../member_I`,
//! `val/nll/ensemble` and `val/nll/member_I` (validation NLL at 5 %, nats per point),
//! and `summary` (a markdown text document with the settings).

use super::Recording;
use crate::error::Result;
use crate::model::train::EpochReport;
use rerun::blueprint::{Blueprint, Horizontal, TextDocumentView, TimeSeriesView, Vertical};

/// The training run's default layout: the three series side by side, the summary below.
pub fn blueprint() -> Blueprint {
    Blueprint::new(Vertical::new([
        Horizontal::new([
            TimeSeriesView::new("training loss").with_origin("/train/loss").into(),
            TimeSeriesView::new("sensing MSE").with_origin("/train/sensing_mse").into(),
            TimeSeriesView::new("validation NLL").with_origin("/val/nll").into(),
        ])
        .into(),
        TextDocumentView::new("summary").with_origin("/summary").into(),
    ]))
}

/// Logs one epoch.
pub fn log_epoch(rec: &Recording, r: &EpochReport) -> Result<()> {
    rec.set_time_sequence("epoch", r.epoch as i64);
    let log = |path: String, v: f64| if v.is_finite() { rec.log(path, &rerun::Scalars::single(v)) } else { Ok(()) };
    log("train/loss/ensemble".into(), r.loss)?;
    log("train/sensing_mse/ensemble".into(), r.sensing_mse)?;
    log("val/nll/ensemble".into(), r.val_nll)?;
    for (i, v) in r.member_loss.iter().enumerate() {
        log(format!("train/loss/member_{i}"), *v)?;
    }
    for (i, v) in r.member_sensing_mse.iter().enumerate() {
        log(format!("train/sensing_mse/member_{i}"), *v)?;
    }
    for (i, v) in r.member_val_nll.iter().enumerate() {
        log(format!("val/nll/member_{i}"), *v)?;
    }
    Ok(())
}

/// Logs the run's settings as markdown.
pub fn log_summary(rec: &Recording, markdown: &str) -> Result<()> {
    rec.log_static("summary", &rerun::TextDocument::from_markdown(markdown))
}
