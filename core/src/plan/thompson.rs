//! Thompson sampling ("thompson"): the bandit literature's fixed-budget baseline for grasp
//! selection (Laskey et al., CASE 2015; Dex-Net 1.0), in batched rounds.
//!
//! Each grasp's success probability has a Beta posterior, `Beta(1 + s, 1 + f)` from a uniform
//! prior after `s` successes and `f` failures. Every round draws one sample from each
//! posterior, evaluates the `top` grasps with the highest samples on the next `batch`
//! perturbation indices, and updates their posteriors; the budget (`max_perturbations`
//! indices, so at most `top x max_perturbations` evaluations) ends the search, which returns
//! the grasp with the highest posterior mean. Grasps that look good are sampled often, the
//! rest rarely, but no grasp is ever excluded and nothing is certified: the answer carries no
//! guarantee (the race, [`super::race`], is the strategy that states one).
//!
//! The samples of round `r` come from the job seed's stream reserved for that round, drawn in
//! grasp id order, so the rounds, and the result, depend only on (part, parameters, seed).
//!
//! ```
//! use grasp_core::bits::BitRows;
//! use grasp_core::plan::thompson::{Thompson, ThompsonConfig};
//!
//! // Four grasps; only #2 ever holds.
//! let config = ThompsonConfig { batch: 10, top: 2, max_perturbations: 200 };
//! let mut search = Thompson::new(4, config, 7).unwrap();
//! while let Some((first, end)) = search.next_batch() {
//!     let mut outcomes = BitRows::zeroed(end - first, search.contenders().len());
//!     for row in 0..end - first {
//!         for (j, &grasp) in search.contenders().iter().enumerate() {
//!             if grasp == 2 {
//!                 outcomes.set(row, j);
//!             }
//!         }
//!     }
//!     search.absorb(&outcomes).unwrap();
//! }
//! let end = search.end().unwrap();
//! assert_eq!(end.leader, 2);
//! assert!(search.trials(2) > search.trials(0), "the good grasp is sampled most");
//! ```

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Beta, Distribution};

use crate::bits::BitRows;
use crate::params::{InvalidParameter, check_range};

use super::rounds::{InvalidRound, THOMPSON_STREAM, next_batch_after, validate_budget};

/// Thompson sampling's settings: `top` grasps on `batch` perturbations per round, at most
/// `max_perturbations` indices in all.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThompsonConfig {
    pub batch: u64,
    pub top: usize,
    pub max_perturbations: u64,
}

impl Default for ThompsonConfig {
    /// 20 perturbations for 5 grasps a round, 2000 perturbations (10,000 evaluations, about
    /// twice uniform at N = 100 on the example parts): the cost at which the race is measured.
    fn default() -> Self {
        ThompsonConfig {
            batch: 20,
            top: 5,
            max_perturbations: 2_000,
        }
    }
}

impl ThompsonConfig {
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        if self.batch == 0 {
            return Err(InvalidParameter::new(
                "batch",
                self.batch,
                "a round needs at least 1 perturbation",
            ));
        }
        check_range(
            "top",
            self.top as f64,
            1.0,
            crate::candidates::MAX_CANDIDATES as f64,
            "from 1 to 1,000,000 grasps a round",
        )?;
        validate_budget(self.batch, self.max_perturbations)
    }
}

/// How a Thompson search ended: always on its budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThompsonEnd {
    /// The grasp with the highest posterior mean (lowest id on ties).
    pub leader: usize,
    pub rounds: usize,
    pub perturbations: u64,
}

/// What a finished Thompson search did.
#[derive(Debug, Clone, PartialEq)]
pub struct ThompsonReport {
    pub config: ThompsonConfig,
    pub end: ThompsonEnd,
}

/// Thompson sampling over `K` grasps: which to evaluate next, and the posteriors so far.
#[derive(Debug, Clone)]
pub struct Thompson {
    config: ThompsonConfig,
    seed: u64,
    successes: Vec<u64>,
    trials: Vec<u64>,
    /// The grasps of the next round, in id order.
    picked: Vec<usize>,
    rows: u64,
    rounds: usize,
    end: Option<ThompsonEnd>,
}

impl Thompson {
    pub fn new(
        grasps: usize,
        config: ThompsonConfig,
        seed: u64,
    ) -> Result<Thompson, InvalidParameter> {
        config.validate()?;
        let mut search = Thompson {
            config,
            seed,
            successes: vec![0; grasps],
            trials: vec![0; grasps],
            picked: Vec::new(),
            rows: 0,
            rounds: 0,
            end: None,
        };
        search.pick();
        Ok(search)
    }

    /// The grasps of the next round, in id order (empty once ended or without grasps).
    pub fn contenders(&self) -> &[usize] {
        &self.picked
    }

    /// Perturbation indices `[first, end)` of the next round, or `None` once ended.
    pub fn next_batch(&self) -> Option<(u64, u64)> {
        if self.end.is_some() || self.picked.is_empty() {
            return None;
        }
        Some(next_batch_after(
            self.rows,
            self.config.batch,
            self.config.max_perturbations,
        ))
    }

    pub fn end(&self) -> Option<ThompsonEnd> {
        self.end
    }

    /// Perturbations grasp `grasp` was evaluated on.
    pub fn trials(&self, grasp: usize) -> u64 {
        self.trials[grasp]
    }

    /// The grasp with the highest posterior mean `(1 + s) / (2 + n)`, lowest id on ties.
    pub fn leader(&self) -> Option<usize> {
        // Compared exactly: (1 + s_a)(2 + n_b) against (1 + s_b)(2 + n_a).
        let mean = |g: usize| {
            (
                1 + u128::from(self.successes[g]),
                2 + u128::from(self.trials[g]),
            )
        };
        (0..self.successes.len()).max_by(|&a, &b| {
            let ((sa, na), (sb, nb)) = (mean(a), mean(b));
            (sa * nb).cmp(&(sb * na)).then(b.cmp(&a))
        })
    }

    /// Take the round's outcomes (one row per perturbation, one column per grasp of
    /// [`Thompson::contenders`]), update the posteriors and pick the next round's grasps.
    pub fn absorb(&mut self, outcomes: &BitRows) -> Result<(), InvalidRound> {
        let (first, end) = self.next_batch().ok_or(InvalidRound::Ended)?;
        InvalidRound::check(outcomes, end - first, self.picked.len())?;
        for (j, &grasp) in self.picked.iter().enumerate() {
            self.trials[grasp] += end - first;
            self.successes[grasp] += (0..outcomes.rows())
                .filter(|&row| outcomes.get(row, j))
                .count() as u64;
        }
        self.rows = end;
        self.rounds += 1;
        if self.rows >= self.config.max_perturbations {
            self.picked.clear();
            self.end = self.leader().map(|leader| ThompsonEnd {
                leader,
                rounds: self.rounds,
                perturbations: self.rows,
            });
        } else {
            self.pick();
        }
        Ok(())
    }

    pub fn report(&self) -> Option<ThompsonReport> {
        Some(ThompsonReport {
            config: self.config,
            end: self.end?,
        })
    }

    /// One posterior sample per grasp (id order, this round's stream), the `top` highest
    /// (lowest id on ties) for the next round.
    fn pick(&mut self) {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(THOMPSON_STREAM - self.rounds as u64);
        let mut samples: Vec<(f64, usize)> = (0..self.successes.len())
            .map(|g| {
                let failures = self.trials[g] - self.successes[g];
                // Both shapes are at least 1: always a valid Beta.
                let sample = Beta::new(1.0 + self.successes[g] as f64, 1.0 + failures as f64)
                    .map_or(0.5, |posterior| posterior.sample(&mut rng));
                (sample, g)
            })
            .collect();
        // The top `top` in a total order (highest sample, then lowest id): a selection, not
        // a sort, and the same set either way.
        let top = self.config.top.min(samples.len());
        if top > 0 && top < samples.len() {
            samples.select_nth_unstable_by(top - 1, |a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        }
        self.picked = samples[..top].iter().map(|&(_, g)| g).collect();
        self.picked.sort_unstable();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::StandardUniform;

    /// Arms with these rates on shared perturbations (one uniform per row, as in the race's
    /// tests).
    fn run(rates: &[f64], config: ThompsonConfig, seed: u64) -> Thompson {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xabc);
        let mut search = Thompson::new(rates.len(), config, seed).expect("valid");
        while let Some((first, end)) = search.next_batch() {
            let mut outcomes = BitRows::zeroed(end - first, search.contenders().len());
            for row in 0..end - first {
                let u: f64 = StandardUniform.sample(&mut rng);
                for (j, &g) in search.contenders().iter().enumerate() {
                    if u < rates[g] {
                        outcomes.set(row, j);
                    }
                }
            }
            search.absorb(&outcomes).expect("fits");
        }
        search
    }

    #[test]
    fn it_spends_its_budget_on_the_good_grasps_and_returns_the_best() {
        let rates = [0.2, 0.9, 0.5, 0.85, 0.1, 0.0, 0.3, 0.6];
        let config = ThompsonConfig {
            batch: 10,
            top: 2,
            max_perturbations: 1_000,
        };
        let mut right = 0;
        for seed in 0..20 {
            let search = run(&rates, config, seed);
            let end = search.end().expect("ended");
            assert_eq!((end.rounds, end.perturbations), (100, 1_000));
            let total: u64 = (0..rates.len()).map(|g| search.trials(g)).sum();
            assert_eq!(total, 2 * 1_000, "top x perturbations evaluations");
            assert!(
                search.trials(1) + search.trials(3) > total / 2,
                "seed {seed}"
            );
            assert!(search.trials(5) < total / 10, "seed {seed}");
            right += usize::from(end.leader == 1 || end.leader == 3);
        }
        assert!(
            right >= 19,
            "{right} of 20 picked a grasp within 0.05 of the best"
        );
    }

    #[test]
    fn the_rounds_depend_only_on_the_seed() {
        let rates = [0.5, 0.55, 0.6, 0.4];
        let config = ThompsonConfig {
            top: 2,
            ..ThompsonConfig::default()
        };
        let (a, b) = (run(&rates, config, 3), run(&rates, config, 3));
        assert_eq!(a.end(), b.end());
        assert_eq!(a.trials, b.trials);
        let c = run(&rates, config, 4);
        assert_ne!(a.trials, c.trials, "another seed samples other grasps");
    }

    #[test]
    fn top_at_least_the_grasp_count_evaluates_every_grasp_every_round() {
        let config = ThompsonConfig {
            batch: 5,
            top: 10,
            max_perturbations: 12,
        };
        let search = run(&[0.1, 0.2, 0.3], config, 1);
        assert_eq!(
            (0..3).map(|g| search.trials(g)).collect::<Vec<_>>(),
            vec![12; 3],
            "rounds of 5, 5 and the budget's last 2"
        );
        assert_eq!(search.end().map(|e| e.rounds), Some(3));
    }

    #[test]
    fn outcomes_that_do_not_fit_and_settings_out_of_range_are_refused() {
        let mut search = Thompson::new(4, ThompsonConfig::default(), 1).expect("valid");
        assert_eq!(
            search.absorb(&BitRows::zeroed(3, 5)),
            Err(InvalidRound::Rows {
                expected: 20,
                got: 3
            })
        );
        assert_eq!(
            search.absorb(&BitRows::zeroed(20, 3)),
            Err(InvalidRound::Width {
                expected: 4,
                got: 3
            })
        );
        let refused = |c: ThompsonConfig| Thompson::new(3, c, 1).expect_err("refused").name;
        let d = ThompsonConfig::default();
        assert_eq!(refused(ThompsonConfig { batch: 0, ..d }), "batch");
        assert_eq!(refused(ThompsonConfig { top: 0, ..d }), "top");
        assert_eq!(
            refused(ThompsonConfig {
                max_perturbations: 10,
                ..d
            }),
            "max-perturbations"
        );
        let empty = Thompson::new(0, d, 1).expect("valid");
        assert_eq!((empty.next_batch(), empty.leader()), (None, None));
    }
}
