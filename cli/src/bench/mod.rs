//! `grasp bench ...`: the benchmarks that need running servers.

pub mod cluster;
mod emulated;
pub mod load;
mod runs;
pub mod store;
