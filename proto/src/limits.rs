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

/// The rows of a simulation shard over `grasps` grasps: the asked `shard_size`, lowered so
/// that one shard holds at most [`MAX_SHARD_SIMULATIONS`] simulations (one row at least).
pub fn simulation_shard_rows(shard_size: u64, grasps: usize) -> u64 {
    let most_rows = (MAX_SHARD_SIMULATIONS / grasps.max(1) as u64).max(1);
    shard_size.clamp(1, most_rows)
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
    fn simulation_shards_hold_at_most_the_simulation_limit() {
        assert_eq!(simulation_shard_rows(25, 10), 25);
        assert_eq!(simulation_shard_rows(100_000, 10), 10_000);
        assert_eq!(simulation_shard_rows(0, 10), 1);
        assert_eq!(simulation_shard_rows(25, 0), 25);
        assert_eq!(simulation_shard_rows(25, 1_000_000), 1);
    }
}
