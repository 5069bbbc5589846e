//! grindmc: Monte Carlo tolerance analysis of robotic belt grinding.
//!
//! Data flows one way: [`study`] (TOML → validated study) → [`sampling`]
//! (per-variant inputs) → [`engine`] (integration of [`model`]) →
//! [`stats`] (per-segment statistics) → [`output`] (Parquet, terminal table).
//! [`app`] ties the stages together for the commands, [`report`] draws the
//! results, [`cli`] parses the command line. docs/architecture.md names
//! every module with its job.

pub mod app;
pub mod cli;
pub mod engine;
pub mod interrupt;
pub mod model;
pub mod numbers;
pub mod output;
pub mod present;
pub mod report;
pub mod sampling;
pub mod stats;
pub mod study;
