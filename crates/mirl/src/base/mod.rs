//! What every layer shares, and nothing that knows of networks, people or
//! robots: the error a config check returns, the registry of named parts a
//! crate of one's own adds to, the spec's metrics, the training phases by
//! name, and every random stream, named and derived in one place.

pub mod field_error;
pub mod registry;
pub mod metrics;
pub mod phase;
pub mod streams;
