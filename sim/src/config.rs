//! Every constant of the simulation, with its default and its check.
//!
//! The simulation runs in scaled units: lengths in R_max of the nominal part (so one set of
//! defaults fits a 20 mm clip and a 2 m beam), jaw 1's push speed is one R_max per second (so
//! times are travels), and the part's mass is 1. Why each default is what it is: docs/model.md,
//! "The physics yardstick".
//!
//! ```
//! use grasp_sim::config::SimConfig;
//! let config = SimConfig::default();
//! assert!(config.validate().is_ok());
//! assert!(SimConfig { time_step: 0.0, ..config }.validate().is_err());
//! ```

use grasp_core::params::{InvalidParameter, check_range};

use crate::simulate::JawSetup;
use serde::{Deserialize, Serialize};

/// The simulation's parameters. Lengths are in R_max, times in seconds at a push speed of one
/// R_max per second, forces relative to the part's weight on the table times the table's
/// friction (the force it takes to slide the part), unless a field says otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Time step, seconds (jaw 1 travels this many R_max per step).
    pub time_step: f64,
    /// Velocity-solver iterations per step (rapier's `num_solver_iterations`).
    pub solver_iterations: usize,
    /// Support points carrying the part's weight on the table (about this many).
    pub support_points: usize,
    /// The table's friction deceleration mu_table * g, R_max / s^2: how strongly the table holds
    /// the part against the push. Large against the push's own accelerations (quasi-static).
    pub table_friction: f64,
    /// Below this speed (R_max / s) a support point's friction grows linearly with its speed
    /// instead of being full Coulomb friction (the regularisation that keeps explicit friction
    /// stable).
    pub friction_smoothing: f64,
    /// Travel over which the push must be steady to count as settled, R_max.
    pub settle_travel: f64,
    /// Steady: the part turns by at most this much per R_max of jaw travel, radians.
    pub settle_rotation: f64,
    /// Steady: the part slides along the face, or lags the jaw, by at most this fraction of the
    /// push speed.
    pub settle_slip: f64,
    /// Jaw 2's largest closing speed, R_max / s.
    pub close_speed: f64,
    /// The longest squeeze before it counts as not settled, seconds.
    pub max_squeeze_time: f64,
    /// Disturbance force, as a fraction of mu x grip force.
    pub disturbance: f64,
    /// The least disturbance force, as a fraction of the grip force (so a frictionless grasp is
    /// still tested).
    pub min_disturbance: f64,
    /// Disturbance torque = disturbance force x this arm, R_max.
    pub disturbance_arm: f64,
    /// In-plane directions of the disturbance forces (evenly spaced); two torques follow.
    pub disturbance_directions: usize,
    /// How long each disturbance acts, seconds.
    pub disturbance_time: f64,
    /// Held: the part moves at most this far from where the squeeze left it, R_max.
    pub hold_position_tolerance: f64,
    /// Held: the part turns at most this much from where the squeeze left it, degrees.
    pub hold_angle_tolerance_deg: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            time_step: 1.0 / 100.0,
            solver_iterations: 4,
            support_points: 32,
            table_friction: 20.0,
            friction_smoothing: 0.2,
            settle_travel: 0.15,
            settle_rotation: 0.02,
            settle_slip: 0.02,
            close_speed: 1.0,
            max_squeeze_time: 1.0,
            disturbance: 0.25,
            min_disturbance: 0.1,
            disturbance_arm: 0.1,
            disturbance_directions: 8,
            disturbance_time: 0.1,
            hold_position_tolerance: 0.02,
            hold_angle_tolerance_deg: 3.0,
        }
    }
}

/// The most steps one simulated grasp may take: bounds the time of any configuration.
pub const MAX_STEPS: u64 = 1_000_000;

impl SimConfig {
    /// Check every field; the error names the first bad one as the command line spells it.
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        let step = self.time_step;
        check_range("sim-time-step", step, 1e-5, 0.05, "seconds in [1e-5, 0.05]")?;
        let iterations = self.solver_iterations;
        check_count("sim-solver-iterations", iterations, 1, 64, "from 1 to 64")?;
        let points = self.support_points;
        check_count("sim-support-points", points, 1, 4096, "from 1 to 4096")?;
        check_ranges(&self.push_ranges())?;
        check_ranges(&self.squeeze_ranges())?;
        let directions = self.disturbance_directions;
        check_count(
            "sim-disturbance-directions",
            directions,
            0,
            360,
            "from 0 to 360",
        )?;
        check_ranges(&self.hold_ranges())?;
        Ok(())
    }

    /// Check the configuration with a gripper (R_max units): within the simulator's ranges
    /// of the gripper's lengths, and at most [`MAX_STEPS`] steps for one grasp.
    pub fn validate_with(&self, jaws: &JawSetup) -> Result<(), InvalidParameter> {
        self.validate()?;
        check_ranges(&[
            (
                "jaw-depth",
                jaws.depth,
                (1e-3, 10.0),
                "the simulator takes a jaw depth of 0.001 to 10 R_max",
            ),
            (
                "stroke",
                jaws.stroke,
                (1e-2, 100.0),
                "the simulator takes a stroke of 0.01 to 100 R_max",
            ),
            (
                "approach-gap",
                jaws.approach_gap,
                (0.0, 1.0),
                "the simulator takes an approach gap of 0 to 1 R_max",
            ),
        ])?;
        if self.step_budget(jaws) > MAX_STEPS {
            return Err(InvalidParameter::new(
                "sim-time-step",
                self.time_step,
                "coarse enough that one grasp takes at most 1000000 steps",
            ));
        }
        Ok(())
    }

    /// The table's and the push's settings with their ranges, in the order they are checked.
    fn push_ranges(&self) -> [RangeCheck; 5] {
        [
            (
                "sim-table-friction",
                self.table_friction,
                (1e-3, 1e4),
                "in [0.001, 10000]",
            ),
            (
                "sim-friction-smoothing",
                self.friction_smoothing,
                (1e-6, 1.0),
                "in [1e-6, 1]",
            ),
            (
                "sim-settle-travel",
                self.settle_travel,
                (1e-3, 10.0),
                "R_max in [0.001, 10]",
            ),
            (
                "sim-settle-rotation",
                self.settle_rotation,
                (1e-6, 10.0),
                "in [1e-6, 10]",
            ),
            (
                "sim-settle-slip",
                self.settle_slip,
                (1e-6, 1.0),
                "in [1e-6, 1]",
            ),
        ]
    }

    /// The squeeze's and the disturbances' settings with their ranges.
    fn squeeze_ranges(&self) -> [RangeCheck; 5] {
        let squeeze_time = self.max_squeeze_time;
        [
            (
                "sim-close-speed",
                self.close_speed,
                (1e-3, 100.0),
                "in [0.001, 100]",
            ),
            (
                "sim-max-squeeze-time",
                squeeze_time,
                (1e-3, 100.0),
                "seconds in [0.001, 100]",
            ),
            (
                "sim-disturbance",
                self.disturbance,
                (0.0, 10.0),
                "in [0, 10]",
            ),
            (
                "sim-min-disturbance",
                self.min_disturbance,
                (0.0, 10.0),
                "in [0, 10]",
            ),
            (
                "sim-disturbance-arm",
                self.disturbance_arm,
                (0.0, 10.0),
                "R_max in [0, 10]",
            ),
        ]
    }

    /// The hold test's settings with their ranges.
    fn hold_ranges(&self) -> [RangeCheck; 3] {
        let (time, position) = (self.disturbance_time, self.hold_position_tolerance);
        let angle = self.hold_angle_tolerance_deg;
        [
            (
                "sim-disturbance-time",
                time,
                (0.0, 100.0),
                "seconds in [0, 100]",
            ),
            (
                "sim-hold-position-tolerance",
                position,
                (1e-6, 10.0),
                "R_max in [1e-6, 10]",
            ),
            (
                "sim-hold-angle-tolerance",
                angle,
                (1e-6, 180.0),
                "degrees in [1e-6, 180]",
            ),
        ]
    }

    /// The most steps one grasp can take under this configuration with these jaws.
    pub fn step_budget(&self, jaws: &JawSetup) -> u64 {
        let travel = jaws.stroke + 4.0 + jaws.approach_gap;
        let hold = (self.disturbance_directions + 2) as f64 * self.disturbance_time;
        ((travel + self.max_squeeze_time + hold) / self.time_step).ceil() as u64
    }

    /// Steps that cover `seconds` (at least one).
    pub(crate) fn steps(&self, seconds: f64) -> u64 {
        ((seconds / self.time_step).round() as u64).max(1)
    }
}

/// A setting's name, value, inclusive range and what it accepts.
type RangeCheck = (&'static str, f64, (f64, f64), &'static str);

/// [`check_range`] on each `(name, value, (lo, hi), accepts)` in order: the first bad one.
fn check_ranges(checks: &[RangeCheck]) -> Result<(), InvalidParameter> {
    for &(name, value, (lo, hi), accepts) in checks {
        check_range(name, value, lo, hi, accepts)?;
    }
    Ok(())
}

fn check_count(
    name: &'static str,
    value: usize,
    lo: usize,
    hi: usize,
    expected: &'static str,
) -> Result<(), InvalidParameter> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(InvalidParameter::new(name, value, expected))
    }
}
