//! `grasp plan --coordinator URL` (and `grasp simulate --coordinator URL`): submit the job to a
//! running coordinator over the v2 API, follow its progress, and write the same files an
//! in-process run writes. The matrix, when asked for, comes by its own streamed call.

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, Progress, SuccessMatrix};
use grasp_proto::auth::AddToken;
use grasp_proto::convert::v2::{
    MatrixAssembly, parameters_to_wire, part_to_wire, reduction_to_wire,
};
use grasp_proto::v2;
use grasp_proto::v2::coordinator_client::CoordinatorClient;

use crate::cli::args::ClusterArgs;
use crate::cli::plan::{PlanArgs, write_plan_outputs};
use crate::cli::{CliError, ServerError};
use crate::report::{ResultFile, matrix_bytes};

pub fn plan_remotely(
    url: &str,
    args: &PlanArgs,
    part: &Part,
    config: &PlanConfig,
    out_dir: &Path,
) -> Result<(), CliError> {
    let (mode, first_shards) = reduction_to_wire(crate::cli::plan::reduction(args, config)?);
    let request = v2::SubmitPlanRequest {
        part: Some(part_to_wire(part)),
        parameters: Some(parameters_to_wire(config)),
        mode: mode as i32,
        first_shards,
        shard_size: Some(args.cluster.shard_size),
        keep_matrix: args.matrix.is_some(),
        include_result_json: true,
        include_whisker_svg: true,
    };
    let followed = submit_and_follow(
        url,
        &args.cluster,
        args.quiet,
        config.perturbations(),
        Submission::Plan(Box::new(request)),
    )?;
    let Ended::Plan { result, matrix } = followed.ended else {
        return Err(unexpected(&followed.job_id, "a simulation result").into());
    };
    let (Some(result_json), Some(whisker_svg)) = (result.result_json, result.whisker_svg) else {
        return Err(unexpected(&followed.job_id, "a result without its files").into());
    };
    // Read back before anything is written: a result that is not a result file is an error.
    let parsed: ResultFile = serde_json::from_str(&result_json)
        .context("the coordinator's result is not a result file (docs/result-format.md)")?;
    let matrix_file = matrix.as_ref().map(matrix_bytes);
    write_plan_outputs(
        out_dir,
        result_json.as_bytes(),
        whisker_svg.as_bytes(),
        args.matrix.as_deref().zip(matrix_file.as_deref()),
    )?;
    if !args.quiet {
        print_summary(&followed.job_id, url, &parsed, out_dir);
    }
    Ok(())
}

fn unexpected(job_id: &str, what: &str) -> ServerError {
    ServerError::JobFailed(format!(
        "job {job_id}: the coordinator answered with {what}"
    ))
}

/// A job for a coordinator.
pub enum Submission {
    Plan(Box<v2::SubmitPlanRequest>),
    Simulation(Box<v2::SubmitSimulationRequest>),
}

/// How a followed job ended.
pub enum Ended {
    /// A plan's result, and its matrix when the request kept it.
    Plan {
        result: Box<v2::PlanResult>,
        matrix: Option<SuccessMatrix>,
    },
    Simulation(Box<v2::SimulationResult>),
}

pub struct Followed {
    pub job_id: String,
    pub ended: Ended,
}

/// Submit `submission` to the coordinator at `url` (TLS and token from `cluster`) and follow
/// its stream to the result, with a progress bar over `total` perturbations on a terminal
/// unless `quiet`; a plan that kept its matrix has it streamed back too.
pub fn submit_and_follow(
    url: &str,
    cluster: &ClusterArgs,
    quiet: bool,
    total: u64,
    submission: Submission,
) -> Result<Followed, CliError> {
    let bar = crate::cli::progress_bar(quiet, total, "perturbations");
    let moved = |p: Progress| {
        if let Some(bar) = &bar {
            bar.set_position(p.evaluated);
        }
    };
    let followed = submit_and_report(url, cluster, submission, &moved);
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    followed
}

/// [`submit_and_follow`] reporting the job's progress to `progress` instead of a bar (the
/// Python package's callback).
pub fn submit_and_report(
    url: &str,
    cluster: &ClusterArgs,
    submission: Submission,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Followed, CliError> {
    let endpoint =
        grasp_proto::serve::endpoint(url, cluster.tls()?.as_ref(), Duration::from_secs(10))?;
    let token = AddToken::new(cluster.token()?.as_deref())?;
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
        follow_job(client, submission, progress).await
    });
    Ok(result?)
}

type Client = CoordinatorClient<
    tonic::service::interceptor::InterceptedService<tonic::transport::Channel, AddToken>,
>;

/// Submit the job and follow its stream to the result, reporting its progress.
async fn follow_job(
    mut client: Client,
    submission: Submission,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Followed, ServerError> {
    let keep_matrix = matches!(&submission, Submission::Plan(r) if r.keep_matrix);
    let submitted = match submission {
        Submission::Plan(request) => client.submit_plan(*request).await,
        Submission::Simulation(request) => client.submit_simulation(*request).await,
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
        let ended = match message.event {
            Some(v2::job_event::Event::Progress(p)) => {
                progress(Progress {
                    evaluated: p.evaluated,
                    total: p.total,
                });
                continue;
            }
            Some(v2::job_event::Event::Plan(result)) => {
                let matrix = if keep_matrix {
                    Some(read_matrix(&mut client, &job_id).await?)
                } else {
                    None
                };
                Ended::Plan {
                    result: Box::new(result),
                    matrix,
                }
            }
            Some(v2::job_event::Event::Simulation(result)) => Ended::Simulation(Box::new(result)),
            Some(v2::job_event::Event::Error(error)) => {
                return Err(ServerError::JobFailed(format!(
                    "job {job_id} failed: {}",
                    error.message
                )));
            }
            None => continue,
        };
        return Ok(Followed { job_id, ended });
    }
    Err(ServerError::JobFailed(format!(
        "the coordinator closed job {job_id} without a result"
    )))
}

/// A finished job's success matrix, by StreamMatrix, checked whole.
async fn read_matrix(client: &mut Client, job_id: &str) -> Result<SuccessMatrix, ServerError> {
    let lost = |status| ServerError::Status {
        what: format!("cannot read job {job_id}'s matrix"),
        status,
    };
    let mut chunks = client
        .stream_matrix(v2::StreamMatrixRequest {
            job_id: job_id.to_owned(),
        })
        .await
        .map_err(lost)?
        .into_inner();
    let mut assembly = MatrixAssembly::default();
    let broken = |e: grasp_proto::convert::InvalidMessage| {
        ServerError::JobFailed(format!("job {job_id}: the matrix came back broken: {e}"))
    };
    while let Some(chunk) = chunks.message().await.map_err(lost)? {
        assembly.push(chunk).map_err(broken)?;
    }
    assembly.finish().map_err(broken)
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
