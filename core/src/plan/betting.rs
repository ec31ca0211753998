//! Anytime-valid one-sided tests of a mean in [-1, 1] by betting: the race's bounds
//! ([`super::race`]).
//!
//! The observations are `D` in {-1, 0, +1} (the difference of two grasps' outcomes on one
//! perturbation). To test `H0: E[D] >= c`, a gambler starts with capital 1 and on each
//! observation stakes a fraction `lambda >= 0` on `D` falling below `c`: the capital is
//! multiplied by `1 - lambda (D - c)`. Under `H0` every factor has mean at most 1, so the
//! capital is a nonnegative supermartingale, and by Ville's inequality it *ever* reaches `1/d`
//! with probability at most `d`: rejecting `H0` when it does is a test that stays valid however
//! the data decide when to look and when to stop (Waudby-Smith and Ramdas, "Estimating means
//! of bounded random variables by betting", JRSS-B 2024; the set of `c` not rejected is their
//! confidence sequence, here its upper end).
//!
//! The gambler here splits the capital evenly over [`BETS`] constant stakes on a geometric
//! grid from 0.99 down (a mixture of supermartingales is one). A constant stake's capital
//! depends only on *how many* observations were -1, 0 and +1, not on their order, so the
//! test is a function of three counts ([`SignCounts`]): the same for any split of the rows
//! into rounds or shards, and cheap. The mixture costs `ln(BETS)` nats against the best stake
//! of the grid chosen in hindsight, about the price of a plug-in stake's regret; it adapts to
//! the variance: two grasps that agree on most perturbations are told apart by the few where
//! they do not.
//!
//! For `c >= 0` the stakes are fixed, each factor grows with `c`, and so does the capital: a
//! test that rejects `H0(c)` also rejects every `H0(c')` with `c' > c`, and one event (the
//! capital at the true mean staying below `1/d`) covers every threshold at once. Below 0 the
//! stakes shrink by `1 / (1 - c)`, which keeps every factor positive and the capital still
//! monotone in `c`.
//!
//! ```
//! use grasp_core::plan::betting::{SignCounts, rejects, upper_bound};
//!
//! // 200 paired rows: grasp b won 2 disagreements, lost 30.
//! let counts = SignCounts { up: 2, zero: 168, down: 30 };
//! let log = (1.0f64 / 0.01).ln();
//! assert!(rejects(counts, 0.0, log), "b is worse");
//! let bound = upper_bound(counts, log);
//! assert!(bound < 0.0 && bound > -0.14, "{bound}");
//! ```

/// Counts of the observations `D = +1` (`up`), `0` and `-1` (`down`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SignCounts {
    pub up: u64,
    pub zero: u64,
    pub down: u64,
}

impl SignCounts {
    pub fn total(self) -> u64 {
        self.up + self.zero + self.down
    }

    pub fn add(&mut self, other: SignCounts) {
        self.up += other.up;
        self.zero += other.zero;
        self.down += other.down;
    }

    /// The mean of the observations (0 without any).
    pub fn mean(self) -> f64 {
        match self.total() {
            0 => 0.0,
            n => (self.up as f64 - self.down as f64) / n as f64,
        }
    }
}

/// The constant stakes the capital is split over.
pub const BETS: usize = 14;
/// The largest stake: below 1, so that one `D = +1` never takes all the capital.
const TOP_BET: f64 = 0.99;
/// Each stake is the one above divided by this (the smallest, 0.99 / 1.5^13, is 0.005: the
/// stake of a gap of 0.005 at the largest variance).
const BET_RATIO: f64 = 1.5;

/// The stakes at threshold `c`: the grid, shrunk below 0 to keep `1 - lambda (1 - c) > 0`.
fn stakes(c: f64) -> [f64; BETS] {
    let scale = if c < 0.0 { 1.0 / (1.0 - c) } else { 1.0 };
    let mut stakes = [0.0; BETS];
    let mut lambda = TOP_BET * scale;
    for stake in &mut stakes {
        *stake = lambda;
        lambda /= BET_RATIO;
    }
    stakes
}

/// The test of `H0: E[D] >= c` for one threshold `c` in (-1, 1): the logs of every stake's
/// three factors, computed once, so that a test of counts is a few multiply-adds.
#[derive(Debug, Clone, Copy)]
pub struct Threshold {
    /// Per stake: `ln(1 - lambda (1 - c))`, `ln(1 + lambda c)`, `ln(1 + lambda (1 + c))`.
    factors: [[f64; 3]; BETS],
}

impl Threshold {
    pub fn new(c: f64) -> Threshold {
        Threshold {
            factors: stakes(c).map(|lambda| factors(lambda, c)),
        }
    }

    /// Each stake's log capital after `counts`.
    fn logs(&self, counts: SignCounts) -> [f64; BETS] {
        self.factors.map(|factors| log_capital_of(counts, factors))
    }

    /// The log capital of the mixture of [`BETS`] stakes after `counts`.
    pub fn log_capital(&self, counts: SignCounts) -> f64 {
        mixture(&self.logs(counts))
    }

    /// Whether the mixture rejects `H0` at level `exp(-log)`. The mixture is at most its
    /// best stake and at least `1 / BETS` of it, so most calls are settled by the best stake
    /// alone, without the sum.
    pub fn rejects(&self, counts: SignCounts, log: f64) -> bool {
        let logs = self.logs(counts);
        let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if top < log {
            return false;
        }
        top - (BETS as f64).ln() >= log || mixture(&logs) >= log
    }
}

/// The logs of one stake's factors at threshold `c`: `ln(1 - lambda (1 - c))` for `D = +1`,
/// `ln(1 + lambda c)` for `D = 0`, `ln(1 + lambda (1 + c))` for `D = -1`.
fn factors(lambda: f64, c: f64) -> [f64; 3] {
    [
        (-lambda * (1.0 - c)).ln_1p(),
        (lambda * c).ln_1p(),
        (lambda * (1.0 + c)).ln_1p(),
    ]
}

/// One stake's log capital after `counts`, from its factors' logs.
fn log_capital_of(counts: SignCounts, [f_up, f_zero, f_down]: [f64; 3]) -> f64 {
    counts.up as f64 * f_up + counts.zero as f64 * f_zero + counts.down as f64 * f_down
}

/// `ln` of the mean of `exp(logs)`, without overflow.
fn mixture(logs: &[f64; BETS]) -> f64 {
    let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    top + logs.iter().map(|l| (l - top).exp()).sum::<f64>().ln() - (BETS as f64).ln()
}

/// The log capital of the mixture after `counts`, testing `H0: E[D] >= c` (see
/// [`Threshold`], which keeps the logs for many tests at one `c`).
pub fn log_capital(counts: SignCounts, c: f64) -> f64 {
    Threshold::new(c).log_capital(counts)
}

/// The log capital of one constant stake `lambda` (a test tuned to one alternative; the
/// race's degenerate-part check bets 0.99 on "nothing succeeds").
pub fn log_capital_constant(counts: SignCounts, c: f64, lambda: f64) -> f64 {
    log_capital_of(counts, factors(lambda, c))
}

/// Whether the mixture test rejects `H0: E[D] >= c` at level `exp(-log)`.
pub fn rejects(counts: SignCounts, c: f64, log: f64) -> bool {
    Threshold::new(c).rejects(counts, log)
}

/// The upper confidence bound on `E[D]` at level `exp(-log)`: the smallest `c` the test
/// rejects (bisection, kept on the safe side: the bound returned is never below the exact
/// one). 1 when even `c` near 1 is not rejected.
pub fn upper_bound(counts: SignCounts, log: f64) -> f64 {
    let (mut lo, mut hi) = (-1.0f64, 1.0f64);
    // 24 halvings of [-1, 1]: within 1.2e-7, plenty for a reported margin.
    for _ in 0..24 {
        let mid = 0.5 * (lo + hi);
        if rejects(counts, mid, log) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardUniform};

    /// Coverage: for distributions of D across the range (ties, near-ties, a clear gap, the
    /// degenerate all-zero and all-one cases, heavy and light disagreement), the bound is
    /// checked after *every* observation up to 1,500, and the share of runs in which it ever
    /// falls below the true mean stays below d. The anytime claim is what the race relies on.
    #[test]
    fn the_upper_bound_covers_the_mean_at_every_time_at_least_one_minus_d_of_the_runs() {
        let d = 0.1f64;
        let log = (1.0 / d).ln();
        let mut rng = ChaCha8Rng::seed_from_u64(28);
        // (P(D = +1), P(D = -1))
        let cases = [
            (0.25, 0.25),
            (0.02, 0.02),
            (0.01, 0.03),
            (0.30, 0.10),
            (0.0, 0.0),
            (0.0, 0.6),
            (0.5, 0.0),
            (0.45, 0.45),
        ];
        let runs = 400;
        for &(p_up, p_down) in &cases {
            let mean: f64 = p_up - p_down;
            let mut misses = 0;
            for _ in 0..runs {
                let mut counts = SignCounts::default();
                for _ in 0..1_500 {
                    let u: f64 = StandardUniform.sample(&mut rng);
                    if u < p_up {
                        counts.up += 1;
                    } else if u < p_up + p_down {
                        counts.down += 1;
                    } else {
                        counts.zero += 1;
                    }
                    // The bound below the mean is the test rejecting H0(mean).
                    if mean > -1.0 && rejects(counts, mean, log) {
                        misses += 1;
                        break;
                    }
                }
            }
            let rate = f64::from(misses) / f64::from(runs);
            assert!(rate <= d, "{p_up} {p_down}: missed in {misses} of {runs}");
        }
    }

    #[test]
    fn the_test_is_monotone_in_the_threshold_and_tightens_with_data() {
        let counts = SignCounts {
            up: 10,
            zero: 300,
            down: 40,
        };
        let mut previous = f64::NEG_INFINITY;
        for step in 0..=40 {
            let c = -0.99 + step as f64 * 0.0495;
            let capital = log_capital(counts, c);
            assert!(
                capital >= previous - 1e-12,
                "at {c}: {capital} < {previous}"
            );
            previous = capital;
        }
        let log = (1.0f64 / 0.05).ln();
        let few = upper_bound(counts, log);
        let more = upper_bound(
            SignCounts {
                up: 40,
                zero: 1200,
                down: 160,
            },
            log,
        );
        // The mean is -30 / 350 = -0.086.
        assert!(more < few && few > counts.mean() && more > counts.mean());
        assert!(more < -0.05, "{more}");
        // The quick answers agree with the full mixture.
        for c in [-0.2, -0.1, -0.05, 0.0, 0.02, 0.1] {
            for log in [1.0, 3.0, 5.0, 10.0] {
                assert_eq!(
                    rejects(counts, c, log),
                    log_capital(counts, c) >= log,
                    "{c} {log}"
                );
            }
        }
    }

    #[test]
    fn agreement_alone_bounds_the_difference_by_about_log_over_rows() {
        // Two grasps that never disagree: the bound on their difference is about log / n,
        // the price of a zero-successes bound, for the best stake of the grid.
        let log = (1.0f64 / 0.05).ln();
        let n = 2_000;
        let bound = upper_bound(
            SignCounts {
                up: 0,
                zero: n,
                down: 0,
            },
            log,
        );
        let ideal = log / n as f64;
        assert!(
            bound > ideal && bound < 1.4 * ideal + 0.002,
            "{bound} vs {ideal}"
        );
        assert_eq!(upper_bound(SignCounts::default(), log), 1.0);
        assert_eq!(SignCounts::default().mean(), 0.0);
    }
}
