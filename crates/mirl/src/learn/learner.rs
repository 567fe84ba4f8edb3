//! The learners that personalise a robot from a person's feedback, by name.
//!
//! A learner is its name: `a2c`, `tamer`, `infer`, or one registered by a
//! crate of its own (`mirl::session::rules::register`, which gives the
//! name its learning rule). Configs, logs and the command line name
//! learners; a name this process does not know is refused where it is
//! read, with the names it does know.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use thiserror::Error;

use crate::base::registry::{NameTaken, Named, Registry};

/// Which learner personalises the robot (a name this process knows).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Learner(&'static str);

/// The learners' names: the built-in ones, then those registered.
static LEARNERS: Registry<Learner> = Registry::new(&Learner::BUILT_IN);

impl Named for Learner {
    fn name(&self) -> &'static str {
        Learner::name(*self)
    }
}

impl Learner {
    /// A2C whose reward is the credited feedback (the paper's method).
    pub const A2C: Learner = Learner("a2c");
    /// Deep TAMER.
    pub const TAMER: Learner = Learner("tamer");
    /// Inference of what the person likes: a posterior over their weights
    /// w, for a robot pre-trained for any preference (issue 10).
    pub const INFER: Learner = Learner("infer");
    /// The built-in learners, in order (each has its rule in
    /// `session/rules/`).
    pub const BUILT_IN: [Learner; 3] = [Learner::A2C, Learner::TAMER, Learner::INFER];

    /// Its name in configs, logs and files.
    pub fn name(self) -> &'static str {
        self.0
    }

    /// Whether it is one of the built-in three.
    pub fn is_built_in(self) -> bool {
        Learner::BUILT_IN.contains(&self)
    }

    /// Every learner this process knows: the built-in ones, then those
    /// registered.
    pub fn known() -> Vec<Learner> {
        LEARNERS.known()
    }

    /// Makes `name` known as a learner (the session's rule registry calls
    /// this when a rule is registered). A name known already is refused.
    pub(crate) fn register(name: &'static str) -> Result<Learner, NameTaken> {
        LEARNERS.add(Learner(name))?;
        Ok(Learner(name))
    }
}

impl fmt::Display for Learner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A learner's name this process does not know.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("no learner {name:?}: this mirl knows {known}")]
pub struct UnknownLearner {
    /// The name given.
    pub name: String,
    /// The names known, as a list in words.
    pub known: String,
}

impl UnknownLearner {
    /// `name` is not a learner this process knows.
    pub fn new(name: &str) -> Self {
        Self { name: name.to_string(), known: LEARNERS.names() }
    }
}

impl FromStr for Learner {
    type Err = UnknownLearner;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Learner::known()
            .into_iter()
            .find(|l| l.name() == name)
            .ok_or_else(|| UnknownLearner::new(name))
    }
}

impl Serialize for Learner {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.0)
    }
}

impl<'de> Deserialize<'de> for Learner {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back() {
        for l in Learner::BUILT_IN {
            assert_eq!(l.name().parse::<Learner>(), Ok(l));
            assert!(l.is_built_in());
        }
        let unknown = "Tamer".parse::<Learner>().unwrap_err().to_string();
        assert!(unknown.contains("knows a2c, tamer, infer"), "{unknown}");
    }

    #[test]
    fn a_registered_name_parses_and_a_taken_one_is_refused() {
        let toy = Learner::register("learner-test-toy").unwrap();
        assert_eq!("learner-test-toy".parse::<Learner>(), Ok(toy));
        assert!(!toy.is_built_in());
        assert!(Learner::known().contains(&toy));
        assert!(Learner::register("learner-test-toy").is_err());
        assert!(Learner::register("tamer").is_err());
        assert!(Learner::register("").is_err());
        let json = serde_json::to_string(&toy).unwrap();
        assert_eq!(json, "\"learner-test-toy\"");
        assert_eq!(serde_json::from_str::<Learner>(&json).unwrap(), toy);
        assert!(serde_json::from_str::<Learner>("\"nobody\"").is_err());
    }
}
