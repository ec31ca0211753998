//! The grasp coordinator library: everything a program built on the engine needs beyond the
//! computation itself, with no command line in it.
//!
//! - [`scheduler`]: running jobs through workers (pool, rounds, dispatch, cluster settings).
//! - [`service`]: the Coordinator gRPC service, a thin adapter over the scheduler, the report
//!   writer and the renderer.
//! - [`client`]: a typed v2 client of the Coordinator service.
//! - [`report`]: the result, matrix, simulation and tolerance files, built from core results.
//! - [`render`]: every drawing (parts, whisker diagrams, charts, motion), as SVG text.
//! - [`metrics`]: the coordinator's Prometheus metrics.
//! - [`web`]: the job page, served over HTTP beside the gRPC API.
//! - [`files`]: bounded reads and all-or-nothing writes of the files a program reads and writes.
//!
//! Dependencies run one way: `client`, `service -> scheduler -> grasp-core / grasp-proto`;
//! `report` and `render` use only the core, the simulation and the scheduler's run reports.
//!
//! Architecture Invariant: no clap, no standard output, no exit statuses: every failure is a
//! typed error that the program on top (the `grasp` command line, the Python package, a user's
//! own program) turns into its own words.

pub mod client;
pub mod files;
pub mod metrics;
pub mod render;
pub mod report;
pub mod scheduler;
#[cfg(feature = "service")]
pub mod service;
pub mod store;
#[cfg(feature = "service")]
pub mod web;
