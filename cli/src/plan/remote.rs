//! `grasp plan --coordinator URL` (and `grasp simulate --coordinator URL`): submit the job to a
//! running coordinator over the v2 API, follow its progress, and write the same files an
//! in-process run writes. The matrix, when asked for, comes by its own streamed call.

use std::path::Path;

use anyhow::Context;
use grasp_coordinator::client::{self, ClientError, Ended, Followed, Submission};
use grasp_coordinator::report::{ResultFile, matrix_bytes, write_plan_outputs};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, Progress, Stop};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, reduction_to_wire};
use grasp_proto::v2;

use crate::CliError;
use crate::args::{ClusterArgs, RemoteArgs};
use crate::plan::PlanArgs;

pub fn plan_remotely(
    url: &str,
    args: &PlanArgs,
    part: &Part,
    config: &PlanConfig,
    out_dir: &Path,
) -> Result<(), CliError> {
    let (mode, first_shards) = reduction_to_wire(crate::plan::reduction(args, config)?);
    let request = v2::SubmitPlanRequest {
        part: Some(part_to_wire(part)),
        parameters: Some(parameters_to_wire(config)),
        mode: mode as i32,
        first_shards,
        shard_size: args.cluster.shard_size,
        keep_matrix: args.matrix.is_some(),
        include_result_json: true,
        include_whisker_svg: true,
        // One id per run: a resubmission of this run's request (after a lost connection)
        // follows its job.
        request_id: uuid::Uuid::new_v4().to_string(),
        no_cache: args.remote.no_cache,
    };
    let followed = submit_and_follow(
        url,
        &args.cluster,
        &args.remote,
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

fn unexpected(job_id: &str, what: &'static str) -> ClientError {
    ClientError::Unexpected {
        job_id: job_id.to_owned(),
        what,
    }
}

/// Submit `submission` to the coordinator at `url` (TLS and token from `cluster`) and follow
/// it to the result with the library's client, with a progress bar over `total`
/// perturbations on a terminal unless `quiet`.
pub fn submit_and_follow(
    url: &str,
    cluster: &ClusterArgs,
    remote: &RemoteArgs,
    quiet: bool,
    total: u64,
    submission: Submission,
) -> Result<Followed, CliError> {
    let settings = cluster.settings();
    let (token, tls) = (settings.token()?, settings.tls()?);
    let reconnect_for = remote.reconnect_for()?;
    let bar = crate::progress_bar(quiet, total, "perturbations");
    let moved = |p: Progress| {
        if let Some(bar) = &bar {
            bar.set_position(p.evaluated);
        }
    };
    let following = client::Following {
        url,
        token: token.as_deref(),
        tls: tls.as_ref(),
        reconnect_for,
        stop: &Stop::default(),
    };
    let followed = client::submit_and_follow(following, submission, &moved);
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    Ok(followed?)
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
    if let Some(line) = result.search.summary() {
        println!("search        {line}");
    }
    println!(
        "wrote         {} and {}",
        out_dir.join("result.json").display(),
        out_dir.join("whisker.svg").display()
    );
}
