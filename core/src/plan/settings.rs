//! A plan's parameters as a user gives them, every one optional, and the one place where the
//! defaults are applied: [`PlanSettings::resolve`]. The command line, the v2 wire API and the
//! Python package all build a `PlanSettings` from what their user set and resolve it here, so a
//! default, a combination rule and its message exist once.
//!
//! ```
//! use grasp_core::plan::{PlanConfig, PlanSettings};
//!
//! // Nothing given: the paper's defaults.
//! assert_eq!(PlanSettings::default().resolve().unwrap(), PlanConfig::default());
//!
//! let config = PlanSettings { perturbations: Some(500), mu: Some(0.5), ..Default::default() }
//!     .resolve()
//!     .unwrap();
//! assert_eq!((config.perturbations(), config.gripper.mu), (500, 0.5));
//! ```

use crate::candidates::{CandidateConfig, MAX_ANGLES, evenly_spaced_angles};
use crate::gripper::{Gripper, GripperSpec, JawWidth, Length};
use crate::model::{ClosureOptions, Margins};
use crate::params::InvalidParameter;
use crate::sampling::SamplerConfig;

use super::config::{PlanConfig, Strategy, StrategyKind};
use super::race::RaceConfig;
use super::thompson::ThompsonConfig;

/// The defaults that [`PlanConfig::default`] does not hold as one field: how the default angle
/// grid is made, and N.
pub mod defaults {
    pub use crate::candidates::{
        DEFAULT_ANGLE_COUNT as ANGLE_COUNT, DEFAULT_MAX_ANGLE_DEG as MAX_ANGLE_DEG,
    };
    /// N, the paper's default, in one round.
    pub const PERTURBATIONS: u64 = 100;
}

/// Every parameter of a plan, each `None` when its user left it to the default. Field names are
/// the command line's flags (`--dc`, `--rho`, `--mu`, ...), which are also the wire's and
/// result.json's names.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlanSettings {
    /// Filtering distance d_C, fraction of R_max (default 0).
    pub dc: Option<f64>,
    /// Sample density rho (default 1.5).
    pub rho: Option<f64>,
    /// Number of approach angles evenly over +-`max_angle` (default 5).
    pub angles: Option<usize>,
    /// Largest approach angle magnitude for `angles`, degrees (default 15).
    pub max_angle: Option<f64>,
    /// Explicit approach angles, degrees: excludes `angles` and `max_angle`.
    pub angle_list: Option<Vec<f64>>,
    /// Jaw width, fraction of D_max (default 0.25): excludes `jaw_width_abs`.
    pub jaw_width: Option<f64>,
    /// Jaw width in part units.
    pub jaw_width_abs: Option<f64>,
    /// Friction coefficient mu (default 0.7).
    pub mu: Option<f64>,
    /// The gripper's other numbers ([`crate::gripper`]): each length a fraction of R_max or,
    /// in its `_abs` form, a length in part units (not both).
    pub jaw_depth: Option<f64>,
    pub jaw_depth_abs: Option<f64>,
    pub stroke: Option<f64>,
    pub stroke_abs: Option<f64>,
    pub approach_gap: Option<f64>,
    pub approach_gap_abs: Option<f64>,
    pub closing_force: Option<f64>,
    /// Contact-detection length tolerance, fraction of R_max (default 1e-9, at most 1e-3).
    pub length_tolerance: Option<f64>,
    /// Length margin, fraction of R_max (default 0.01).
    pub length_margin: Option<f64>,
    /// Angle margin, degrees (default 0.5).
    pub angle_margin: Option<f64>,
    /// Try slip closure (default off).
    pub slip_closure: Option<bool>,
    /// The paper's strict vertex closure (default off).
    pub strict_vertex_closure: Option<bool>,
    /// N in one round (default 100); with `schedule`, it must equal the schedule's sum.
    pub perturbations: Option<u64>,
    /// Perturbations per round, M_1, M_2, ...
    pub schedule: Option<Vec<u64>>,
    /// Fraction R of the active grasps removed after each round but the last (default 0).
    pub elimination: Option<f64>,
    /// Job seed (default 1).
    pub seed: Option<u64>,
    /// Draws tried per perturbation index (default 32).
    pub max_attempts: Option<u32>,
    /// Threads for an in-process run (default 0: all cores).
    pub threads: Option<usize>,
    /// How the plan spends its perturbations (default: uniform, or elimination when R > 0).
    pub strategy: Option<StrategyKind>,
    /// A race's settings (defaults `RaceConfig::default()`): only with `strategy` race.
    pub epsilon: Option<f64>,
    pub delta: Option<f64>,
    /// Grasps per round of Thompson sampling (default `ThompsonConfig::default()`).
    pub top: Option<usize>,
    /// Perturbations per round and the budget, of a race or Thompson sampling (each with its
    /// own defaults).
    pub batch: Option<u64>,
    pub max_perturbations: Option<u64>,
}

impl PlanSettings {
    /// The configuration these settings give, defaults applied, checked whole.
    pub fn resolve(&self) -> Result<PlanConfig, InvalidParameter> {
        let defaults = PlanConfig::default();
        let (strategy, schedule, elimination) = self.strategy()?;
        let config = PlanConfig {
            candidates: CandidateConfig {
                filter_distance: self.dc.unwrap_or(defaults.candidates.filter_distance),
                density: self.rho.unwrap_or(defaults.candidates.density),
                angles_deg: self.angles_deg()?,
            },
            gripper: self.gripper()?,
            margins: Margins {
                length_tolerance: self
                    .length_tolerance
                    .unwrap_or(defaults.margins.length_tolerance),
                length_margin: self.length_margin.unwrap_or(defaults.margins.length_margin),
                angle_margin_deg: self
                    .angle_margin
                    .unwrap_or(defaults.margins.angle_margin_deg),
            },
            closure: ClosureOptions {
                slip: self.slip_closure.unwrap_or(defaults.closure.slip),
                strict_vertex: self
                    .strict_vertex_closure
                    .unwrap_or(defaults.closure.strict_vertex),
            },
            schedule,
            elimination,
            seed: self.seed.unwrap_or(defaults.seed),
            sampler: SamplerConfig {
                max_attempts: self.max_attempts.unwrap_or(defaults.sampler.max_attempts),
            },
            threads: self.threads.unwrap_or(defaults.threads),
            strategy,
        };
        config.validate()?;
        Ok(config)
    }

    /// The strategy with its schedule and elimination fraction: a flag that belongs to another
    /// strategy than the one asked for is refused, naming it.
    fn strategy(&self) -> Result<(Strategy, Vec<u64>, f64), InvalidParameter> {
        let kind = match self.strategy {
            Some(kind) => kind,
            None if self.elimination.is_some_and(|r| r > 0.0) => StrategyKind::Elimination,
            None => StrategyKind::Uniform,
        };
        self.check_flags_belong_to(kind)?;
        let strategy = match kind {
            StrategyKind::Race => {
                let d = RaceConfig::default();
                Strategy::Race(RaceConfig {
                    epsilon: self.epsilon.unwrap_or(d.epsilon),
                    delta: self.delta.unwrap_or(d.delta),
                    batch: self.batch.unwrap_or(d.batch),
                    max_perturbations: self.max_perturbations.unwrap_or(d.max_perturbations),
                })
            }
            StrategyKind::Thompson => {
                let d = ThompsonConfig::default();
                Strategy::Thompson(ThompsonConfig {
                    batch: self.batch.unwrap_or(d.batch),
                    top: self.top.unwrap_or(d.top),
                    max_perturbations: self.max_perturbations.unwrap_or(d.max_perturbations),
                })
            }
            StrategyKind::Uniform | StrategyKind::Elimination => {
                let (schedule, elimination) = self.schedule_of(kind)?;
                return Ok((Strategy::Schedule, schedule, elimination));
            }
        };
        Ok((strategy, Vec::new(), 0.0))
    }

    /// Refuse, naming it, the first flag given that belongs to another strategy than `kind`.
    fn check_flags_belong_to(&self, kind: StrategyKind) -> Result<(), InvalidParameter> {
        let shown = |value: Option<f64>| value.map(|v| v.to_string());
        let race = &[StrategyKind::Race][..];
        let searches = &[StrategyKind::Race, StrategyKind::Thompson][..];
        let race_only = "goes with --strategy race";
        let either_search = "goes with --strategy race or thompson";
        // Each flag with the strategies it goes with and the words that say so.
        let owned: [(&'static str, Option<String>, &[StrategyKind], &'static str); 5] = [
            ("epsilon", shown(self.epsilon), race, race_only),
            ("delta", shown(self.delta), race, race_only),
            (
                "top",
                self.top.map(|v| v.to_string()),
                &[StrategyKind::Thompson],
                "goes with --strategy thompson",
            ),
            (
                "batch",
                self.batch.map(|v| v.to_string()),
                searches,
                either_search,
            ),
            (
                "max-perturbations",
                self.max_perturbations.map(|v| v.to_string()),
                searches,
                either_search,
            ),
        ];
        if let Some((name, Some(value), _, expected)) = owned
            .into_iter()
            .find(|(_, value, kinds, _)| value.is_some() && !kinds.contains(&kind))
        {
            return Err(InvalidParameter::new(name, value, expected));
        }
        if !matches!(kind, StrategyKind::Race | StrategyKind::Thompson) {
            return Ok(());
        }
        let schedule_flags = [
            ("perturbations", self.perturbations.map(|v| v.to_string())),
            ("schedule", self.schedule.as_deref().map(format_list)),
            ("elimination", self.elimination.map(|v| v.to_string())),
        ];
        match schedule_flags.into_iter().find(|(_, v)| v.is_some()) {
            Some((name, Some(value))) => Err(InvalidParameter::new(
                name,
                value,
                "goes with --strategy uniform or elimination: a search plans its own rounds, within --max-perturbations",
            )),
            _ => Ok(()),
        }
    }

    /// A fixed schedule's rounds and elimination fraction, for uniform or elimination.
    fn schedule_of(&self, kind: StrategyKind) -> Result<(Vec<u64>, f64), InvalidParameter> {
        let elimination = self
            .elimination
            .unwrap_or(PlanConfig::default().elimination);
        match kind {
            StrategyKind::Uniform if elimination > 0.0 => Err(InvalidParameter::new(
                "elimination",
                elimination,
                "--strategy uniform removes no grasp: use --strategy elimination",
            )),
            StrategyKind::Elimination if elimination.is_nan() || elimination <= 0.0 => {
                Err(InvalidParameter::new(
                    "elimination",
                    elimination,
                    "--strategy elimination needs -R above 0, the fraction removed per round",
                ))
            }
            _ => Ok((self.schedule()?, elimination)),
        }
    }

    fn angles_deg(&self) -> Result<Vec<f64>, InvalidParameter> {
        if let Some(list) = &self.angle_list {
            if self.angles.is_some() || self.max_angle.is_some() {
                return Err(InvalidParameter::new(
                    "angle-list",
                    format_list(list),
                    "an explicit angle list excludes angles and max-angle (a count over a range)",
                ));
            }
            return Ok(list.clone());
        }
        let count = self.angles.unwrap_or(defaults::ANGLE_COUNT);
        // Checked before the grid is made: a huge count must not allocate. The angles
        // themselves (at least one, each inside +-90) are checked with the rest.
        if count > MAX_ANGLES {
            return Err(InvalidParameter::new(
                "angles",
                count,
                "at most 1000 approach angles",
            ));
        }
        let max_angle = self.max_angle.unwrap_or(defaults::MAX_ANGLE_DEG);
        Ok(evenly_spaced_angles(count, max_angle))
    }

    /// Fill every gripper setting left unset from the fields `gripper` gives (a gripper
    /// file's, or a part file's `gripper`): what was set keeps precedence over the file, the
    /// file over the defaults.
    pub fn fill_gripper_from(&mut self, gripper: &GripperSpec) {
        /// A relative-or-absolute pair of settings, filled when neither is set.
        fn fill(pair: (&mut Option<f64>, &mut Option<f64>), given: Option<(f64, bool)>) {
            if let (None, None, Some((number, absolute))) = (&pair.0, &pair.1, given) {
                *if absolute { pair.1 } else { pair.0 } = Some(number);
            }
        }
        let length = |length: Length| match length {
            Length::FractionOfRMax(f) => (f, false),
            Length::Absolute(a) => (a, true),
        };
        fill(
            (&mut self.jaw_width, &mut self.jaw_width_abs),
            gripper.jaw_width.map(|width| match width {
                JawWidth::FractionOfDMax(f) => (f, false),
                JawWidth::Absolute(a) => (a, true),
            }),
        );
        fill(
            (&mut self.jaw_depth, &mut self.jaw_depth_abs),
            gripper.jaw_depth.map(length),
        );
        fill(
            (&mut self.stroke, &mut self.stroke_abs),
            gripper.stroke.map(length),
        );
        fill(
            (&mut self.approach_gap, &mut self.approach_gap_abs),
            gripper.approach_gap.map(length),
        );
        self.closing_force = self.closing_force.or(gripper.closing_force);
        self.mu = self.mu.or(gripper.mu);
    }

    /// The gripper: what was set, the defaults for the rest, checked whole.
    fn gripper(&self) -> Result<Gripper, InvalidParameter> {
        let defaults = Gripper::default();
        let jaw_width = match (self.jaw_width, self.jaw_width_abs) {
            (Some(fraction), Some(_)) => Err(InvalidParameter::new(
                "jaw-width",
                fraction,
                "a jaw width is a fraction of D_max or a length (jaw-width-abs), not both",
            )),
            (_, Some(length)) => Ok(JawWidth::Absolute(length)),
            (Some(fraction), None) => Ok(JawWidth::FractionOfDMax(fraction)),
            (None, None) => Ok(defaults.jaw_width),
        }?;
        let length = |(fraction, absolute): (Option<f64>, Option<f64>),
                      name: &'static str,
                      both: &'static str,
                      default: Length| match (fraction, absolute) {
            (Some(fraction), Some(_)) => Err(InvalidParameter::new(name, fraction, both)),
            (_, Some(absolute)) => Ok(Length::Absolute(absolute)),
            (Some(fraction), None) => Ok(Length::FractionOfRMax(fraction)),
            (None, None) => Ok(default),
        };
        let gripper = Gripper {
            jaw_width,
            jaw_depth: length(
                (self.jaw_depth, self.jaw_depth_abs),
                "jaw-depth",
                "a jaw depth is a fraction of R_max or a length (jaw-depth-abs), not both",
                defaults.jaw_depth,
            )?,
            stroke: length(
                (self.stroke, self.stroke_abs),
                "stroke",
                "a stroke is a fraction of R_max or a length (stroke-abs), not both",
                defaults.stroke,
            )?,
            approach_gap: length(
                (self.approach_gap, self.approach_gap_abs),
                "approach-gap",
                "an approach gap is a fraction of R_max or a length (approach-gap-abs), not both",
                defaults.approach_gap,
            )?,
            closing_force: self.closing_force.unwrap_or(defaults.closing_force),
            mu: self.mu.unwrap_or(defaults.mu),
        };
        gripper.validate()?;
        Ok(gripper)
    }

    fn schedule(&self) -> Result<Vec<u64>, InvalidParameter> {
        match (&self.schedule, self.perturbations) {
            (None, n) => Ok(vec![n.unwrap_or(defaults::PERTURBATIONS)]),
            (Some(schedule), None) => Ok(schedule.clone()),
            (Some(schedule), Some(n)) => {
                let sum = schedule.iter().try_fold(0u64, |s, &m| s.checked_add(m));
                if sum == Some(n) {
                    Ok(schedule.clone())
                } else {
                    Err(InvalidParameter::new(
                        "perturbations",
                        format!("{n} with schedule {}", format_list(schedule)),
                        "N must equal the sum of the schedule when both are given",
                    ))
                }
            }
        }
    }
}

fn format_list<T: ToString>(values: &[T]) -> String {
    let listed: Vec<String> = values.iter().map(T::to_string).collect();
    listed.join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error(settings: PlanSettings) -> &'static str {
        settings.resolve().expect_err("refused").name
    }

    #[test]
    fn nothing_given_is_the_papers_defaults() {
        let config = PlanSettings::default()
            .resolve()
            .expect("defaults are valid");
        assert_eq!(config, PlanConfig::default());
        assert_eq!(
            config.candidates.angles_deg,
            evenly_spaced_angles(defaults::ANGLE_COUNT, defaults::MAX_ANGLE_DEG)
        );
        assert_eq!(config.perturbations(), defaults::PERTURBATIONS);
    }

    #[test]
    fn every_setting_given_lands_in_its_field() {
        let config = PlanSettings {
            dc: Some(0.05),
            rho: Some(2.0),
            angles: Some(3),
            max_angle: Some(10.0),
            jaw_width_abs: Some(12.5),
            mu: Some(0.4),
            length_tolerance: Some(1e-6),
            length_margin: Some(0.02),
            angle_margin: Some(1.0),
            slip_closure: Some(true),
            strict_vertex_closure: Some(true),
            schedule: Some(vec![10, 20]),
            perturbations: Some(30),
            elimination: Some(0.5),
            seed: Some(9),
            max_attempts: Some(4),
            threads: Some(2),
            ..PlanSettings::default()
        }
        .resolve()
        .expect("valid");
        assert_eq!(config.candidates.filter_distance, 0.05);
        assert_eq!(config.candidates.density, 2.0);
        assert_eq!(config.candidates.angles_deg, vec![-10.0, 0.0, 10.0]);
        assert_eq!(config.gripper.jaw_width, JawWidth::Absolute(12.5));
        assert_eq!(config.gripper.mu, 0.4);
        assert_eq!(config.margins.length_tolerance, 1e-6);
        assert_eq!(config.margins.length_margin, 0.02);
        assert_eq!(config.margins.angle_margin_deg, 1.0);
        assert!(config.closure.slip && config.closure.strict_vertex);
        assert_eq!(config.schedule, vec![10, 20]);
        assert_eq!(config.elimination, 0.5);
        assert_eq!(config.seed, 9);
        assert_eq!(config.sampler.max_attempts, 4);
        assert_eq!(config.threads, 2);
    }

    #[test]
    fn an_angle_list_is_the_grid_and_excludes_a_count() {
        let list = PlanSettings {
            angle_list: Some(vec![-5.0, 5.0]),
            ..PlanSettings::default()
        };
        assert_eq!(
            list.resolve().expect("valid").candidates.angles_deg,
            vec![-5.0, 5.0]
        );
        for settings in [
            PlanSettings {
                angles: Some(3),
                ..list.clone()
            },
            PlanSettings {
                max_angle: Some(3.0),
                ..list.clone()
            },
        ] {
            assert_eq!(error(settings), "angle-list");
        }
    }

    #[test]
    fn a_huge_angle_count_is_refused_before_the_grid_is_made() {
        for count in [0, MAX_ANGLES + 1, usize::MAX] {
            let settings = PlanSettings {
                angles: Some(count),
                ..PlanSettings::default()
            };
            assert_eq!(error(settings), "angles", "{count}");
        }
        let beyond_a_right_angle = PlanSettings {
            max_angle: Some(90.0),
            ..PlanSettings::default()
        };
        assert_eq!(error(beyond_a_right_angle), "angles");
    }

    #[test]
    fn both_jaw_widths_are_refused() {
        let settings = PlanSettings {
            jaw_width: Some(0.3),
            jaw_width_abs: Some(3.0),
            ..PlanSettings::default()
        };
        assert_eq!(error(settings), "jaw-width");
    }

    #[test]
    fn n_must_agree_with_the_schedule() {
        let settings = PlanSettings {
            perturbations: Some(31),
            schedule: Some(vec![10, 20]),
            ..PlanSettings::default()
        };
        let refused = settings.resolve().expect_err("refused");
        assert_eq!(refused.name, "perturbations");
        assert!(
            refused.to_string().contains("31 with schedule 10,20"),
            "{refused}"
        );
        let overflowing = PlanSettings {
            perturbations: Some(1),
            schedule: Some(vec![u64::MAX, 2]),
            ..PlanSettings::default()
        };
        assert_eq!(error(overflowing), "perturbations");
    }

    #[test]
    fn each_strategy_takes_its_own_flags_and_refuses_the_others() {
        let race = PlanSettings {
            strategy: Some(StrategyKind::Race),
            epsilon: Some(0.05),
            ..PlanSettings::default()
        }
        .resolve()
        .expect("a race");
        let Strategy::Race(config) = race.strategy else {
            panic!("{:?}", race.strategy);
        };
        assert_eq!(config.epsilon, 0.05);
        assert_eq!(config.delta, RaceConfig::default().delta);
        assert_eq!(
            race.perturbations(),
            RaceConfig::default().max_perturbations
        );
        assert_eq!(race.strategy_kind(), StrategyKind::Race);
        let thompson = PlanSettings {
            strategy: Some(StrategyKind::Thompson),
            top: Some(3),
            batch: Some(10),
            ..PlanSettings::default()
        }
        .resolve()
        .expect("thompson");
        assert_eq!(
            thompson.strategy,
            Strategy::Thompson(ThompsonConfig {
                top: 3,
                batch: 10,
                max_perturbations: ThompsonConfig::default().max_perturbations,
            })
        );
        assert_eq!(thompson.fixed_rounds(), None);
        // R alone means elimination, as before there was a --strategy.
        let eliminating = PlanSettings {
            elimination: Some(0.5),
            schedule: Some(vec![10, 20]),
            ..PlanSettings::default()
        }
        .resolve()
        .expect("elimination");
        assert_eq!(eliminating.strategy_kind(), StrategyKind::Elimination);
        let mixed = [
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Race),
                    perturbations: Some(100),
                    ..PlanSettings::default()
                },
                "perturbations",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Race),
                    elimination: Some(0.0),
                    ..PlanSettings::default()
                },
                "elimination",
            ),
            (
                PlanSettings {
                    epsilon: Some(0.1),
                    ..PlanSettings::default()
                },
                "epsilon",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Elimination),
                    max_perturbations: Some(100),
                    elimination: Some(0.5),
                    ..PlanSettings::default()
                },
                "max-perturbations",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Uniform),
                    elimination: Some(0.5),
                    ..PlanSettings::default()
                },
                "elimination",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Elimination),
                    ..PlanSettings::default()
                },
                "elimination",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Race),
                    delta: Some(1.0),
                    ..PlanSettings::default()
                },
                "delta",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Race),
                    batch: Some(50),
                    max_perturbations: Some(40),
                    ..PlanSettings::default()
                },
                "max-perturbations",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Race),
                    top: Some(3),
                    ..PlanSettings::default()
                },
                "top",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Thompson),
                    epsilon: Some(0.1),
                    ..PlanSettings::default()
                },
                "epsilon",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Thompson),
                    schedule: Some(vec![10]),
                    ..PlanSettings::default()
                },
                "schedule",
            ),
            (
                PlanSettings {
                    strategy: Some(StrategyKind::Thompson),
                    top: Some(0),
                    ..PlanSettings::default()
                },
                "top",
            ),
            (
                PlanSettings {
                    batch: Some(10),
                    ..PlanSettings::default()
                },
                "batch",
            ),
        ];
        for (settings, name) in mixed {
            assert_eq!(error(settings.clone()), name, "{settings:?}");
        }
    }

    #[test]
    fn given_values_are_still_checked() {
        let settings = PlanSettings {
            mu: Some(-1.0),
            ..PlanSettings::default()
        };
        assert_eq!(error(settings), "mu");
        let settings = PlanSettings {
            perturbations: Some(0),
            ..PlanSettings::default()
        };
        assert_eq!(error(settings), "schedule");
    }
}
