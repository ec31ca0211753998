//! A planning job's configuration: what it evaluates, its limits, and how it reports.

use crate::candidates::CandidateConfig;
use crate::gripper::Gripper;
use crate::model::{ClosureOptions, Margins};
use crate::params::{InvalidParameter, check_threads};
use crate::sampling::SamplerConfig;

use super::race::RaceConfig;
use super::rounds::MAX_PERTURBATIONS;
use super::thompson::ThompsonConfig;

/// The largest success matrix a job may keep in memory.
pub const MAX_MATRIX_BYTES: u128 = 1 << 30;

/// The most draws one perturbation may take (the first and its redraws): bounds the time one
/// index can cost, whatever the tolerance.
pub const MAX_DRAW_ATTEMPTS: u32 = 256;

/// How a plan spends its perturbations.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Strategy {
    /// The schedule's rounds on the grasps still active: every grasp on every perturbation
    /// (`uniform`, R = 0), or the paper's adaptive elimination (`elimination`, R > 0).
    #[default]
    Schedule,
    /// Certified best-grasp search ([`super::race`]): batched rounds on the contenders until
    /// the leader is certified or the budget is spent; `schedule` is empty and R is 0.
    Race(RaceConfig),
    /// Thompson sampling ([`super::thompson`]): batched rounds on the grasps sampled from
    /// their posteriors until the budget is spent; `schedule` is empty and R is 0.
    Thompson(ThompsonConfig),
}

/// The strategies by the name `--strategy` and result.json give them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StrategyKind {
    Uniform,
    Elimination,
    Race,
    Thompson,
}

impl StrategyKind {
    pub const ALL: [StrategyKind; 4] = [
        StrategyKind::Uniform,
        StrategyKind::Elimination,
        StrategyKind::Race,
        StrategyKind::Thompson,
    ];

    pub fn name(self) -> &'static str {
        match self {
            StrategyKind::Uniform => "uniform",
            StrategyKind::Elimination => "elimination",
            StrategyKind::Race => "race",
            StrategyKind::Thompson => "thompson",
        }
    }
}

impl std::str::FromStr for StrategyKind {
    type Err = InvalidParameter;

    fn from_str(text: &str) -> Result<StrategyKind, InvalidParameter> {
        StrategyKind::ALL
            .into_iter()
            .find(|kind| kind.name() == text)
            .ok_or_else(|| {
                InvalidParameter::new(
                    "strategy",
                    text,
                    "one of uniform, elimination, race, thompson",
                )
            })
    }
}

/// Everything a planning job needs besides the part.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanConfig {
    pub candidates: CandidateConfig,
    pub gripper: Gripper,
    pub margins: Margins,
    pub closure: ClosureOptions,
    /// Perturbations per round, M = (M_1, ..., M_m); N is their sum.
    pub schedule: Vec<u64>,
    /// Fraction R of the active grasps removed after each round but the last, in [0, 1).
    pub elimination: f64,
    pub seed: u64,
    pub sampler: SamplerConfig,
    /// Worker threads for the in-process run (0: all cores).
    pub threads: usize,
    pub strategy: Strategy,
}

impl Default for PlanConfig {
    /// The paper's defaults: N = 100 in one round, no elimination.
    fn default() -> Self {
        PlanConfig {
            candidates: CandidateConfig::default(),
            gripper: Gripper::default(),
            margins: Margins::default(),
            closure: ClosureOptions::default(),
            schedule: vec![super::defaults::PERTURBATIONS],
            elimination: 0.0,
            seed: 1,
            sampler: SamplerConfig::default(),
            threads: 0,
            strategy: Strategy::Schedule,
        }
    }
}

impl PlanConfig {
    /// The pool of `threads` threads (0: one per core) a run in this process computes on.
    pub fn thread_pool(&self) -> Result<rayon::ThreadPool, PlanError> {
        rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads)
            .build()
            .map_err(|e| PlanError::Threads {
                threads: self.threads,
                message: e.to_string(),
            })
    }

    /// N, the total number of perturbations: the schedule's sum, or a search's budget.
    pub fn perturbations(&self) -> u64 {
        match self.strategy {
            Strategy::Schedule => self.schedule.iter().sum(),
            Strategy::Race(race) => race.max_perturbations,
            Strategy::Thompson(thompson) => thompson.max_perturbations,
        }
    }

    /// The strategy by its name.
    pub fn strategy_kind(&self) -> StrategyKind {
        match self.strategy {
            Strategy::Race(_) => StrategyKind::Race,
            Strategy::Thompson(_) => StrategyKind::Thompson,
            Strategy::Schedule if self.elimination > 0.0 => StrategyKind::Elimination,
            Strategy::Schedule => StrategyKind::Uniform,
        }
    }

    /// Rounds known before the job starts: the schedule's; `None` for a search, which
    /// decides after every round whether there is another.
    pub fn fixed_rounds(&self) -> Option<usize> {
        match self.strategy {
            Strategy::Schedule => Some(self.schedule.len()),
            Strategy::Race(_) | Strategy::Thompson(_) => None,
        }
    }

    pub fn validate(&self) -> Result<(), InvalidParameter> {
        self.candidates.validate()?;
        self.gripper.validate()?;
        self.margins.validate()?;
        let searching = match self.strategy {
            Strategy::Schedule => false,
            Strategy::Race(race) => race.validate().map(|()| true)?,
            Strategy::Thompson(thompson) => thompson.validate().map(|()| true)?,
        };
        if searching {
            if !self.schedule.is_empty() || self.elimination != 0.0 {
                return Err(InvalidParameter::new(
                    "strategy",
                    self.strategy_kind().name(),
                    "a search plans its own rounds: no schedule and no elimination",
                ));
            }
            return self.validate_sampling();
        }
        if self.schedule.is_empty() || self.schedule.contains(&0) {
            return Err(InvalidParameter::new(
                "schedule",
                format!("{:?}", self.schedule),
                "every round needs at least one perturbation (N >= 1)",
            ));
        }
        let total = self
            .schedule
            .iter()
            .try_fold(0u64, |acc, &m| acc.checked_add(m));
        if total.is_none_or(|t| t > MAX_PERTURBATIONS) {
            return Err(InvalidParameter::new(
                "perturbations",
                format!("{:?}", self.schedule),
                "at most 100,000,000 perturbations",
            ));
        }
        if !(self.elimination.is_finite() && (0.0..1.0).contains(&self.elimination)) {
            return Err(InvalidParameter::new(
                "elimination",
                self.elimination,
                "the elimination fraction R must be in [0, 1)",
            ));
        }
        self.validate_sampling()
    }

    /// Draws per perturbation and threads, whatever the strategy.
    fn validate_sampling(&self) -> Result<(), InvalidParameter> {
        if !(1..=MAX_DRAW_ATTEMPTS).contains(&self.sampler.max_attempts) {
            return Err(InvalidParameter::new(
                "max-attempts",
                self.sampler.max_attempts,
                "from 1 to 256 draws per perturbation",
            ));
        }
        check_threads(self.threads)
    }
}

/// Progress of a running job, reported after each chunk of perturbations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub evaluated: u64,
    pub total: u64,
}

/// A request to stop a run before its end, shared by the run and whoever may end it (a
/// signal, a progress callback, a user's cancel): cheap to ask, and once made it stays made.
/// A stopped run returns [`PlanError::Stopped`], never a partial result.
#[derive(Debug, Clone, Default)]
pub struct Stop(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl Stop {
    /// Ask the run to stop: it does within one perturbation per thread.
    pub fn request(&self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
    }

    pub fn is_requested(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// What to keep besides the counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlanOutputs {
    pub matrix: bool,
}

/// Why a plan cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Parameter(#[from] InvalidParameter),
    #[error("cannot start {threads} worker threads: {message}")]
    Threads { threads: usize, message: String },
    #[error("internal error: {0}")]
    Internal(String),
    /// The run was asked to stop ([`Stop`]) after `evaluated` of its perturbations.
    #[error("stopped after {evaluated} of {total} perturbations")]
    Stopped { evaluated: u64, total: u64 },
}
