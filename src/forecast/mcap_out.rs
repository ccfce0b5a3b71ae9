//! Forecasts out to MCAP, for the tools that read robot logs (Foxglove, the Rerun
//! viewer, a ROS node): a channel `/pedcast/forecasts` of `json` messages with the
//! record's JSON schema (`jsonschema`), one message per forecast holding its
//! [`ForecastRecord`], its log and publish time the record's `t` (the last observed
//! sample's time) in ns. Optionally the input bag's own channels and messages are
//! copied in, so that one file holds the people and their forecasts. The file is
//! written under a temporary name and renamed into place when finished
//! ([`crate::atomic`]).

use super::record::ForecastRecord;
use crate::error::{Error, Result};
use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// The forecasts' topic.
pub const TOPIC: &str = "/pedcast/forecasts";
/// The schema's name.
pub const SCHEMA_NAME: &str = "pedcast.ForecastRecord";

/// The JSON schema of a [`ForecastRecord`] (draft 2020-12).
pub fn record_schema() -> serde_json::Value {
    let points = |n: &str| {
        serde_json::json!({
            "type": "array", "description": n,
            "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
        })
    };
    let covs = |n: &str| {
        serde_json::json!({
            "type": "array", "description": n,
            "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
        })
    };
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": SCHEMA_NAME,
        "description": "One pedestrian's forecast over the next 4.8 s (12 steps of 0.4 s) from its last 8 samples, as `pedcast forecast` writes it",
        "type": "object",
        "properties": {
            "scene": {"type": "string"},
            "pedestrian": {"type": "string", "description": "the track's id"},
            "start_frame": {"type": "integer", "description": "the first observed sample's time in frames of 40 ms"},
            "t": {"type": "number", "description": "seconds at the last observed sample"},
            "model": {"type": "string", "description": "the forecaster and where its model came from"},
            "mean": points("the 12 mean positions (m)"),
            "aleatoric": covs("per step [xx, xy, yy] (m^2)"),
            "epistemic": covs("per step [xx, xy, yy] (m^2)"),
            "predictive": covs("aleatoric + epistemic, per step [xx, xy, yy] (m^2)"),
            "sensing": covs("the sensor's future position covariance, per step [xx, xy, yy] (m^2)"),
            "total_outer": covs("the tight outer ellipse of sensing + predictive, per step [xx, xy, yy] (m^2)"),
            "truth": {"type": ["array", "null"], "description": "the recorded future positions (m), null where none is", "items": {"type": "array", "items": {"type": "number"}}},
            "truth_steps": {"type": "integer"},
            "modes": {
                "type": "array",
                "description": "the forecast's mixture: each mode's weight, mean (12 points) and covariance (12 [xx, xy, yy])",
                "items": {
                    "type": "object",
                    "properties": {"weight": {"type": "number"}, "mean": points("m"), "cov": covs("m^2")},
                    "required": ["weight", "mean", "cov"]
                }
            },
            "modes_per_member": {"type": "integer"},
            "passes": {"type": "integer", "description": "MC dropout's passes, where modes are their copies of the same modes_per_member modes (absent for other models)"},
            "samples": {"type": "array", "description": "paths drawn from the mixture, each 12 points (m)", "items": points("m")},
            "latency_ms": {"type": "number", "description": "a stream's time from the input line to the forecast"},
            "r_level": {"type": "number", "description": "a stream's R level (percent) told to the filter"}
        },
        "required": ["scene", "pedestrian", "start_frame", "t", "model", "mean", "aleatoric", "epistemic",
                     "predictive", "sensing", "total_outer", "modes", "modes_per_member"]
    })
}

/// Nanoseconds of a time in seconds (0 for a time before 1970 or not finite).
pub fn nanos(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

/// An MCAP file of forecasts being written.
pub struct ForecastsMcap {
    writer: Option<mcap::Writer<BufWriter<std::fs::File>>>,
    channel: u16,
    sequence: u32,
    tmp: PathBuf,
    out: PathBuf,
    /// Input channels copied so far: (file, channel id) -> this file's channel id.
    copied: HashMap<(usize, u16), u16>,
}

fn write_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::io(path, std::io::Error::other(e.to_string()))
}

impl ForecastsMcap {
    /// Starts `out` (written under a temporary name until [`ForecastsMcap::finish`]).
    pub fn create(out: &Path) -> Result<Self> {
        crate::atomic::check_output_file(out)?;
        let tmp = crate::atomic::own_temp(out);
        let file = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        let options = mcap::WriteOptions::new().library(concat!("pedcast ", env!("CARGO_PKG_VERSION")));
        let mut writer = options.create(BufWriter::new(file)).map_err(|e| write_error(&tmp, e))?;
        let schema = serde_json::to_vec(&record_schema()).expect("a JSON value serializes");
        let schema_id = writer.add_schema(SCHEMA_NAME, "jsonschema", &schema).map_err(|e| write_error(&tmp, e))?;
        let channel =
            writer.add_channel(schema_id, TOPIC, "json", &BTreeMap::new()).map_err(|e| write_error(&tmp, e))?;
        Ok(ForecastsMcap {
            writer: Some(writer),
            channel,
            sequence: 0,
            tmp,
            out: out.to_path_buf(),
            copied: HashMap::new(),
        })
    }

    fn writer(&mut self) -> &mut mcap::Writer<BufWriter<std::fs::File>> {
        self.writer.as_mut().expect("present until finish")
    }

    /// Writes one forecast's message now: its record as JSON (a stream's with its
    /// `latency_ms` and `r_level`), at time `t` (s).
    pub fn add(&mut self, t: f64, record: &serde_json::Value) -> Result<()> {
        let data = serde_json::to_vec(record).expect("a JSON value serializes");
        self.add_json(nanos(t), &data)
    }

    fn add_json(&mut self, log_time: u64, data: &[u8]) -> Result<()> {
        let header = mcap::records::MessageHeader {
            channel_id: self.channel,
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let tmp = self.tmp.clone();
        self.writer().write_to_known_channel(&header, data).map_err(|e| write_error(&tmp, e))
    }

    /// Copies one message of the input (file `file` of the bag) with its channel and
    /// schema.
    pub fn copy(&mut self, file: usize, m: &mcap::Message) -> Result<()> {
        let tmp = self.tmp.clone();
        let key = (file, m.channel.id);
        let channel = match self.copied.get(&key) {
            Some(&c) => c,
            None => {
                let w = self.writer();
                let schema_id = match &m.channel.schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data).map_err(|e| write_error(&tmp, e))?,
                    None => 0,
                };
                let c = w
                    .add_channel(schema_id, &m.channel.topic, &m.channel.message_encoding, &m.channel.metadata)
                    .map_err(|e| write_error(&tmp, e))?;
                self.copied.insert(key, c);
                c
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        self.writer().write_to_known_channel(&header, &m.data).map_err(|e| write_error(&tmp, e))
    }

    /// Writes `records` sorted by time, merged by log time with the messages of the bag
    /// `input` when given (`--copy-input`), then finishes the file.
    pub fn write_all(mut self, mut records: Vec<(u64, Vec<u8>)>, input: Option<&Path>) -> Result<()> {
        records.sort_by_key(|(t, _)| *t);
        let mut next = records.into_iter().peekable();
        if let Some(input) = input {
            let mut inputs = crate::data::bag::all_messages(input)?;
            inputs.sort_by_key(|(_, m)| m.log_time);
            for (file, m) in inputs {
                while let Some((t, data)) = next.next_if(|(t, _)| *t <= m.log_time) {
                    self.add_json(t, &data)?;
                }
                self.copy(file, &m)?;
            }
        }
        for (t, data) in next {
            self.add_json(t, &data)?;
        }
        self.finish()
    }

    /// Finishes the file (its summary and footer) and moves it into place.
    pub fn finish(mut self) -> Result<()> {
        let tmp = self.tmp.clone();
        let mut writer = self.writer.take().expect("present until finish");
        writer.finish().map_err(|e| write_error(&tmp, e))?;
        drop(writer.into_inner());
        crate::atomic::persist(&tmp, &self.out)
    }
}

impl Drop for ForecastsMcap {
    /// A file left unfinished (an error on the way) leaves no temporary file behind.
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// One record as the message [`ForecastsMcap::write_all`] takes: its log time and JSON.
pub fn message_of(record: &ForecastRecord) -> (u64, Vec<u8>) {
    (nanos(record.t), serde_json::to_vec(record).expect("a record serializes"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field a record writes is in the schema, and every required one is written.
    #[test]
    fn the_schema_names_every_field_of_a_record() {
        let windows = crate::data::windows_of(&crate::data::scenarios::all_tracks(1));
        let s = crate::forecast::Sensing::new(0.05, crate::filter::RLevel::from_percent(5.0).unwrap(), 1).unwrap();
        let mut records = Vec::new();
        crate::forecast::Pipeline::new(&crate::forecast::KalmanBaseline, &s)
            .for_each(&windows[..1], |_, w, _, f| {
                records.push(ForecastRecord::new(w, f, "kf"));
                Ok::<(), ()>(())
            })
            .unwrap();
        let record = &records[0];
        let value = serde_json::to_value(record).unwrap();
        let schema = record_schema();
        let props = schema["properties"].as_object().unwrap();
        for key in value.as_object().unwrap().keys() {
            assert!(props.contains_key(key), "{key} is not in the schema");
        }
        for key in schema["required"].as_array().unwrap() {
            assert!(value.get(key.as_str().unwrap()).is_some(), "{key} is required but not written");
        }
    }
}
