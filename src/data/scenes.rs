//! The ETH/UCY scenes, the splits and the protocols that make them.

use crate::error::ParamError;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::Serialize;
use std::fmt;
use std::str::FromStr;

/// The five ETH/UCY scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scene {
    Eth,
    Hotel,
    Univ,
    Zara1,
    Zara2,
}

impl Scene {
    pub const ALL: [Scene; 5] = [Scene::Eth, Scene::Hotel, Scene::Univ, Scene::Zara1, Scene::Zara2];
    pub const EXPECTED: &'static str = "eth, hotel, univ, zara1, zara2, all";

    pub fn name(self) -> &'static str {
        match self {
            Scene::Eth => "eth",
            Scene::Hotel => "hotel",
            Scene::Univ => "univ",
            Scene::Zara1 => "zara1",
            Scene::Zara2 => "zara2",
        }
    }

    /// Parses `eth|hotel|univ|zara1|zara2|all` into a list of scenes.
    pub fn parse_list(s: &str) -> Result<Vec<Scene>, ParamError> {
        if s == "all" {
            return Ok(Scene::ALL.to_vec());
        }
        crate::error::no_repeats("`scene`", s.split(',').map(|p| p.trim().parse()).collect::<Result<Vec<_>, _>>()?)
    }
}

impl fmt::Display for Scene {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Scene {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Scene::ALL.into_iter().find(|sc| sc.name() == s).ok_or_else(|| ParamError::Unknown {
            what: "scene",
            value: s.into(),
            expected: Scene::EXPECTED,
        })
    }
}

/// The scene that an ETH/UCY file name belongs to (`biwi_eth_train.txt` -> `eth`).
pub fn scene_of_file(file: &str) -> &'static str {
    let f = file.to_ascii_lowercase();
    if f.starts_with("biwi_eth") {
        "eth"
    } else if f.starts_with("biwi_hotel") {
        "hotel"
    } else if f.starts_with("students") || f.starts_with("uni_examples") {
        "univ"
    } else if f.starts_with("crowds_zara01") {
        "zara1"
    } else if f.starts_with("crowds_zara02") {
        "zara2"
    } else if f.starts_with("crowds_zara03") {
        "zara3"
    } else {
        "other"
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How ETH/UCY is split into train, validation and test.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// Leave one scene out: the split files under `<scene>/{train,val,test}`.
    #[default]
    Loo,
    /// Within one scene: pedestrians split 80/20 into train and test with a fixed
    /// seed; one in eight of the training pedestrians is held out for validation.
    /// Scene `eth` is the paper's ETH set, the eth and hotel recordings pooled.
    Paper,
    /// The paper's split as the paper made it: the windows of the scene's recording
    /// (eth and hotel pooled for `eth`) shuffled with a fixed seed and split 80/20,
    /// one in eight training windows held out for validation. Overlapping windows of
    /// one walk fall on both sides, which flatters the test figures.
    #[serde(rename = "paper-windows")]
    PaperWindows,
}

impl Protocol {
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Loo => "loo",
            Protocol::Paper => "paper",
            Protocol::PaperWindows => "paper-windows",
        }
    }
}

impl fmt::Display for Protocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Protocol {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "loo" => Ok(Protocol::Loo),
            "paper" => Ok(Protocol::Paper),
            "paper-windows" => Ok(Protocol::PaperWindows),
            other => Err(ParamError::Unknown {
                what: "protocol",
                value: other.into(),
                expected: "loo, paper, paper-windows",
            }),
        }
    }
}

/// Seed of the `paper` protocol's pedestrian split.
pub const PAPER_SPLIT_SEED: u64 = 2023;

/// The part of `items` (pedestrians or windows) that a `paper` protocol gives to a
/// split: shuffled with [`PAPER_SPLIT_SEED`], 20 % test, one in eight of the rest
/// validation, the rest training.
pub(super) fn paper_part<T>(mut items: Vec<T>, split: Split) -> Vec<T> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(PAPER_SPLIT_SEED);
    items.shuffle(&mut rng);
    let n_test = (items.len() as f64 * 0.2).round() as usize;
    let n_val = ((items.len() - n_test) as f64 / 8.0).round() as usize;
    let mut rest = items.split_off(n_test);
    match split {
        Split::Test => items,
        Split::Val => {
            rest.truncate(n_val);
            rest
        }
        Split::Train => rest.split_off(n_val),
    }
}
