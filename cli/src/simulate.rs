//! `grasp simulate`: the same candidates on the same perturbed parts as `grasp plan`, in
//! rigid-body physics (grasp-sim), with each grasp's physics success rate, its 95% interval and
//! its failure phases; with `--from-plan`, the model's Q beside it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::{ArgGroup, Args};
use grasp_core::candidates::{CandidateConfig, Grasp, generate_candidates};
use grasp_core::gripper::{Gripper, JawWidth};
use grasp_core::params::check_threads;
use grasp_core::part::{Part, PartSpec};
use grasp_core::plan::{MAX_DRAW_ATTEMPTS, MAX_PERTURBATIONS, PlanConfig, Progress, Reduction};
use grasp_core::sampling::SamplerConfig;
use grasp_core::tolerance::{Sigma, ToleranceSpec};
use grasp_proto::convert::v2::{parameters_to_wire, part_to_wire, sim_config_to_wire};
use grasp_proto::v2;
use grasp_sim::batch::{GraspTally, SimulationJob, check_size, merge_tallies};
use grasp_sim::outcome::SimOutcome;

use crate::args::{ClusterArgs, ModelArgs, PartArg, SimArgs};
use crate::plan::remote::submit_and_follow;
use crate::{BadFlags, CliError, load_part_with_tolerance};
use grasp_coordinator::client::{Ended, Submission};
use grasp_coordinator::files::{
    BadInput, MAX_PART_FILE_BYTES, check_output_dir, read_bounded_text, safe_folder_name,
    write_all_or_nothing,
};
use grasp_coordinator::render::motion::motion_pictures;
use grasp_coordinator::report::ResultFile;
use grasp_coordinator::report::simulation::{
    ModelAnswer, SimulatedGrasp, SimulationFile, SimulationReport,
};
use grasp_coordinator::scheduler::{ClusterConfig, SimulationRequest, simulate_on_cluster};

#[derive(Debug, Args)]
#[command(group(
    ArgGroup::new("selection")
        .required(true)
        .multiple(true)
        .args(["grasp", "all", "from_plan"])
))]
pub struct SimulateArgs {
    #[command(flatten)]
    pub part: PartArg,

    #[command(flatten)]
    pub model: ModelArgs,

    /// Simulate these candidate grasps (ids as `grasp plan` numbers them; with --from-plan,
    /// these grasps of the plan).
    #[arg(long, value_name = "ID,...", value_delimiter = ',')]
    pub grasp: Option<Vec<usize>>,

    /// Simulate every candidate grasp (with --from-plan: every grasp of the plan).
    #[arg(long, conflicts_with = "grasp")]
    pub all: bool,

    /// Simulate the grasps of this plan (result.json), with its candidate, gripper, tolerance
    /// and seed parameters, and write the model's Q beside the physics.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with_all = [
            "filter_distance", "rho", "angles", "max_angle", "angle_list", "gripper",
            "jaw_width", "jaw_width_abs", "mu", "stroke", "stroke_abs", "jaw_depth",
            "jaw_depth_abs", "approach_gap", "approach_gap_abs", "closing_force",
            "vertex_sigma", "vertex_sigma_abs", "com_sigma", "com_sigma_abs", "seed",
        ]
    )]
    pub from_plan: Option<PathBuf>,

    /// Perturbations per grasp (the plan's first N, drawn from the same streams).
    #[arg(long, short = 'n', value_name = "N", default_value_t = 20)]
    pub perturbations: u64,

    /// Draws tried per perturbation index before it counts as invalid.
    #[arg(long, value_name = "COUNT", default_value_t = 32)]
    pub max_attempts: u32,

    /// Threads (0: all cores). Results do not depend on it.
    #[arg(long, value_name = "T", default_value_t = 0)]
    pub threads: usize,

    #[command(flatten)]
    pub sim: SimArgs,

    /// Output folder (default: grasp-out/<part name>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Print nothing but errors.
    #[arg(long, short = 'q')]
    pub quiet: bool,

    #[command(flatten)]
    pub cluster: ClusterArgs,

    /// With --workers: send speculative copies of straggling shards to idle workers.
    #[arg(long)]
    pub backup: bool,

    #[command(flatten)]
    pub remote: crate::args::RemoteArgs,
}

/// What the run simulates, resolved from the flags or the plan.
struct Selection {
    part: Part,
    candidates: CandidateConfig,
    gripper: Gripper,
    seed: u64,
    /// How many candidates the part has under these parameters (workers check it).
    candidate_count: usize,
    grasps: Vec<Grasp>,
    /// The plan's answer per selected grasp, with `--from-plan`.
    model: Option<Vec<ModelAnswer>>,
}

pub fn run(args: SimulateArgs) -> Result<(), CliError> {
    let started = Instant::now();
    let config = args.sim.config()?;
    if !(1..=MAX_PERTURBATIONS).contains(&args.perturbations) {
        return Err(BadFlags::out_of_range(
            "perturbations",
            args.perturbations,
            format!("from 1 to {MAX_PERTURBATIONS}"),
        )
        .into());
    }
    if !(1..=MAX_DRAW_ATTEMPTS).contains(&args.max_attempts) {
        return Err(BadFlags::out_of_range(
            "max-attempts",
            args.max_attempts,
            format!("from 1 to {MAX_DRAW_ATTEMPTS}"),
        )
        .into());
    }
    check_threads(args.threads)?;
    let cluster = args.cluster.config()?;
    if args.backup && cluster.is_none() && args.remote.coordinator.is_none() {
        return Err(BadFlags::combination(
            "--backup needs --workers, --workers-dns or --coordinator",
        )
        .into());
    }
    let selection = select(&args)?;
    check_size(selection.grasps.len(), args.perturbations)?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("grasp-out").join(safe_folder_name(selection.part.name())));
    check_output_dir(&out_dir)?;
    let job = SimulationJob::new(
        &selection.part,
        selection.grasps.clone(),
        &selection.gripper,
        selection.seed,
        SamplerConfig {
            max_attempts: args.max_attempts,
        },
        config,
    )?;
    let (file, pictures) = match &args.remote.coordinator {
        Some(url) => simulate_remotely(url, &args, &selection, &job)?,
        None => simulate_here_or_on_workers(&args, &selection, &job, cluster, started)?,
    };
    let json = serde_json::to_string_pretty(&file).context("cannot format the simulation")?;
    let json_path = out_dir.join("simulation.json");
    let still_path = out_dir.join("motion.svg");
    let animation_path = out_dir.join("motion-animated.svg");
    let mut files: Vec<(&Path, &[u8])> = vec![(&json_path, json.as_bytes())];
    if let Some((still, animation)) = &pictures {
        files.push((&still_path, still.as_bytes()));
        files.push((&animation_path, animation.as_bytes()));
    }
    write_all_or_nothing(&files)?;
    if !args.quiet {
        print_summary(&file, &out_dir, pictures.is_some());
    }
    Ok(())
}

/// The file and pictures of a run in this process, its perturbations here or on the workers.
fn simulate_here_or_on_workers(
    args: &SimulateArgs,
    selection: &Selection,
    job: &SimulationJob,
    cluster: Option<ClusterConfig>,
    started: Instant,
) -> Result<(SimulationFile, Option<(String, String)>), CliError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .context("cannot start the simulation threads")?;
    let threads = pool.current_num_threads();
    let nominal = pool.install(|| simulate_nominal(job));
    let (tallies, workers) = match cluster {
        None => (pool.install(|| simulate_here(job, args))?, 0),
        Some(cluster) => simulate_on_workers(job, selection, args, cluster)?,
    };
    let from_plan = args.from_plan.as_ref().map(|p| p.display().to_string());
    let file = SimulationReport {
        part: &selection.part,
        job,
        candidates: &selection.candidates,
        seed: selection.seed,
        max_attempts: args.max_attempts,
        perturbations: args.perturbations,
        from_plan: from_plan.as_deref(),
        nominal: &nominal,
        tallies: &tallies,
        model: selection.model.as_deref(),
        threads,
        elapsed: started.elapsed(),
        workers,
    }
    .file();
    Ok((file, motion_pictures(job, &selection.part)))
}

/// Submit the simulation to a coordinator and take its file (the model's answers and the
/// plan's name added here: only this side has the plan) and pictures.
fn simulate_remotely(
    url: &str,
    args: &SimulateArgs,
    selection: &Selection,
    job: &SimulationJob,
) -> Result<(SimulationFile, Option<(String, String)>), CliError> {
    let request = v2::SubmitSimulationRequest {
        part: Some(part_to_wire(&selection.part)),
        parameters: Some(parameters_to_wire(&plan_config(selection, args))),
        grasps: selection.grasps.iter().map(|g| g.id as u32).collect(),
        config: Some(sim_config_to_wire(job.config())),
        backup: args.backup,
        shard_size: args.cluster.shard_size,
        request_id: uuid::Uuid::new_v4().to_string(),
        no_cache: args.remote.no_cache,
    };
    let followed = submit_and_follow(
        url,
        &args.cluster,
        &args.remote,
        args.quiet,
        args.perturbations,
        Submission::Simulation(Box::new(request)),
    )?;
    let Ended::Simulation(result) = followed.ended else {
        return Err(anyhow::anyhow!(
            "job {}: the coordinator answered a simulation with a plan",
            followed.job_id
        )
        .into());
    };
    // Read back before anything is written: a result that is not a simulation file is an error.
    let mut file: SimulationFile = serde_json::from_str(&result.simulation_json)
        .context("the coordinator's result is not a simulation file (docs/result-format.md)")?;
    if file.grasps.len() != selection.grasps.len() {
        return Err(anyhow::anyhow!(
            "the coordinator simulated {} grasps, not the {} asked for",
            file.grasps.len(),
            selection.grasps.len()
        )
        .into());
    }
    if let Some(answers) = &selection.model {
        for (entry, answer) in file.grasps.iter_mut().zip(answers) {
            entry.model = Some(*answer);
        }
    }
    file.parameters.from_plan = args.from_plan.as_ref().map(|p| p.display().to_string());
    let pictures = result.motion_svg.zip(result.motion_animated_svg);
    Ok((file, pictures))
}

/// The planning configuration a simulation's perturbations come from: candidates, gripper,
/// seed, draws, and N in one round.
fn plan_config(selection: &Selection, args: &SimulateArgs) -> PlanConfig {
    PlanConfig {
        candidates: selection.candidates.clone(),
        gripper: selection.gripper,
        schedule: vec![args.perturbations],
        seed: selection.seed,
        sampler: SamplerConfig {
            max_attempts: args.max_attempts,
        },
        ..PlanConfig::default()
    }
}

/// The part, candidates and grasps to simulate: from the flags, or from the plan.
fn select(args: &SimulateArgs) -> Result<Selection, CliError> {
    let Some(plan_path) = &args.from_plan else {
        let part = load_part_with_tolerance(&args.part, &args.model)?;
        let model = args.model.config_for(&part)?;
        let all = generate_candidates(&part, &model.candidates)?.grasps;
        let grasps = match &args.grasp {
            Some(ids) => pick(&all, ids)?,
            None => all.clone(),
        };
        return Ok(Selection {
            part,
            candidates: model.candidates,
            gripper: model.gripper,
            seed: model.seed,
            candidate_count: all.len(),
            grasps,
            model: None,
        });
    };
    let plan = read_plan(plan_path)?;
    let (part, candidates, jaw_width) = planned_part(args, plan_path, &plan)?;
    let parameters = &plan.parameters;
    let all = generate_candidates(&part, &candidates)?.grasps;
    let matches = all.len() == plan.grasps.len()
        && all.iter().zip(&plan.grasps).all(|(mine, theirs)| {
            mine.id == theirs.id
                && (mine.contact.x - theirs.contact[0]).abs() <= 1e-9 * part.r_max()
                && (mine.contact.y - theirs.contact[1]).abs() <= 1e-9 * part.r_max()
        });
    if !matches {
        return Err(BadInput(anyhow::anyhow!(
            "{}: its candidate grasps are not this part's under its own parameters",
            plan_path.display()
        ))
        .into());
    }
    let ids: Vec<usize> = match &args.grasp {
        Some(ids) => ids.clone(),
        None => plan.grasps.iter().map(|g| g.id).collect(),
    };
    let grasps = pick(&all, &ids)?;
    let model = grasps
        .iter()
        .map(|g| {
            let entry = &plan.grasps[g.id];
            ModelAnswer {
                nominal_success: entry.nominal_success,
                q: entry.q,
                q_lower95: entry.q_lower95,
            }
        })
        .collect();
    Ok(Selection {
        part,
        candidates,
        // The plan's own gripper; a plan written before result.json recorded the whole
        // gripper had its jaw width and mu, and the defaults for the rest.
        gripper: parameters.gripper.unwrap_or(Gripper {
            jaw_width,
            mu: parameters.mu,
            ..Gripper::default()
        }),
        seed: parameters.seed,
        candidate_count: all.len(),
        grasps,
        model: Some(model),
    })
}

/// The part a plan was made for (it must be the part file's outline and COM), with the
/// plan's tolerance, and the plan's candidate settings and jaw width.
fn planned_part(
    args: &SimulateArgs,
    plan_path: &Path,
    plan: &ResultFile,
) -> Result<(Part, CandidateConfig, JawWidth), CliError> {
    let loaded = crate::load_part(&args.part.part, &args.part.drawing)?;
    let planned: PartSpec = serde_json::from_value(plan.part.clone())
        .with_context(|| format!("{}: its part is not a part", plan_path.display()))
        .map_err(BadInput)?;
    let planned = Part::from_spec(planned)?;
    if planned.vertices() != loaded.vertices() || planned.com() != loaded.com() {
        return Err(BadInput(anyhow::anyhow!(
            "{} was planned for part {:?} with another outline or COM than {}",
            plan_path.display(),
            planned.name(),
            args.part.part.display()
        ))
        .into());
    }
    let parameters = &plan.parameters;
    let part = loaded.with_tolerance(ToleranceSpec {
        vertex_sigma: Sigma::Absolute(parameters.vertex_sigma),
        com_sigma: Sigma::Absolute(parameters.com_sigma),
    })?;
    let candidates = CandidateConfig {
        filter_distance: parameters.dc,
        density: parameters.rho,
        angles_deg: parameters.angles_deg.clone(),
    };
    let jaw_width: JawWidth = serde_json::from_value(parameters.jaw_width_spec.clone())
        .with_context(|| format!("{}: its jaw width is not a jaw width", plan_path.display()))
        .map_err(BadInput)?;
    Ok((part, candidates, jaw_width))
}

fn read_plan(path: &Path) -> Result<ResultFile, CliError> {
    let text = read_bounded_text(path, MAX_PART_FILE_BYTES)?;
    Ok(serde_json::from_str(&text)
        .with_context(|| {
            format!(
                "{} is not a plan's result file (docs/result-format.md)",
                path.display()
            )
        })
        .map_err(BadInput)?)
}

/// The grasps with these ids, each once, in the order given.
fn pick(all: &[Grasp], ids: &[usize]) -> Result<Vec<Grasp>, BadFlags> {
    let mut picked: Vec<Grasp> = Vec::with_capacity(ids.len());
    for &id in ids {
        let grasp = all.get(id).ok_or_else(|| {
            BadFlags::out_of_range(
                "grasp",
                id,
                format!(
                    "ids from 0 to {} (the part's candidates)",
                    all.len().saturating_sub(1)
                ),
            )
        })?;
        if !picked.iter().any(|g| g.id == id) {
            picked.push(*grasp);
        }
    }
    if picked.is_empty() {
        return Err(BadFlags::Empty {
            flag: "--grasp",
            needs: "at least one candidate id",
        });
    }
    Ok(picked)
}

/// Every grasp on the nominal part, on this machine's threads.
fn simulate_nominal(job: &SimulationJob) -> Vec<SimOutcome> {
    use rayon::prelude::*;
    (0..job.grasps().len())
        .into_par_iter()
        .map(|i| job.simulate_nominal(i, None))
        .collect()
}

/// Every grasp on the perturbations, on this machine's threads, in chunks (for the progress
/// bar; tallies add up the same however the range is cut).
fn simulate_here(job: &SimulationJob, args: &SimulateArgs) -> Result<Vec<GraspTally>, CliError> {
    let bar = crate::progress_bar(args.quiet, args.perturbations, "perturbations");
    let chunk = (2 * rayon::current_num_threads()) as u64;
    let mut tallies = vec![GraspTally::default(); job.grasps().len()];
    let mut first = 0;
    while first < args.perturbations {
        let end = (first + chunk).min(args.perturbations);
        let part = job.simulate_range(first, end, &|| false)?;
        merge_tallies(&mut tallies, &part);
        if let Some(bar) = &bar {
            bar.set_position(end);
        }
        first = end;
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    Ok(tallies)
}

/// Every grasp on the perturbations, sharded over the workers: the same tallies as here
/// (sums of the same per-perturbation outcomes), and how many workers answered.
fn simulate_on_workers(
    job: &SimulationJob,
    selection: &Selection,
    args: &SimulateArgs,
    cluster: ClusterConfig,
) -> Result<(Vec<GraspTally>, u64), CliError> {
    let config = plan_config(selection, args);
    let ids: Vec<usize> = selection.grasps.iter().map(|g| g.id).collect();
    let reduction = if args.backup {
        Reduction::Backup
    } else {
        Reduction::Sync
    };
    let bar = crate::progress_bar(args.quiet, args.perturbations, "perturbations");
    let report = |p: Progress| {
        if let Some(bar) = &bar {
            bar.set_position(p.evaluated);
        }
    };
    let request = SimulationRequest {
        part: &selection.part,
        config: &config,
        candidate_count: selection.candidate_count,
        grasps: &ids,
        sim: job.config(),
    };
    let outcome =
        crate::runtime()?.block_on(simulate_on_cluster(request, &cluster, reduction, &report))?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    let answered = outcome.workers_answered();
    Ok((outcome.tallies, answered))
}

fn print_summary(file: &SimulationFile, out: &Path, pictures: bool) {
    println!(
        "simulated     {} grasps x ({} perturbations + nominal) of {} in {:.1} s ({:.2} ms per grasp, {} threads)",
        file.grasps.len(),
        file.parameters.perturbations,
        file.part,
        file.run.total_ms / 1e3,
        file.run.ms_per_simulation,
        file.run.threads
    );
    let shown = 10.min(file.grasps.len());
    let mut best: Vec<&SimulatedGrasp> = file.grasps.iter().collect();
    best.sort_by(|a, b| b.rate.total_cmp(&a.rate).then(a.id.cmp(&b.id)));
    for g in &best[..shown] {
        let model = g
            .model
            .map_or(String::new(), |m| format!("  model Q {:.3}", m.q));
        println!(
            "grasp {:>5}   physics {:.3} [{:.3}, {:.3}]  nominal {}{model}",
            g.id,
            g.rate,
            g.interval95[0],
            g.interval95[1],
            g.nominal_failure.map_or("held", |p| p.name()),
        );
    }
    if file.grasps.len() > shown {
        println!("(and {} more)", file.grasps.len() - shown);
    }
    println!("wrote         {}", out.join("simulation.json").display());
    if pictures {
        println!(
            "              {} and {}",
            out.join("motion.svg").display(),
            out.join("motion-animated.svg").display()
        );
    }
}
