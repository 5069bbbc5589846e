//! grindmc's integration tests: one binary, one module per concern.

mod common;
mod gpu_support;

mod auto_step;
mod bad_input;
mod chatter;
mod compare;
mod crash;
mod determinism;
mod docs;
mod first_study;
mod frequency_response;
mod fuzz_folder;
mod fuzz_study;
mod golden;
mod gpu;
mod hardening;
mod hostile_folder;
mod known_answers;
mod lanes;
mod layers;
mod metrics;
mod overnight;
mod parquet_output;
mod part;
mod ramp;
mod rare_events;
mod report;
mod sampling;
mod sensitivity;
mod sequential;
mod statistics;
mod targets;
mod trace;
mod tune;
mod tutorial;
