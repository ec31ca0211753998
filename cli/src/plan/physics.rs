//! `grasp plan --judge physics`: the physics race beside the model's plan, on the same
//! perturbations, in this process or through the workers; its part of `result.json`, of the
//! whisker diagram and of the summary.

use std::time::{Duration, Instant};

use grasp_coordinator::report::physics::PhysicsEntry;
use grasp_coordinator::scheduler::{ClusterConfig, plan_by_physics_on_cluster};
use grasp_core::plan::{Progress, Stop};
use grasp_sim::config::SimConfig;
use grasp_sim::plan::{PhysicsJob, PhysicsPlan, plan_by_physics};

use super::{PlanArgs, reduction};
use crate::CliError;

/// A finished physics plan and what it ran on.
pub struct Judged {
    pub plan: PhysicsPlan,
    pub sim: SimConfig,
    pub elapsed: Duration,
}

/// Run the physics race of `job` (the plan's candidates, gripper, seed and draws; the race
/// of [`grasp_sim::plan::physics_race_config`]), here or on the workers of `cluster`.
pub fn judge(
    args: &PlanArgs,
    job: &PhysicsJob,
    cluster: Option<ClusterConfig>,
) -> Result<Judged, CliError> {
    let race = job.race();
    let bar = crate::progress_bar(
        args.quiet,
        race.max_perturbations,
        "perturbations in physics",
    );
    let report = |p: Progress| {
        if let Some(bar) = &bar {
            bar.set_position(p.evaluated);
        }
    };
    let started = Instant::now();
    let plan = match cluster {
        None => plan_by_physics(job, &report, &Stop::default())?,
        Some(cluster) => {
            let reduction = reduction(args, job.config())?;
            crate::runtime()?
                .block_on(plan_by_physics_on_cluster(
                    job, &cluster, reduction, &report,
                ))?
                .plan
        }
    };
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    Ok(Judged {
        plan,
        sim: *job.sim(),
        elapsed: started.elapsed(),
    })
}

/// The physics' lines of the summary: the grasp each judge chooses, with P and Q, the race,
/// and the model errors.
pub fn print_summary(entry: &PhysicsEntry, candidates: usize) {
    let line = |what: &str, choice: &grasp_coordinator::report::physics::PhysicsChoice| {
        println!(
            "{what:<13} #{}: P {:.3} (95% {:.3}-{:.3}), Q {:.3} (95% lower {:.3})",
            choice.id,
            choice.p,
            choice.p_interval95[0],
            choice.p_interval95[1],
            choice.q,
            choice.q_lower95
        );
    };
    line("physics g*", &entry.best);
    if let Some(model) = &entry.model_best {
        line("model's g*", model);
    }
    let race = &entry.race;
    let proved = if race.certified {
        format!(
            "certified within epsilon {} (delta {})",
            race.epsilon, race.delta
        )
    } else {
        "budget spent, not certified".to_owned()
    };
    println!(
        "physics race  {proved}: {} rounds, {} perturbations, {} simulations in {:.1} s",
        race.rounds,
        race.perturbations,
        entry.simulations,
        entry.simulation_ms / 1e3
    );
    println!(
        "model errors  {} of {candidates} grasps have Q above P's 95% upper bound",
        entry.model_errors
    );
}
