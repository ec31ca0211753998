//! `grasp jobs`: the grasp database over a coordinator's job store. `list`, `show` and `export`
//! read the store file itself (`--store`, beside a running coordinator or not) or ask a
//! running coordinator (`--coordinator`, the v2 API's ListJobs and GetJob); `delete` and `gc`
//! work on the store file; `follow` follows a job on a coordinator to its end and writes its
//! files, as `grasp plan --coordinator` would have.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use grasp_coordinator::client::{Client, Ended};
use grasp_coordinator::files::{check_output_dir, write_all_or_nothing};
use grasp_coordinator::report::matrix_bytes;
use grasp_coordinator::scheduler::ClusterSettings;
use grasp_coordinator::store::{
    JobFilter, JobRecord, JobSummary, Store, StoreLocation, StoredResult, StoredState, now_ms,
};
use grasp_proto::v2;

use super::{BadFlags, CliError};

#[derive(Debug, clap::Subcommand)]
pub enum JobsCommand {
    /// The stored jobs, newest first.
    List(ListArgs),
    /// One job: what it ran, where it is, its best grasp or its error.
    Show(ShowArgs),
    /// A finished job's files: result.json and whisker.svg (and matrix.bin when kept) for a
    /// plan, simulation.json (and the motion pictures) for a simulation.
    Export(ExportArgs),
    /// Delete an ended job from the store.
    Delete(DeleteArgs),
    /// Delete every job that ended more than --older-than days ago.
    Gc(GcArgs),
    /// Follow a job on a coordinator to its end (after a lost connection, say), then write
    /// its files as `export` does.
    Follow(FollowArgs),
}

/// Where the jobs are: a store file, or a running coordinator.
#[derive(Debug, clap::Args)]
pub struct SourceArgs {
    /// The job store (default: the coordinator's default, grasp/jobs.sqlite under the user's
    /// data directory).
    #[arg(long, value_name = "PATH", conflicts_with = "coordinator")]
    store: Option<PathBuf>,

    /// Ask a running coordinator (`http://host:port`) instead.
    #[arg(long, value_name = "URL")]
    coordinator: Option<String>,

    #[command(flatten)]
    access: AccessArgs,
}

/// How to reach a coordinator: its token and TLS.
#[derive(Debug, clap::Args)]
pub struct AccessArgs {
    /// The coordinator's bearer token, in a file (else GRASP_TOKEN).
    #[arg(long, value_name = "FILE")]
    token_file: Option<PathBuf>,

    /// Talk TLS, trusting this CA certificate (PEM).
    #[arg(long, value_name = "FILE")]
    tls_ca: Option<PathBuf>,

    /// The name the coordinator's certificate must carry.
    #[arg(long, value_name = "NAME", requires = "tls_ca")]
    tls_domain: Option<String>,
}

#[derive(Debug, clap::Args)]
pub struct ListArgs {
    #[command(flatten)]
    source: SourceArgs,

    /// Only jobs in this state: running, done, failed or cancelled.
    #[arg(long, value_name = "STATE")]
    state: Option<String>,

    /// Only jobs on parts whose hash (hex, as listed) starts with this.
    #[arg(long, value_name = "HASH")]
    part: Option<String>,

    /// Only jobs submitted at or after this UTC date or time (`2026-12-20`,
    /// `2026-12-20T08:00:00Z`).
    #[arg(long, value_name = "DATE")]
    since: Option<String>,

    /// Only jobs submitted before this UTC date or time.
    #[arg(long, value_name = "DATE")]
    until: Option<String>,

    /// At most this many.
    #[arg(long, value_name = "COUNT", default_value_t = 100)]
    limit: usize,

    /// Print JSON (one object per job) instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    /// The job's id (`job-…`).
    job: String,

    #[command(flatten)]
    source: SourceArgs,

    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    job: String,

    #[command(flatten)]
    source: SourceArgs,

    /// The folder to write the files in.
    #[arg(short, long, value_name = "DIR", default_value = ".")]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct DeleteArgs {
    job: String,

    /// The job store (default: the coordinator's default).
    #[arg(long, value_name = "PATH")]
    store: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct GcArgs {
    /// Delete jobs that ended more than this many days ago (0: every ended job).
    #[arg(long, value_name = "DAYS")]
    older_than: f64,

    /// The job store (default: the coordinator's default).
    #[arg(long, value_name = "PATH")]
    store: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct FollowArgs {
    job: String,

    /// The coordinator running the job (`http://host:port`).
    #[arg(long, value_name = "URL")]
    coordinator: String,

    #[command(flatten)]
    access: AccessArgs,

    /// The folder to write the files in.
    #[arg(short, long, value_name = "DIR", default_value = ".")]
    out: PathBuf,

    /// When the coordinator goes away, keep trying this long.
    #[arg(long, value_name = "SECONDS", default_value_t = grasp_coordinator::client::DEFAULT_RECONNECT_FOR.as_secs_f64())]
    reconnect_for: f64,
}

pub fn run(command: JobsCommand) -> Result<(), CliError> {
    match command {
        JobsCommand::List(args) => list(args),
        JobsCommand::Show(args) => show(args),
        JobsCommand::Export(args) => export(args),
        JobsCommand::Delete(args) => {
            let store = open(args.store.as_deref())?;
            store.delete(&args.job)?;
            println!("deleted {}", args.job);
            Ok(())
        }
        JobsCommand::Gc(args) => gc(args),
        JobsCommand::Follow(args) => follow(args),
    }
}

/// The store file named, or the default one; it must exist.
fn open(path: Option<&Path>) -> Result<Store, CliError> {
    let path = match path {
        Some(path) => path.to_owned(),
        None => StoreLocation::default_file().ok_or_else(|| {
            BadFlags::combination(
                "no user data directory for the default job store: give --store PATH",
            )
        })?,
    };
    Ok(Store::open_existing(&path)?)
}

impl AccessArgs {
    fn settings(&self) -> ClusterSettings {
        ClusterSettings {
            token_file: self.token_file.clone(),
            tls_ca: self.tls_ca.clone(),
            tls_domain: self.tls_domain.clone(),
            ..ClusterSettings::default()
        }
    }

    /// A client of the coordinator at `url`.
    async fn connect(&self, url: &str) -> Result<Client, CliError> {
        let settings = self.settings();
        let (token, tls) = (settings.token()?, settings.tls()?);
        Ok(Client::connect(url, token.as_deref(), tls.as_ref()).await?)
    }
}

/// A time the user gave: a UTC date (midnight) or an RFC 3339 time; ms since the epoch.
fn parse_time(flag: &'static str, text: &str) -> Result<i64, CliError> {
    let full = if text.len() == 10 {
        format!("{text}T00:00:00Z")
    } else {
        text.to_owned()
    };
    let time = humantime::parse_rfc3339_weak(&full).map_err(|e| {
        BadFlags::out_of_range(
            flag,
            text,
            format!("a UTC date (2026-12-20) or time (2026-12-20T08:00:00Z): {e}"),
        )
    })?;
    let since = time
        .duration_since(std::time::UNIX_EPOCH)
        .map_err(|_| BadFlags::out_of_range(flag, text, "a time after 1970"))?;
    Ok(i64::try_from(since.as_millis()).unwrap_or(i64::MAX))
}

fn format_time(ms: i64) -> String {
    let time = std::time::UNIX_EPOCH + Duration::from_millis(u64::try_from(ms).unwrap_or(0));
    humantime::format_rfc3339_seconds(time).to_string()
}

fn filter(args: &ListArgs) -> Result<JobFilter, CliError> {
    let state = args
        .state
        .as_deref()
        .map(|text| {
            StoredState::parse(text).ok_or_else(|| {
                BadFlags::out_of_range("state", text, "running, done, failed or cancelled")
            })
        })
        .transpose()?;
    if let Some(part) = &args.part
        && (part.is_empty() || part.len() > 64 || !part.bytes().all(|b| b.is_ascii_hexdigit()))
    {
        return Err(BadFlags::out_of_range("part", part, "a prefix of a part hash, in hex").into());
    }
    if args.limit == 0 || args.limit > grasp_coordinator::store::MAX_LISTED_JOBS {
        return Err(BadFlags::out_of_range(
            "limit",
            args.limit,
            format!("from 1 to {}", grasp_coordinator::store::MAX_LISTED_JOBS),
        )
        .into());
    }
    Ok(JobFilter {
        state,
        part_hash: args.part.clone(),
        since_ms: args
            .since
            .as_deref()
            .map(|t| parse_time("since", t))
            .transpose()?,
        until_ms: args
            .until
            .as_deref()
            .map(|t| parse_time("until", t))
            .transpose()?,
        limit: Some(args.limit),
    })
}

fn list(args: ListArgs) -> Result<(), CliError> {
    let filter = filter(&args)?;
    let jobs = match &args.source.coordinator {
        None => open(args.source.store.as_deref())?.list(&filter)?,
        Some(url) => super::runtime()?.block_on(async {
            let mut client = args.source.access.connect(url).await?;
            let request = v2::ListJobsRequest {
                state: filter
                    .state
                    .map_or(v2::JobState::Unspecified, StoredState::to_wire)
                    as i32,
                part_hash: filter.part_hash.clone().unwrap_or_default(),
                submitted_after_ms: filter.since_ms,
                submitted_before_ms: filter.until_ms,
                limit: filter.limit.unwrap_or(0) as u32,
            };
            let listed = client.list(request).await?;
            listed
                .iter()
                .map(|job| {
                    JobSummary::from_wire(job).ok_or_else(|| {
                        CliError::Runtime(anyhow::anyhow!(
                            "the coordinator listed job {} with an unknown kind or state",
                            job.job_id
                        ))
                    })
                })
                .collect::<Result<Vec<_>, _>>()
        })?,
    };
    if args.json {
        let lines: Vec<serde_json::Value> = jobs.iter().map(summary_json).collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&lines).context("cannot format the list")?
        );
        return Ok(());
    }
    println!(
        "{:<36}  {:<10}  {:<9}  {:>21}  {:<20}  {:<16}  part",
        "job", "kind", "state", "progress", "submitted", "part hash"
    );
    for job in &jobs {
        println!(
            "{:<36}  {:<10}  {:<9}  {:>21}  {:<20}  {:<16}  {}",
            job.id,
            job.kind.name(),
            job.state.name(),
            format!("{}/{}", job.evaluated, job.total),
            format_time(job.submitted_ms),
            job.part_hash.get(..16).unwrap_or(&job.part_hash),
            job.part_name
        );
    }
    Ok(())
}

fn summary_json(job: &JobSummary) -> serde_json::Value {
    serde_json::json!({
        "job_id": job.id,
        "kind": job.kind.name(),
        "state": job.state.name(),
        "part_name": job.part_name,
        "part_hash": job.part_hash,
        "submitted": format_time(job.submitted_ms),
        "ended": job.ended_ms.map(format_time),
        "evaluated": job.evaluated,
        "total": job.total,
    })
}

/// One job as `show` and `export` see it, from the store or a coordinator.
struct Shown {
    summary: Option<JobSummary>,
    state: StoredState,
    result: Option<StoredResult>,
    error: Option<v2::JobError>,
}

fn fetch(job: &str, source: &SourceArgs) -> Result<Shown, CliError> {
    match &source.coordinator {
        None => {
            let store = open(source.store.as_deref())?;
            let record: JobRecord = store
                .job(job)?
                .ok_or_else(|| grasp_coordinator::store::StoreError::NotFound(job.to_owned()))?;
            Ok(Shown {
                state: record.summary.state,
                result: record.stored_result()?,
                error: record.stored_error()?,
                summary: Some(record.summary),
            })
        }
        Some(url) => super::runtime()?.block_on(async {
            let mut client = source.access.connect(url).await?;
            let answer = client.get(job).await?;
            let state = StoredState::from_wire(answer.state).unwrap_or(StoredState::Running);
            let result = match answer.result {
                Some(v2::job::Result::Plan(plan)) => {
                    let matrix = match plan.matrix_kept {
                        true => Some(client.matrix(job).await?),
                        false => None,
                    };
                    Some(StoredResult::Plan {
                        result: Box::new(plan),
                        matrix,
                    })
                }
                Some(v2::job::Result::Simulation(s)) => Some(StoredResult::Simulation(Box::new(s))),
                None => None,
            };
            Ok(Shown {
                summary: None,
                state,
                result,
                error: answer.error,
            })
        }),
    }
}

fn show(args: ShowArgs) -> Result<(), CliError> {
    let shown = fetch(&args.job, &args.source)?;
    let best = match &shown.result {
        Some(StoredResult::Plan { result, .. }) => result.best.map(|b| (b.id, b.q, b.q_lower95)),
        _ => None,
    };
    if args.json {
        let value = serde_json::json!({
            "job_id": args.job,
            "state": shown.state.name(),
            "summary": shown.summary.as_ref().map(summary_json),
            "best": best.map(|(id, q, lower)| serde_json::json!({"id": id, "q": q, "q_lower95": lower})),
            "error": shown.error.as_ref().map(|e| e.message.clone()),
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&value).context("cannot format the job")?
        );
        return Ok(());
    }
    println!("job           {}", args.job);
    println!("state         {}", shown.state.name());
    if let Some(summary) = &shown.summary {
        println!("kind          {}", summary.kind.name());
        println!(
            "part          {} ({})",
            summary.part_name, summary.part_hash
        );
        println!("progress      {} of {}", summary.evaluated, summary.total);
        println!("submitted     {}", format_time(summary.submitted_ms));
        if let Some(ended) = summary.ended_ms {
            println!("ended         {}", format_time(ended));
        }
    }
    if let Some((id, q, lower)) = best {
        println!("best grasp    #{id} with Q* = {q:.3} (95% lower bound {lower:.3})");
    }
    if let Some(StoredResult::Simulation(result)) = &shown.result {
        for grasp in &result.grasps {
            println!(
                "grasp #{:<5}  {} of {} held in physics",
                grasp.id, grasp.successes, grasp.trials
            );
        }
    }
    if let Some(error) = &shown.error {
        println!("error         {}", error.message);
    }
    Ok(())
}

fn export(args: ExportArgs) -> Result<(), CliError> {
    check_output_dir(&args.out)?;
    let shown = fetch(&args.job, &args.source)?;
    let Some(result) = shown.result else {
        return Err(BadFlags::combination(format!(
            "job {} is {}: only a finished job has files to export{}",
            args.job,
            shown.state.name(),
            shown
                .error
                .map(|e| format!(" ({})", e.message))
                .unwrap_or_default()
        ))
        .into());
    };
    write_result(&args.out, result)
}

/// A finished job's files in `out`, all or nothing, named as the command that ran it names
/// them.
fn write_result(out: &Path, result: StoredResult) -> Result<(), CliError> {
    let written: Vec<(PathBuf, Vec<u8>)> = match result {
        StoredResult::Plan { result, matrix } => {
            let (Some(json), Some(svg)) = (result.result_json, result.whisker_svg) else {
                return Err(anyhow::anyhow!("the job's result is without its files").into());
            };
            let mut files = vec![
                (out.join("result.json"), json.into_bytes()),
                (out.join("whisker.svg"), svg.into_bytes()),
            ];
            if let Some(matrix) = matrix {
                files.push((out.join("matrix.bin"), matrix_bytes(&matrix)));
            }
            files
        }
        StoredResult::Simulation(result) => {
            let mut files = vec![(
                out.join("simulation.json"),
                result.simulation_json.into_bytes(),
            )];
            if let (Some(still), Some(animated)) = (result.motion_svg, result.motion_animated_svg) {
                files.push((out.join("motion.svg"), still.into_bytes()));
                files.push((out.join("motion-animated.svg"), animated.into_bytes()));
            }
            files
        }
    };
    let files: Vec<(&Path, &[u8])> = written
        .iter()
        .map(|(path, bytes)| (path.as_path(), bytes.as_slice()))
        .collect();
    write_all_or_nothing(&files)?;
    for (path, _) in &written {
        println!("wrote         {}", path.display());
    }
    Ok(())
}

fn gc(args: GcArgs) -> Result<(), CliError> {
    if !(args.older_than.is_finite() && (0.0..=36_500.0).contains(&args.older_than)) {
        return Err(
            BadFlags::out_of_range("older-than", args.older_than, "from 0 to 36500 days").into(),
        );
    }
    let store = open(args.store.as_deref())?;
    let age = Duration::from_secs_f64(args.older_than * 86_400.0);
    let before = now_ms().saturating_sub(i64::try_from(age.as_millis()).unwrap_or(i64::MAX));
    let deleted = store.gc(before)?;
    println!("deleted {deleted} jobs");
    Ok(())
}

fn follow(args: FollowArgs) -> Result<(), CliError> {
    check_output_dir(&args.out)?;
    let reconnect_for = crate::args::RemoteArgs {
        coordinator: Some(args.coordinator.clone()),
        reconnect_for: args.reconnect_for,
        no_cache: false,
    }
    .reconnect_for()?;
    let settings = args.access.settings();
    let (token, tls) = (settings.token()?, settings.tls()?);
    let following = grasp_coordinator::client::Following {
        url: &args.coordinator,
        token: token.as_deref(),
        tls: tls.as_ref(),
        reconnect_for,
        stop: &grasp_core::plan::Stop::default(),
    };
    let followed = grasp_coordinator::client::watch_and_follow(following, &args.job, &|_| {})?;
    let ended = match followed.ended {
        Ended::Plan { result, matrix } => StoredResult::Plan { result, matrix },
        Ended::Simulation(result) => StoredResult::Simulation(result),
    };
    write_result(&args.out, ended)
}
