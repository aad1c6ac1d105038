//! cfm: dense correspondences between deformable shapes with coupled functional maps.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod eval;
pub mod geometry;
pub mod mesh;
pub mod operators;
pub mod pointmap;
pub mod refine;
pub mod spectral;
pub mod synthetic;
