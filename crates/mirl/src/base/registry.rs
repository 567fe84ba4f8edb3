//! Named parts a process can add to: the learners, their rules and the
//! simulated person models. mirl's own come built in; a crate of one's own
//! registers more at start-up, after which their names work wherever
//! mirl's do (a config, a log, a study). One registry type for all, so
//! that each refuses a name twice and lists what it knows alike.

use std::sync::{PoisonError, RwLock};

/// Something known by a name.
pub trait Named: Copy + 'static {
    /// Its name in configs, logs and on the command line.
    fn name(&self) -> &'static str;
}

/// The built-in parts and those registered beside them, in order.
pub struct Registry<T: 'static> {
    built_in: &'static [T],
    registered: RwLock<Vec<T>>,
}

/// A name registered twice (or empty).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{name:?} is taken already (or empty): give yours another name")]
pub struct NameTaken {
    /// The name given.
    pub name: String,
}

impl<T: Named> Registry<T> {
    /// A registry of `built_in`, nothing registered yet.
    pub const fn new(built_in: &'static [T]) -> Self {
        Self { built_in, registered: RwLock::new(Vec::new()) }
    }

    /// Every part known: the built-in ones, then those registered.
    pub fn known(&self) -> Vec<T> {
        let registered = self.registered.read().unwrap_or_else(PoisonError::into_inner);
        self.built_in.iter().chain(registered.iter()).copied().collect()
    }

    /// The part named `name`.
    pub fn find(&self, name: &str) -> Option<T> {
        self.known().into_iter().find(|t| t.name() == name)
    }

    /// Adds `part`; a name known already, or an empty one, is refused.
    pub fn add(&self, part: T) -> Result<(), NameTaken> {
        let mut registered = self.registered.write().unwrap_or_else(PoisonError::into_inner);
        let name = part.name();
        let taken = self.built_in.iter().chain(registered.iter()).any(|t| t.name() == name);
        if taken || name.is_empty() {
            return Err(NameTaken { name: name.to_string() });
        }
        registered.push(part);
        Ok(())
    }

    /// The names known, in words: "a, b and c".
    pub fn names(&self) -> String {
        let names: Vec<&str> = self.known().iter().map(Named::name).collect();
        match names.split_last() {
            Some((last, rest)) if !rest.is_empty() => format!("{} and {last}", rest.join(", ")),
            Some((last, _)) => (*last).to_string(),
            None => String::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    struct Part(&'static str);

    impl Named for Part {
        fn name(&self) -> &'static str {
            self.0
        }
    }

    #[test]
    fn a_registry_finds_by_name_and_refuses_a_name_twice() {
        static PARTS: Registry<Part> = Registry::new(&[Part("a"), Part("b")]);
        assert_eq!(PARTS.names(), "a and b");
        assert_eq!(PARTS.find("b"), Some(Part("b")));
        assert_eq!(PARTS.find("c"), None);
        PARTS.add(Part("c")).unwrap();
        assert_eq!(PARTS.find("c"), Some(Part("c")));
        assert_eq!(PARTS.names(), "a, b and c");
        for taken in ["a", "c", ""] {
            assert_eq!(PARTS.add(Part(taken)), Err(NameTaken { name: taken.into() }));
        }
        assert_eq!(PARTS.known().len(), 3);
    }
}
