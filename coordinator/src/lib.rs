//! The grasp coordinator: the `grasp` command line and the library behind it.
//!
//! - [`cli`]: the commands (flags, reading inputs, writing outputs, exit statuses).
//! - [`service`]: the Coordinator gRPC service, a thin adapter over the scheduler, the
//!   report writer and the renderer.
//! - [`scheduler`]: running jobs through workers (shards, retries, back-pressure, folding).
//! - [`report`]: the result, matrix and tolerance files, built from core results.
//! - [`render`]: every drawing (parts, whisker diagrams, charts), as SVG text.
//!
//! Dependencies run one way: `cli -> service -> scheduler -> grasp-core / grasp-proto`, and
//! `report` and `render` are used by `cli` and `service` and use only the core (and the
//! scheduler's run reports). Only `cli` names clap, standard output or the CLI's files.

pub mod cli;
pub mod render;
pub mod report;
pub mod scheduler;
pub mod service;
