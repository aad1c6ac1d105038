//! The integration tests, as one binary (one link): a module per area, shared helpers in
//! [`support`].

mod support;

mod cli_match;
mod cli_spectrum;
mod contract;
mod demo;
mod deploy;
mod descriptors;
mod eval;
mod experiment;
mod experiment_report;
mod fmap;
mod geodesic;
mod hostile;
mod invariance;
mod keys;
mod mesh_bad_input;
mod mesh_fuzz;
mod mesh_parse;
mod mesh_real;
mod nats;
mod openapi;
mod operators;
mod orientation;
mod persistence;
mod pointmap;
mod progress;
mod proxy;
mod retry;
mod service;
mod shot;
mod spectral;
mod spectral_reference;
mod spectral_store;
mod windings;
