//! `grasp bench ...`: the benchmarks that need running servers.

pub mod cluster;
pub mod load;
