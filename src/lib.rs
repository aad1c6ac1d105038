//! cfm: dense correspondences between deformable shapes with coupled functional maps.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod mesh;
