//! Tracked people from robot logs: a ROS 2 bag in MCAP storage (a `.mcap` file, or the
//! bag's folder with its `metadata.yaml`), or any MCAP file whose messages are ROS 2
//! CDR. The container is read by the `mcap` crate; each message is decoded by the
//! schema the file carries ([`cdr`]). Four message types hold people:
//!
//! - `spencer_tracking_msgs/msg/TrackedPersons`: `tracks[].track_id`, `tracks[].pose.pose.position`;
//! - `people_msgs/msg/People`: `people[].name` as the id, `people[].position`;
//! - `geometry_msgs/msg/PoseArray`: `poses[i].position`, the id the pose's place `i` (weak:
//!   a person who leaves shifts everyone after them);
//! - `visualization_msgs/msg/MarkerArray`: `markers[].id` with `markers[].pose.position`,
//!   for markers being added (`action` 0); where one message holds several markers of
//!   one id (a label beside a shape), the first counts.
//!
//! Each person's time is the message's `header.stamp` (a marker's own), the log time
//! where the stamp is zero; the frame is `header.frame_id`, one for the whole topic.
//! The tracks then go through the CSV's resampling and gap rule ([`resample`]).

pub mod cdr;

use super::{resample, SourceKind, Track, MAX_GAP_S};
use crate::error::{Error, Result};
use cdr::{Schema, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The message types that hold tracked people, by their schema name (`pkg/Type`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PeopleType {
    TrackedPersons,
    People,
    PoseArray,
    MarkerArray,
}

impl PeopleType {
    pub const ALL: [PeopleType; 4] =
        [PeopleType::TrackedPersons, PeopleType::People, PeopleType::PoseArray, PeopleType::MarkerArray];

    /// The ROS 2 type name, as a bag's metadata writes it.
    pub fn name(self) -> &'static str {
        match self {
            PeopleType::TrackedPersons => "spencer_tracking_msgs/msg/TrackedPersons",
            PeopleType::People => "people_msgs/msg/People",
            PeopleType::PoseArray => "geometry_msgs/msg/PoseArray",
            PeopleType::MarkerArray => "visualization_msgs/msg/MarkerArray",
        }
    }

    fn of(schema_name: &str) -> Option<Self> {
        let name = cdr::type_name(schema_name);
        Self::ALL.into_iter().find(|t| cdr::type_name(t.name()) == name)
    }

    fn known_list() -> String {
        Self::ALL.map(|t| t.name()).join(", ")
    }
}

/// One person's sample in one message.
#[derive(Clone, Debug, PartialEq)]
pub struct Sighting {
    pub id: String,
    /// Seconds: the header's stamp, or the log time.
    pub t: f64,
    pub xy: [f64; 2],
}

/// The people of one topic of a bag, message by message.
#[derive(Clone, Debug)]
pub struct Bag {
    /// The scene its windows are named under: the bag's name (the folder's, or the
    /// file's stem).
    pub scene: String,
    /// The name of what was given (folder or file), as a track's `file`.
    pub file: String,
    pub topic: String,
    pub people_type: PeopleType,
    /// `header.frame_id` of every message.
    pub frame_id: String,
    /// Per message in file order: its log time (ns) and the people in it.
    pub messages: Vec<(u64, Vec<Sighting>)>,
}

/// Whether `path` is read as a bag: a `.mcap` file, a file that begins as MCAP does,
/// or a folder with a `metadata.yaml` (a ROS 2 bag).
pub fn is_bag(path: &Path) -> bool {
    if path.is_dir() {
        return path.join("metadata.yaml").is_file();
    }
    if path.extension().is_some_and(|x| x.eq_ignore_ascii_case("mcap") || x.eq_ignore_ascii_case("db3")) {
        return true;
    }
    let mut head = [0u8; 8];
    std::fs::File::open(path).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head)).is_ok()
        && head == *mcap::MAGIC
}

const SQLITE: &str = "this bag is in SQLite storage (.db3), which pedcast does not read: convert it to MCAP \
                      (`ros2 bag convert`, or `rosbags-convert`) and give the .mcap";

/// The MCAP files of a bag: the file itself, or the folder's `*.mcap` in the order of
/// their split index (`name_0.mcap`, `name_1.mcap`, ..., `name_10.mcap`).
pub fn mcap_files(path: &Path) -> Result<Vec<PathBuf>> {
    if !path.exists() {
        return Err(Error::data(path, "no such file or folder: give a ROS 2 bag (.mcap, or its folder)"));
    }
    if path.is_file() {
        let mut head = [0u8; 16];
        let n = std::fs::File::open(path).and_then(|mut f| std::io::Read::read(&mut f, &mut head)).unwrap_or(0);
        if head[..n].starts_with(b"SQLite format 3\0") {
            return Err(Error::data(path, SQLITE));
        }
        return Ok(vec![path.to_path_buf()]);
    }
    let entries = std::fs::read_dir(path).map_err(|e| Error::io(path, e))?;
    let mut files: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    let has = |ext: &str| files.iter().any(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case(ext)));
    if !has("mcap") && has("db3") {
        return Err(Error::data(path, SQLITE));
    }
    files.retain(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("mcap")));
    let split_index = |p: &PathBuf| -> (u64, String) {
        let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let index = stem.rsplit('_').next().and_then(|n| n.parse().ok()).unwrap_or(0);
        (index, stem)
    };
    files.sort_by_key(split_index);
    if files.is_empty() {
        return Err(Error::data(path, "this bag folder holds no .mcap file: give a bag in MCAP storage"));
    }
    Ok(files)
}

/// Reads every MCAP file of a bag whole.
fn read_files(path: &Path) -> Result<Vec<(PathBuf, Vec<u8>)>> {
    mcap_files(path)?
        .into_iter()
        .map(|f| std::fs::read(&f).map(|b| (f.clone(), b)).map_err(|e| Error::io(&f, e)))
        .collect()
}

/// The MCAP reader's error in words, for `file`.
fn container_error(file: &Path, e: mcap::McapError) -> Error {
    let what = match e {
        mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc => {
            "the file ends early (truncated: was the recording stopped before it closed?)".to_string()
        }
        mcap::McapError::BadMagic => "not an MCAP file (its first bytes are not MCAP's)".to_string(),
        e => format!("cannot read this MCAP file ({e})"),
    };
    Error::data(file, format!("{what}: give a whole MCAP file"))
}

/// A bag's channels, by topic: the schema's name and encoding, and the messages'
/// encoding (records inside chunks included).
fn topics(file: &Path, bytes: &[u8]) -> Result<BTreeMap<String, (String, String, String)>> {
    let mut schemas = BTreeMap::new();
    let mut channels = Vec::new();
    for record in mcap::read::ChunkFlattener::new(bytes).map_err(|e| container_error(file, e))? {
        match record.map_err(|e| container_error(file, e))? {
            mcap::records::Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name, header.encoding));
            }
            mcap::records::Record::Channel(c) => channels.push(c),
            _ => {}
        }
    }
    let mut out = BTreeMap::new();
    for c in channels {
        let (name, encoding) = schemas.get(&c.schema_id).cloned().unwrap_or_default();
        out.entry(c.topic).or_insert((name, encoding, c.message_encoding));
    }
    Ok(out)
}

/// The topic to read: `wanted`, or the one topic of a known type.
fn choose_topic(file: &Path, all: &BTreeMap<String, (String, String, String)>, wanted: Option<&str>) -> Result<String> {
    let listed = || {
        all.iter()
            .map(|(t, (ty, _, _))| format!("{t} ({})", if ty.is_empty() { "no schema" } else { ty }))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if let Some(t) = wanted {
        let Some((ty, _, _)) = all.get(t) else {
            return Err(Error::data(file, format!("no topic {t} in this bag: give `topic` one of {}", listed())));
        };
        if PeopleType::of(ty).is_none() {
            return Err(Error::data(
                file,
                format!(
                    "topic {t} is of type {ty}, which holds no tracked people: give a topic of type {}",
                    PeopleType::known_list()
                ),
            ));
        }
        return Ok(t.to_string());
    }
    let candidates: Vec<&String> =
        all.iter().filter(|(_, (ty, _, _))| PeopleType::of(ty).is_some()).map(|(t, _)| t).collect();
    match candidates.as_slice() {
        [one] => Ok((*one).clone()),
        [] => Err(Error::data(
            file,
            format!(
                "no topic of tracked people in this bag (its topics: {}): pedcast reads {}",
                if all.is_empty() { "none".into() } else { listed() },
                PeopleType::known_list()
            ),
        )),
        several => Err(Error::data(
            file,
            format!(
                "{} topics hold tracked people ({}): give `topic` one of them",
                several.len(),
                several.iter().map(|t| t.as_str()).collect::<Vec<_>>().join(", ")
            ),
        )),
    }
}

/// Seconds of a log time in ns, as `sec + nanosec * 1e-9` (as for a stamp).
fn log_seconds(ns: u64) -> f64 {
    (ns / 1_000_000_000) as f64 + (ns % 1_000_000_000) as f64 * 1e-9
}

/// A header's time (its stamp, the log time where the stamp is zero) and frame.
fn header_of(v: &Value, log_s: f64) -> (f64, String) {
    let stamp = v.at("stamp").and_then(Value::as_seconds).filter(|&s| s != 0.0).unwrap_or(log_s);
    let frame = match v.field("frame_id") {
        Some(Value::Text(f)) => f.clone(),
        _ => String::new(),
    };
    (stamp, frame)
}

/// The people in one decoded message, each with its time and frame.
fn sightings(kind: PeopleType, v: &Value, log_s: f64) -> Result<Vec<(Sighting, String)>, String> {
    let list =
        |name: &str| v.field(name).and_then(Value::as_list).ok_or_else(|| format!("the message has no list `{name}`"));
    let xy_at = |item: &Value, path: &str| -> Result<[f64; 2], String> {
        let x = item.at(&format!("{path}.x")).and_then(Value::as_f64);
        let y = item.at(&format!("{path}.y")).and_then(Value::as_f64);
        x.zip(y).map(|(x, y)| [x, y]).ok_or_else(|| format!("a person has no `{path}.x` and `{path}.y`"))
    };
    let top = || v.field("header").map(|h| header_of(h, log_s)).unwrap_or((log_s, String::new()));
    let mut out = Vec::new();
    match kind {
        PeopleType::TrackedPersons | PeopleType::People | PeopleType::PoseArray => {
            let (t, frame) = top();
            let (items, id_field, position) = match kind {
                PeopleType::TrackedPersons => (list("tracks")?, Some("track_id"), "pose.pose.position"),
                PeopleType::People => (list("people")?, Some("name"), "position"),
                _ => (list("poses")?, None, "position"),
            };
            for (i, item) in items.iter().enumerate() {
                let id = match id_field {
                    Some(f) => item.field(f).and_then(Value::as_id).ok_or_else(|| format!("a person has no `{f}`"))?,
                    None => i.to_string(),
                };
                out.push((Sighting { id, t, xy: xy_at(item, position)? }, frame.clone()));
            }
        }
        PeopleType::MarkerArray => {
            for m in list("markers")? {
                if m.field("action").and_then(Value::as_f64).is_some_and(|a| a != 0.0) {
                    continue;
                }
                let id = m.field("id").and_then(Value::as_id).ok_or("a marker has no `id`")?;
                if out.iter().any(|(s, _): &(Sighting, String)| s.id == id) {
                    continue;
                }
                let (t, frame) = m.field("header").map(|h| header_of(h, log_s)).unwrap_or((log_s, String::new()));
                out.push((Sighting { id, t, xy: xy_at(m, "pose.position")? }, frame));
            }
        }
    }
    Ok(out)
}

/// Reads the people of `topic` (or of the one topic of a known type) from the bag at
/// `path`.
pub fn read_bag(path: &Path, topic: Option<&str>) -> Result<Bag> {
    parse_bag(path, &read_files(path)?, topic)
}

/// [`read_bag`] of a bag's files already read: each file's path (for errors) and bytes.
pub fn parse_bag(path: &Path, files: &[(PathBuf, Vec<u8>)], topic: Option<&str>) -> Result<Bag> {
    let mut all = BTreeMap::new();
    for (file, bytes) in files {
        for (t, info) in topics(file, bytes)? {
            all.entry(t).or_insert(info);
        }
    }
    let named = files.first().map(|(f, _)| f.clone()).unwrap_or_else(|| path.to_path_buf());
    let topic = choose_topic(if files.len() == 1 { &named } else { path }, &all, topic)?;
    let (schema_name, schema_encoding, message_encoding) = all[&topic].clone();
    let people_type = PeopleType::of(&schema_name).expect("choose_topic keeps known types");
    let at = |file: &Path, what: String| Error::data(file, format!("topic {topic}: {what}"));
    if schema_encoding != "ros2msg" || message_encoding != "cdr" {
        return Err(at(
            &named,
            format!(
                "schema encoding '{schema_encoding}' and message encoding '{message_encoding}': pedcast reads ros2msg \
                 schemas with CDR messages (a ROS 2 bag's)"
            ),
        ));
    }
    let mut schema: Option<Schema> = None;
    let mut frame_id: Option<String> = None;
    let mut messages = Vec::new();
    let mut last_t: BTreeMap<String, f64> = BTreeMap::new();
    let mut count = 0usize;
    for (file, bytes) in files {
        for m in mcap::MessageStream::new(bytes).map_err(|e| container_error(file, e))? {
            let m = m.map_err(|e| container_error(file, e))?;
            if m.channel.topic != topic {
                continue;
            }
            count += 1;
            let log_s = log_seconds(m.log_time);
            let here = |what: String| at(file, format!("message {count} (log time {log_s:.3} s): {what}"));
            if schema.is_none() {
                let s = m.channel.schema.as_ref().ok_or_else(|| here("the channel has no schema".into()))?;
                let text = String::from_utf8_lossy(&s.data);
                let parsed = Schema::parse(&s.name, &text).map_err(|e| here(format!("its schema: {e}")))?;
                schema = Some(parsed);
            }
            let schema = schema.as_ref().expect("set above");
            let value = schema
                .decode(&m.data)
                .map_err(|e| here(format!("{e}: the message does not match its schema {schema_name}")))?;
            let mut people = Vec::new();
            for (s, frame) in sightings(people_type, &value, log_s).map_err(|e| here(format!("{e} ({schema_name})")))? {
                match &frame_id {
                    None => frame_id = Some(frame),
                    Some(f) if *f != frame => {
                        return Err(here(format!(
                            "frame '{frame}' where the earlier messages are in '{f}': give a topic whose people are \
                             all in one frame (transform them first)"
                        )))
                    }
                    Some(_) => {}
                }
                if !(s.t.is_finite() && s.xy.iter().all(|v| v.is_finite())) {
                    return Err(here(format!(
                        "person {}: position ({}, {}) at {} s is not finite: drop or fix the sample",
                        s.id, s.xy[0], s.xy[1], s.t
                    )));
                }
                if let Some(&before) = last_t.get(&s.id) {
                    if s.t <= before {
                        return Err(here(format!(
                            "person {}: time {} s does not come after {before} s: a person's time must increase",
                            s.id, s.t
                        )));
                    }
                }
                last_t.insert(s.id.clone(), s.t);
                people.push(s);
            }
            messages.push((m.log_time, people));
        }
    }
    if messages.iter().all(|(_, p)| p.is_empty()) {
        return Err(at(&named, "no person in any message: give a topic with tracked people".into()));
    }
    let name_of = |p: &Path, stem: bool| {
        let n = if stem { p.file_stem() } else { p.file_name() };
        n.map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
    };
    Ok(Bag {
        scene: name_of(path, path.is_file()),
        file: name_of(path, false),
        topic,
        people_type,
        frame_id: frame_id.unwrap_or_default(),
        messages,
    })
}

impl Bag {
    /// One track per person (ordered by id, as a CSV's), resampled to 0.4 s.
    pub fn tracks(&self) -> Vec<Track> {
        let mut people: BTreeMap<&str, (Vec<f64>, Vec<[f64; 2]>)> = BTreeMap::new();
        for s in self.messages.iter().flat_map(|(_, p)| p) {
            let entry = people.entry(&s.id).or_default();
            entry.0.push(s.t);
            entry.1.push(s.xy);
        }
        people
            .into_iter()
            .map(|(id, (times, xy))| {
                let (frames, xy) = resample(&times, &xy, MAX_GAP_S);
                Track {
                    source: SourceKind::UserBag,
                    scene: self.scene.clone(),
                    file: self.file.clone(),
                    ped_id: id.to_string(),
                    frames,
                    xy,
                }
            })
            .collect()
    }
}

/// Every message of every MCAP file of the bag at `path`, each with its file's place
/// among the bag's files, in file order: what `--copy-input` copies.
pub fn all_messages(path: &Path) -> Result<Vec<(usize, mcap::Message<'static>)>> {
    let mut out = Vec::new();
    for (i, (file, bytes)) in read_files(path)?.into_iter().enumerate() {
        for m in mcap::MessageStream::new(&bytes).map_err(|e| container_error(&file, e))? {
            out.push((i, m.map_err(|e| container_error(&file, e))?));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const POSE_ARRAY: &str = "std_msgs/Header header\ngeometry_msgs/Pose[] poses\n\
        ================================================================================\n\
        MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
        ================================================================================\n\
        MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n\
        ================================================================================\n\
        MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
        ================================================================================\n\
        MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";

    /// A PoseArray message in CDR: stamp, frame "map", then the poses.
    fn pose_array(sec: i32, nanosec: u32, poses: &[[f64; 2]]) -> Vec<u8> {
        let mut m = vec![0u8, 1, 0, 0];
        m.extend(sec.to_le_bytes());
        m.extend(nanosec.to_le_bytes());
        m.extend(4u32.to_le_bytes());
        m.extend(b"map\0");
        m.extend((poses.len() as u32).to_le_bytes());
        // The f64s align to 8 from the payload's start: 4 + 4 + 4 + 4 + 4 = 20, then 4 of padding.
        m.extend([0u8; 4]);
        for p in poses {
            for v in [p[0], p[1], 0.0, 0.0, 0.0, 0.0, 1.0] {
                m.extend(v.to_le_bytes());
            }
        }
        m
    }

    /// Writes an MCAP of PoseArray messages on `/poses` (10 Hz, two people walking) and,
    /// when `other` is set, a second topic of the same type.
    fn write(path: &Path, other: bool, messages: usize) {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(path).unwrap())).unwrap();
        let schema = w.add_schema("geometry_msgs/msg/PoseArray", "ros2msg", POSE_ARRAY.as_bytes()).unwrap();
        let mut channels = vec![w.add_channel(schema, "/poses", "cdr", &Default::default()).unwrap()];
        if other {
            channels.push(w.add_channel(schema, "/more", "cdr", &Default::default()).unwrap());
        }
        for k in 0..messages {
            let ns = k as u64 * 100_000_000;
            let data = pose_array(
                1_000 + (ns / 1_000_000_000) as i32,
                (ns % 1_000_000_000) as u32,
                &[[0.1 * k as f64, 1.0], [5.0 - 0.12 * k as f64, 2.0]],
            );
            for &c in &channels {
                let header = mcap::records::MessageHeader {
                    channel_id: c,
                    sequence: k as u32,
                    log_time: 1_000_000_000_000 + ns,
                    publish_time: 1_000_000_000_000 + ns,
                };
                w.write_to_known_channel(&header, &data).unwrap();
            }
        }
        w.finish().unwrap();
    }

    /// A file written by the `mcap` crate with CDR made by hand reads back as its
    /// people's tracks at 0.4 s; the topic is the one of a known type, or the one named.
    #[test]
    fn an_mcap_file_reads_back_as_tracks() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("walk.mcap");
        write(&path, false, 100);
        assert!(is_bag(&path));
        let bag = read_bag(&path, None).unwrap();
        assert_eq!(
            (bag.topic.as_str(), bag.people_type, bag.frame_id.as_str()),
            ("/poses", PeopleType::PoseArray, "map")
        );
        assert_eq!((bag.scene.as_str(), bag.messages.len()), ("walk", 100));
        let tracks = bag.tracks();
        assert_eq!(tracks.iter().map(|t| t.ped_id.as_str()).collect::<Vec<_>>(), ["0", "1"]);
        // 9.9 s at 10 Hz resampled to 0.4 s: 25 samples, every fourth message's place.
        assert_eq!(tracks[0].xy.len(), 25);
        for (i, p) in tracks[1].xy.iter().enumerate() {
            assert!((p[0] - (5.0 - 0.12 * 4.0 * i as f64)).abs() < 1e-9 && p[1] == 2.0, "{i}: {p:?}");
        }
        let two = tmp.path().join("two.mcap");
        write(&two, true, 30);
        let e = read_bag(&two, None).unwrap_err().to_string();
        assert!(e.contains("2 topics hold tracked people (/more, /poses)") && e.contains("`topic`"), "{e}");
        assert_eq!(read_bag(&two, Some("/more")).unwrap().topic, "/more");
        let e = read_bag(&two, Some("/none")).unwrap_err().to_string();
        assert!(e.contains("no topic /none") && e.contains("/poses (geometry_msgs/msg/PoseArray)"), "{e}");
        // Cut short: named as truncated, not a panic.
        let bytes = std::fs::read(&path).unwrap();
        let cut = tmp.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
        let e = read_bag(&cut, None).unwrap_err().to_string();
        assert!(e.starts_with(&cut.display().to_string()) && e.contains("truncated"), "{e}");
        std::fs::write(&cut, b"id,t,x,y\n").unwrap();
        assert!(read_bag(&cut, None).unwrap_err().to_string().contains("not an MCAP file"));
    }
}
