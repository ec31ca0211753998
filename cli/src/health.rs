//! `grasp health ADDRESS`: ask a worker or coordinator for its gRPC health (exit 0 when
//! SERVING), for container health checks.

use super::args::read_client_tls;
use super::{CliError, ServerError};

#[derive(Debug, clap::Args)]
pub struct HealthArgs {
    /// The server, `host:port` or a URL.
    pub address: String,

    /// Seconds to wait for an answer.
    #[arg(long, default_value_t = 3.0)]
    pub timeout: f64,

    /// Talk TLS, trusting this CA certificate (PEM).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<std::path::PathBuf>,

    /// The name the server's certificate must carry (default: the host in the address).
    #[arg(long, value_name = "NAME", requires = "tls_ca")]
    pub tls_domain: Option<String>,
}

pub fn run(args: HealthArgs) -> Result<(), CliError> {
    let timeout = std::time::Duration::from_secs_f64(args.timeout.clamp(0.1, 600.0));
    let tls = read_client_tls(args.tls_ca.as_deref(), args.tls_domain.as_deref())?;
    let endpoint =
        grasp_proto::serve::endpoint(&args.address, tls.as_ref(), timeout)?.timeout(timeout);
    let url = endpoint.uri().to_string();
    super::runtime()?.block_on(async {
        let channel = endpoint
            .connect()
            .await
            .map_err(|source| ServerError::Unreachable {
                url: url.clone(),
                source,
            })?;
        let status = tonic_health::pb::health_client::HealthClient::new(channel)
            .check(tonic_health::pb::HealthCheckRequest::default())
            .await
            .map_err(|status| ServerError::Status {
                what: url.clone(),
                status,
            })?
            .into_inner()
            .status;
        if status == tonic_health::pb::health_check_response::ServingStatus::Serving as i32 {
            println!("{url}: serving");
            Ok(())
        } else {
            Err(ServerError::NotServing { url, status }.into())
        }
    })
}
