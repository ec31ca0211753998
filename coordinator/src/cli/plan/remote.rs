//! `grasp plan --coordinator URL`: submit the job to a running coordinator, follow its
//! progress, and write the same files an in-process run writes.

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use grasp_core::part::Part;
use grasp_core::plan::PlanConfig;
use grasp_proto::auth::AddToken;
use grasp_proto::convert::{parameters_to_wire, part_to_wire, reduction_to_wire};
use grasp_proto::v1;
use grasp_proto::v1::coordinator_client::CoordinatorClient;

use crate::cli::args::ClusterArgs;
use crate::cli::plan::{PlanArgs, write_plan_outputs};
use crate::cli::{CliError, ServerError};
use crate::report::ResultFile;

pub fn plan_remotely(
    url: &str,
    args: &PlanArgs,
    part: &Part,
    config: &PlanConfig,
    out_dir: &Path,
) -> Result<(), CliError> {
    let (mode, first_shards) = reduction_to_wire(crate::cli::plan::reduction(args, config)?);
    let request = v1::SubmitJobRequest {
        part: Some(part_to_wire(part)),
        parameters: Some(parameters_to_wire(config)),
        mode: mode as i32,
        first_shards,
        shard_size: args.cluster.shard_size,
        matrix: args.matrix.is_some(),
    };
    let (job_id, result) = submit_and_follow(
        url,
        &args.cluster,
        args.quiet,
        config.perturbations(),
        Submission::Plan(request),
    )?;
    // Read back before anything is written: a result that is not a result file is an error.
    let parsed: ResultFile = serde_json::from_str(&result.result_json)
        .context("the coordinator's result is not a result file (docs/result-format.md)")?;
    write_plan_outputs(
        out_dir,
        result.result_json.as_bytes(),
        result.whisker_svg.as_bytes(),
        args.matrix
            .as_deref()
            .map(|path| (path, result.matrix.as_slice())),
    )?;
    if !args.quiet {
        print_summary(&job_id, url, &parsed, out_dir);
    }
    Ok(())
}

/// A job for a coordinator.
pub enum Submission {
    Plan(v1::SubmitJobRequest),
    Simulation(v1::SubmitSimulationRequest),
}

/// Submit `submission` to the coordinator at `url` (TLS and token from `cluster`) and follow
/// its stream to the result, with a progress bar over `total` perturbations on a terminal
/// unless `quiet`: the job's id and result.
pub fn submit_and_follow(
    url: &str,
    cluster: &ClusterArgs,
    quiet: bool,
    total: u64,
    submission: Submission,
) -> Result<(String, v1::JobResult), CliError> {
    let endpoint =
        grasp_proto::serve::endpoint(url, cluster.tls()?.as_ref(), Duration::from_secs(10))?;
    let token = AddToken::new(cluster.token()?.as_deref())?;
    let bar = crate::cli::progress_bar(quiet, total, "perturbations");
    let result = crate::cli::runtime()?.block_on(async {
        let channel = endpoint
            .connect()
            .await
            .map_err(|source| ServerError::Unreachable {
                url: format!("the coordinator at {url}"),
                source,
            })?;
        let client = CoordinatorClient::with_interceptor(channel, token)
            .max_decoding_message_size(256 * 1024 * 1024);
        follow_job(client, submission, bar.as_ref()).await
    });
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    Ok(result?)
}

/// Submit the job and follow its stream to the result, moving `bar` with its progress.
async fn follow_job(
    mut client: CoordinatorClient<
        tonic::service::interceptor::InterceptedService<tonic::transport::Channel, AddToken>,
    >,
    submission: Submission,
    bar: Option<&indicatif::ProgressBar>,
) -> Result<(String, v1::JobResult), ServerError> {
    let submitted = match submission {
        Submission::Plan(request) => client.submit_job(request).await,
        Submission::Simulation(request) => client.submit_simulation(request).await,
    };
    let mut stream = submitted
        .map_err(|status| ServerError::Status {
            what: "the coordinator refused the job".to_owned(),
            status,
        })?
        .into_inner();
    let mut job_id = String::new();
    while let Some(message) = stream
        .message()
        .await
        .map_err(|status| ServerError::Status {
            what: "lost the job stream".to_owned(),
            status,
        })?
    {
        job_id = message.job_id.clone();
        match message.event {
            Some(v1::job_event::Event::Progress(p)) => {
                if let Some(bar) = bar {
                    bar.set_position(p.evaluated);
                }
            }
            Some(v1::job_event::Event::Result(result)) => return Ok((job_id, result)),
            Some(v1::job_event::Event::Error(error)) => {
                return Err(ServerError::JobFailed(format!(
                    "job {job_id} failed: {error}"
                )));
            }
            None => {}
        }
    }
    Err(ServerError::JobFailed(format!(
        "the coordinator closed job {job_id} without a result"
    )))
}

fn print_summary(job_id: &str, url: &str, result: &ResultFile, out_dir: &Path) {
    println!("job           {job_id} on {url}");
    match result.best {
        Some(best) => println!(
            "best grasp    #{} with Q* = {:.3} (95% lower bound {:.3})",
            best.id, result.q_star, best.q_lower95
        ),
        None => println!("best grasp    none"),
    }
    println!(
        "wrote         {} and {}",
        out_dir.join("result.json").display(),
        out_dir.join("whisker.svg").display()
    );
}
