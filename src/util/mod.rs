//! Foundations shared by every layer: a seeded random generator and two-thread joins.

pub(crate) mod join;
pub mod rng;
