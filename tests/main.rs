//! grindmc's integration tests: one binary, one module per concern.

mod common;

mod bad_input;
mod determinism;
mod known_answers;
mod parquet_output;
mod sampling;
mod statistics;
