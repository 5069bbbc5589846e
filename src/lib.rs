//! grindmc: Monte Carlo tolerance analysis of robotic belt grinding.
//!
//! Data flows one way: [`study`] (TOML → validated study) → [`sampling`]
//! (per-variant inputs) → [`engine`] (integration of [`model`]) →
//! [`stats`] (per-segment statistics) → [`output`] (Parquet, terminal table).
//! [`run`] ties the stages together for the command line in [`cli`].

pub mod app;
pub mod cli;
pub mod engine;
pub mod interrupt;
pub mod model;
pub mod output;
pub mod report;
pub mod sampling;
pub mod stats;
pub mod study;
