//! The gRPC contract (`proto/grasp/v2/grasp.proto`, and v1 kept for existing clients),
//! generated at build time with protox and tonic-prost-build; the conversions between wire and
//! core types ([`convert`]: the core knows nothing of the wire); the limits both sides of the
//! Worker contract share ([`limits`]); tokens ([`auth`]), the one endpoint and server
//! builder ([`serve`]), and what servers show operators ([`observe`]: logs, spans, metrics).

pub mod auth;
pub mod convert;
pub mod limits;
pub mod observe;
pub mod serve;

/// Version 1, kept served for existing clients (README, "API versions").
#[allow(clippy::all, clippy::pedantic, missing_docs)]
pub mod v1 {
    tonic::include_proto!("grasp.v1");
}

/// Version 2: what the project's own clients speak.
#[allow(clippy::all, clippy::pedantic, missing_docs)]
pub mod v2 {
    tonic::include_proto!("grasp.v2");
}

/// The encoded file descriptor set, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/grasp_descriptor.bin"));
