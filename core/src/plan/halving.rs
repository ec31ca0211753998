//! Successive halving (Karnin, Koren and Somekh, ICML 2013), the fixed-budget baseline of
//! best-arm identification, as a schedule for the paper's elimination: `L = ceil(log2 K)`
//! rounds; round `r` evaluates its `S_r` surviving grasps on `floor(B / (S_r L))` new
//! perturbations, then the better half stays (`R = 0.5` removes `floor(S_r / 2)`). The
//! evaluations add up to at most the budget `B`, and the last round is the one or two grasps
//! left on the most perturbations.
//!
//! ```
//! use grasp_core::plan::halving::{HALVING_ELIMINATION, successive_halving_schedule};
//!
//! // 8 grasps, 2400 evaluations: 3 rounds of 100, 200 and 400 perturbations on 8, 4, 2.
//! assert_eq!(successive_halving_schedule(8, 2400), vec![100, 200, 400]);
//! assert_eq!(HALVING_ELIMINATION, 0.5);
//! ```

/// The fraction R of the grasps removed after each round.
pub const HALVING_ELIMINATION: f64 = 0.5;

/// Perturbations per round for `grasps` candidates and a budget of `evaluations` (each round
/// at least one perturbation, so a budget below `grasps x rounds` is exceeded to that floor).
pub fn successive_halving_schedule(grasps: usize, evaluations: u64) -> Vec<u64> {
    let grasps = grasps.max(1) as u64;
    let rounds = u64::from(grasps.next_power_of_two().trailing_zeros()).max(1);
    let mut survivors = grasps;
    let mut schedule = Vec::with_capacity(rounds as usize);
    for _ in 0..rounds {
        schedule.push((evaluations / (survivors * rounds)).max(1));
        survivors -= survivors / 2;
    }
    schedule
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_spends_at_most_the_budget_halving_the_grasps() {
        for grasps in [1usize, 2, 3, 55, 64, 65, 160] {
            let budget = grasps as u64 * 100;
            let schedule = successive_halving_schedule(grasps, budget);
            let rounds = (grasps as f64).log2().ceil().max(1.0) as usize;
            assert_eq!(schedule.len(), rounds, "{grasps}");
            let mut survivors = grasps as u64;
            let mut spent = 0;
            for &m in &schedule {
                spent += survivors * m;
                survivors -= survivors / 2;
            }
            assert!(spent <= budget, "{grasps}: {spent} of {budget}");
            assert!(
                spent * 10 >= budget * 8,
                "{grasps}: only {spent} of {budget}"
            );
            assert!(survivors <= 2, "{grasps}: {survivors} left");
            assert!(schedule.windows(2).all(|w| w[0] <= w[1]));
        }
        assert_eq!(successive_halving_schedule(100, 10), vec![1; 7]);
    }
}
