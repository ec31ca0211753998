//! The limits both sides of the Worker contract share: what a coordinator may ask of a worker
//! in one shard, and the shard settings' defaults and ranges. The worker refuses a shard past
//! them, and the scheduler, the service and every client check them before any work, all
//! against these constants, so the two sides cannot disagree.

/// Largest shard one request may ask for (perturbation rows).
pub const MAX_SHARD_ROWS: u64 = 10_000_000;

/// The most simulated grasps (grasps x perturbations) one shard may ask for: a few minutes of
/// one core, so no request holds a slot for long (the caller's deadline and abandonment stop
/// it sooner).
pub const MAX_SHARD_SIMULATIONS: u64 = 100_000;

/// The most grasp evaluations (tolerances x rows) one tolerance shard may ask for: seconds of
/// one core at worst, so no request holds a slot for long (the caller's deadline and
/// abandonment stop it sooner).
pub const MAX_SHARD_TOLERANCE_EVALUATIONS: u64 = 10_000_000;

/// The most tolerances one tolerance shard may estimate Q at.
pub const MAX_SHARD_TOLERANCES: usize = 4096;

/// The last perturbation index (exclusive) a tolerance shard may ask for: an allocation's
/// search, validation and certificate at their largest.
pub const MAX_TOLERANCE_INDEX: u64 = grasp_core::tolerance_allocation::MAX_SEARCH_PERTURBATIONS
    + 2 * grasp_core::tolerance_allocation::MAX_CHECK_PERTURBATIONS;

/// Perturbation rows per shard unless a job or the coordinator says otherwise.
pub const DEFAULT_SHARD_SIZE: u64 = 25;

/// Attempts per shard before a job fails, by default, and at most.
pub const DEFAULT_SHARD_ATTEMPTS: u32 = 4;
pub const MAX_SHARD_ATTEMPTS: u32 = 100;

/// A shard size outside `1..=MAX_SHARD_ROWS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum InvalidShardSize {
    #[error("at least one row per shard")]
    Zero,
    #[error("at most {MAX_SHARD_ROWS} rows per shard")]
    TooLarge,
}

/// The one check of a shard size: one row at least, and no more than a worker takes.
pub fn check_shard_size(rows: u64) -> Result<u64, InvalidShardSize> {
    match rows {
        0 => Err(InvalidShardSize::Zero),
        rows if rows > MAX_SHARD_ROWS => Err(InvalidShardSize::TooLarge),
        rows => Ok(rows),
    }
}

/// The work a coordinator puts in one plan shard at most, in evaluation units (one grasp
/// evaluated on one perturbation; one draw of a polygon of n vertices costs about n / 2 of
/// them, measured): about a quarter of a second of one core. No shard holds a worker slot
/// for longer, so the jobs sharing a worker take turns within a second, whatever shard size
/// one asked for; at the default shard size (25 rows) it only cuts rows that cost many draws.
pub const SHARD_WORK_UNITS: u64 = 500_000;

/// Simulated grasps a coordinator puts in one shard at most: a few seconds of one core (the
/// worker itself takes up to [`MAX_SHARD_SIMULATIONS`]).
pub const SHARD_SIMULATIONS: u64 = 1_000;

/// The most rows a coordinator puts in one plan shard over `active` grasps of a part of
/// `vertices` vertices drawn up to `max_attempts` times per row (the worst case: every draw
/// rejected): [`SHARD_WORK_UNITS`] of work, one row at least.
pub fn plan_shard_rows(active: usize, max_attempts: u32, vertices: usize) -> u64 {
    let draw = (vertices as u64 / 2).max(1);
    let row = (active as u64).saturating_add(u64::from(max_attempts.max(1)).saturating_mul(draw));
    (SHARD_WORK_UNITS / row.max(1)).clamp(1, MAX_SHARD_ROWS)
}

/// What one row (perturbation index) of a plan shard on `active` grasps of a part of
/// `vertices` vertices costs in evaluation units, expected: its evaluations and one draw.
pub fn plan_row_units(active: usize, vertices: usize) -> u64 {
    (active as u64).saturating_add((vertices as u64 / 2).max(1))
}

/// What one row of a tolerance shard at `tolerances` tolerances costs, expected: a draw and
/// an evaluation per tolerance.
pub fn tolerance_row_units(tolerances: usize, vertices: usize) -> u64 {
    plan_row_units(1, vertices).saturating_mul(tolerances.max(1) as u64)
}

/// One simulated grasp in evaluation units: about a millisecond of one core.
pub const SIMULATION_UNITS: u64 = 5_000;

/// The most rows a coordinator puts in one tolerance shard estimating Q at `tolerances`
/// tolerances of a part of `vertices` vertices drawn up to `max_attempts` times per row
/// (each tolerance draws its own): [`SHARD_WORK_UNITS`] of work, one row at least.
pub fn tolerance_shard_rows(tolerances: usize, max_attempts: u32, vertices: usize) -> u64 {
    plan_shard_rows(1, max_attempts, vertices)
        .saturating_div(tolerances.max(1) as u64)
        .max(1)
}

/// The most rows a coordinator puts in one simulation shard over `grasps` grasps:
/// [`SHARD_SIMULATIONS`] simulations, one row at least.
pub fn simulation_shard_rows(grasps: usize) -> u64 {
    (SHARD_SIMULATIONS / grasps.max(1) as u64).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_sizes_are_checked_at_both_ends() {
        assert_eq!(check_shard_size(0), Err(InvalidShardSize::Zero));
        assert_eq!(check_shard_size(1), Ok(1));
        assert_eq!(check_shard_size(MAX_SHARD_ROWS), Ok(MAX_SHARD_ROWS));
        assert_eq!(
            check_shard_size(MAX_SHARD_ROWS + 1),
            Err(InvalidShardSize::TooLarge)
        );
    }

    #[test]
    fn shards_hold_a_bounded_amount_of_work() {
        assert_eq!(simulation_shard_rows(10), 100);
        assert_eq!(simulation_shard_rows(0), SHARD_SIMULATIONS);
        assert_eq!(simulation_shard_rows(1_000_000), 1);
        // A six-vertex part, 55 grasps, 32 draws: rows of 55 + 32 * 3 units.
        assert_eq!(plan_shard_rows(55, 32, 6), SHARD_WORK_UNITS / 151);
        // Every draw rejected on a 400-vertex part: 256 draws of 200 units a row.
        assert_eq!(plan_shard_rows(400, 256, 400), SHARD_WORK_UNITS / 51_600);
        assert_eq!(plan_shard_rows(0, 0, 0), SHARD_WORK_UNITS);
        assert_eq!(plan_shard_rows(usize::MAX, u32::MAX, usize::MAX), 1);
        // Eight tolerances of a 20-vertex part, 32 draws each: rows of 8 x (1 + 32 x 10).
        assert_eq!(tolerance_shard_rows(8, 32, 20), SHARD_WORK_UNITS / 321 / 8);
        assert_eq!(tolerance_shard_rows(MAX_SHARD_TOLERANCES, 256, 400), 1);
        for (tolerances, attempts, vertices) in [(1, 1, 3), (8, 32, 20), (4096, 1, 3)] {
            let rows = tolerance_shard_rows(tolerances, attempts, vertices);
            assert!(rows * tolerances as u64 <= MAX_SHARD_TOLERANCE_EVALUATIONS);
        }
    }
}
