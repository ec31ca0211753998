//! Certified best-grasp search ("race"): fixed-confidence, epsilon-good best-arm
//! identification in batched rounds, on *paired* outcomes.
//!
//! Every round evaluates the contenders (grasps not yet ruled out) on the next `batch`
//! perturbation indices, so any two contenders have been evaluated on exactly the same
//! perturbations `0..n`. Their difference is then estimated row by row: with `X_a, X_b` in
//! {0, 1} the success of grasps a and b on one perturbation, `D = X_a - X_b` lies in [-1, 1]
//! and its variance is `P(X_a != X_b) - (mu_a - mu_b)^2`, small when two grasps mostly agree
//! (they share the part that the perturbation drew), far smaller than that of two independent
//! estimates.
//!
//! The bound ([`paired_lower_bound`]): write `q = P(X_a != X_b)` (the discordance rate) and
//! `p = P(X_a = 1 | X_a != X_b)`; then `E[D] = q (2p - 1)`. Over `n` rows with `m` discordant,
//! `a` winning `w` of them, `m ~ Bin(n, q)` and, given which rows are discordant,
//! `w ~ Bin(m, p)`. Each of `p >= p_low`, `q >= q_low`, `q <= q_up` is a Chernoff bound in its
//! relative-entropy form (the binomial tail beyond `x` is at most `exp(-n kl(x, p))`;
//! Chernoff 1952, the form KL-UCB inverts, Garivier and Cappe, COLT 2011) at `d / 3`, so with
//! probability `1 - d` all three hold and `E[D] >= q_low (2 p_low - 1)` if `p_low >= 1/2`,
//! else `E[D] >= -q_up (1 - 2 p_low)`. It is a sign test on the disagreements: two grasps that
//! agree on most perturbations are told apart by the few where they do not, far sooner than
//! by two independent estimates or by a variance bound (an empirical Bernstein bound, Maurer
//! and Pontil 2009, needed about four times the evaluations on the example parts).
//! Perturbation `k` is drawn from its own `(seed, k)` stream, so the rows are i.i.d.
//!
//! Why it holds under optional stopping: the checks happen only at round ends, and round `r`
//! ends after a number of rows fixed in advance (`r * batch`). Each ordered pair of the `K`
//! candidates is checked at round `r` with `d_r = delta / (K (K - 1) zeta(1.2) r^1.2)`; these
//! sum to at most `delta` over every pair and every round (`sum r^-1.2 = zeta(1.2)`), so with
//! probability at least `1 - delta` *every* bound ever computed holds at once, whatever the
//! data made the search do (rule out, stop) in between. On that event:
//! - a grasp is ruled out only when a bound proves it worse than the leader of that round, so
//!   the best grasp is never ruled out;
//! - the search stops certified when one contender remains (then it is the best) or when the
//!   leader's bound against every other contender shows it at most `epsilon` below them, the
//!   best among them; either way the leader returned is within `epsilon` of the best.
//!
//! A budget (`max_perturbations`) ends the search without a certificate, and says so.
//!
//! ```
//! use grasp_core::bits::BitRows;
//! use grasp_core::plan::race::{Race, RaceConfig, RaceEnd};
//!
//! // Three grasps on the same perturbations: #1 always holds, #0 half the time, #2 never.
//! let config = RaceConfig { epsilon: 0.05, delta: 0.05, batch: 20, max_perturbations: 2_000 };
//! let mut race = Race::new(3, config).unwrap();
//! while let Some((first, end)) = race.next_batch() {
//!     let mut outcomes = BitRows::zeroed(end - first, race.contenders().len());
//!     for k in first..end {
//!         for (j, &grasp) in race.contenders().iter().enumerate() {
//!             if grasp == 1 || (grasp == 0 && k % 2 == 0) {
//!                 outcomes.set(k - first, j);
//!             }
//!         }
//!     }
//!     race.absorb(&outcomes).unwrap();
//! }
//! let Some(RaceEnd::Certified { leader, perturbations, .. }) = race.end() else { panic!() };
//! assert_eq!(leader, 1);
//! assert!(perturbations < 2_000, "stopped long before the budget");
//! ```

use std::ops::Range;

use crate::bits::BitRows;
use crate::params::InvalidParameter;

use super::rounds::{InvalidRound, next_batch_after, validate_budget};

/// Round `r` gets a share of delta proportional to `r^-ROUND_EXPONENT` ...
const ROUND_EXPONENT: f64 = 1.2;
/// ... normalised by `zeta(1.2) = 5.59158244...`, rounded up so the shares sum below 1.
const ZETA_1_2: f64 = 5.5916;

/// The race's settings: `epsilon`-good with probability `1 - delta`, `batch` perturbations
/// per round, at most `max_perturbations` in all.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RaceConfig {
    pub epsilon: f64,
    pub delta: f64,
    pub batch: u64,
    pub max_perturbations: u64,
}

impl Default for RaceConfig {
    fn default() -> Self {
        RaceConfig {
            epsilon: 0.03,
            delta: 0.05,
            batch: 20,
            max_perturbations: 10_000,
        }
    }
}

impl RaceConfig {
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        let open = |name, value: f64| {
            if value.is_finite() && value > 0.0 && value < 1.0 {
                Ok(())
            } else {
                Err(InvalidParameter::new(
                    name,
                    value,
                    "must be strictly between 0 and 1",
                ))
            }
        };
        open("epsilon", self.epsilon)?;
        open("delta", self.delta)?;
        if self.batch < 2 {
            return Err(InvalidParameter::new(
                "batch",
                self.batch,
                "a round needs at least 2 perturbations",
            ));
        }
        validate_budget(self.batch, self.max_perturbations)
    }
}

/// A one-sided `1 - d` lower confidence bound on `E[X_a - X_b]` from `rows` paired outcomes,
/// of which `a_only` had only `a` succeed and `b_only` only `b` (module doc: a sign test on
/// the discordant rows and the discordance rate, each by the Chernoff-KL bound). `-1` (no
/// information) without rows.
pub fn paired_lower_bound(rows: u64, a_only: u64, b_only: u64, d: f64) -> f64 {
    if rows == 0 {
        return -1.0;
    }
    let discordant = a_only + b_only;
    // Three bounds, each at d / 3.
    let log = (3.0 / d).ln();
    let a_wins = kl_lower(a_only, discordant, log);
    if a_wins >= 0.5 {
        kl_lower(discordant, rows, log) * (2.0 * a_wins - 1.0)
    } else {
        -kl_upper(discordant, rows, log) * (1.0 - 2.0 * a_wins)
    }
}

/// A necessary condition, one relative entropy instead of two bisections, for
/// [`paired_lower_bound`] (with `log = ln(3 / d)`) to exceed `-epsilon` when the leader wins
/// `wins` of the `discordant` rows: the bound is at most `-q^ (1 - 2 p_low)` (the discordance
/// rate's upper bound is at least its estimate `q^`), so it needs
/// `p_low > t = (1 - epsilon / q^) / 2`, and `p_low > t` holds exactly when the observed
/// share is above `t` and `discordant kl(share, t) > log` (where the bisection crosses).
fn sign_test_allows(wins: u64, discordant: u64, rows: u64, epsilon: f64, log: f64) -> bool {
    if discordant == 0 || rows == 0 {
        return true;
    }
    let threshold = 0.5 * (1.0 - epsilon * rows as f64 / discordant as f64);
    if threshold <= 0.0 {
        return true;
    }
    let share = wins as f64 / discordant as f64;
    share > threshold && discordant as f64 * kl(share, threshold) > log
}

/// The binary relative entropy `kl(x, y) = x ln(x/y) + (1-x) ln((1-x)/(1-y))`.
fn kl(x: f64, y: f64) -> f64 {
    let term = |a: f64, b: f64| if a <= 0.0 { 0.0 } else { a * (a / b).ln() };
    term(x, y) + term(1.0 - x, 1.0 - y)
}

/// A `1 - e^-log` lower confidence bound on a Bernoulli mean from `successes` of `trials`: the
/// smallest `p <= p^` with `trials kl(p^, p) <= log` (Chernoff's bound; the binomial tail is at
/// most `exp(-trials kl(p^, p))`). Found by bisection, kept on the safe (lower) side.
fn kl_lower(successes: u64, trials: u64, log: f64) -> f64 {
    if trials == 0 || successes == 0 {
        return 0.0;
    }
    let n = trials as f64;
    if successes >= trials {
        // kl(1, p) = ln(1 / p): the crossing in closed form (two identical grasps reach here
        // through the discordance rate's upper bound every round).
        return (-log / n).exp();
    }
    let observed = successes as f64 / trials as f64;
    let (mut lo, mut hi) = (0.0f64, observed);
    // 40 halvings: within 1e-12 of the crossing.
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if n * kl(observed, mid) > log {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// The matching upper bound.
fn kl_upper(successes: u64, trials: u64, log: f64) -> f64 {
    1.0 - kl_lower(trials - successes.min(trials), trials, log)
}

/// Why a grasp left the race.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RuledOut {
    /// The round (from 1) after which it was ruled out.
    pub round: usize,
    /// The leader that round, and the lower bound proving it better.
    pub by: usize,
    pub margin_lower_bound: f64,
}

/// How a race ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RaceEnd {
    /// The leader is within epsilon of the best with probability `1 - delta`.
    Certified {
        leader: usize,
        rounds: usize,
        perturbations: u64,
    },
    /// The budget ran out first: the leader is the best so far, without a guarantee.
    BudgetHit {
        leader: usize,
        rounds: usize,
        perturbations: u64,
    },
}

impl RaceEnd {
    /// Whether the race stopped on its certificate (not on its budget).
    pub fn certified(self) -> bool {
        matches!(self, RaceEnd::Certified { .. })
    }

    /// The grasp returned, the rounds run and the perturbations evaluated, however it ended.
    pub fn leader_rounds_perturbations(self) -> (usize, usize, u64) {
        match self {
            RaceEnd::Certified {
                leader,
                rounds,
                perturbations,
            }
            | RaceEnd::BudgetHit {
                leader,
                rounds,
                perturbations,
            } => (leader, rounds, perturbations),
        }
    }
}

/// What a finished race did: its settings, how it ended, and why each grasp left.
#[derive(Debug, Clone, PartialEq)]
pub struct RaceReport {
    pub config: RaceConfig,
    pub end: RaceEnd,
    /// Per grasp id.
    pub ruled_out: Vec<Option<RuledOut>>,
}

/// A race over `K` grasps: which to evaluate next, what the outcomes prove.
#[derive(Debug, Clone)]
pub struct Race {
    config: RaceConfig,
    /// Per grasp, its outcome on every row so far, 64 rows to a word.
    columns: Vec<Vec<u64>>,
    successes: Vec<u64>,
    contenders: Vec<usize>,
    ruled_out: Vec<Option<RuledOut>>,
    rows: u64,
    rounds: usize,
    end: Option<RaceEnd>,
    carried: CarriedCounts,
}

/// Per grasp, its discordant counts against `leader` over the first `words` words of the
/// columns (see [`Race::discordant_with`]).
#[derive(Debug, Clone, Default)]
struct CarriedCounts {
    leader: Option<usize>,
    words: usize,
    counts: Vec<(u64, u64)>,
}

impl Race {
    pub fn new(grasps: usize, config: RaceConfig) -> Result<Race, InvalidParameter> {
        config.validate()?;
        let mut race = Race {
            config,
            columns: vec![Vec::new(); grasps],
            successes: vec![0; grasps],
            contenders: (0..grasps).collect(),
            ruled_out: vec![None; grasps],
            rows: 0,
            rounds: 0,
            end: None,
            carried: CarriedCounts::default(),
        };
        // One grasp is the best before any round; none has no leader.
        if grasps == 1 {
            race.end = Some(RaceEnd::Certified {
                leader: 0,
                rounds: 0,
                perturbations: 0,
            });
        }
        Ok(race)
    }

    /// The grasps still in the race, in id order.
    pub fn contenders(&self) -> &[usize] {
        &self.contenders
    }

    /// Perturbation indices `[first, end)` of the next round, or `None` once ended.
    pub fn next_batch(&self) -> Option<(u64, u64)> {
        if self.end.is_some() || self.contenders.is_empty() {
            return None;
        }
        Some(next_batch_after(
            self.rows,
            self.config.batch,
            self.config.max_perturbations,
        ))
    }

    /// The contender with the most successes (lowest id on ties), `None` without grasps.
    pub fn leader(&self) -> Option<usize> {
        self.contenders
            .iter()
            .copied()
            .max_by(|&a, &b| self.successes[a].cmp(&self.successes[b]).then(b.cmp(&a)))
    }

    pub fn end(&self) -> Option<RaceEnd> {
        self.end
    }

    pub fn ruled_out(&self, grasp: usize) -> Option<RuledOut> {
        self.ruled_out[grasp]
    }

    /// Rows each grasp was evaluated on.
    pub fn trials(&self, grasp: usize) -> u64 {
        match self.ruled_out[grasp] {
            Some(out) => (out.round as u64 * self.config.batch).min(self.rows),
            None => self.rows,
        }
    }

    /// Take the round's outcomes (one row per perturbation of the batch, one column per
    /// contender in [`Race::contenders`] order: a shard's layout), then rule out and decide
    /// whether the race ends.
    pub fn absorb(&mut self, outcomes: &BitRows) -> Result<(), InvalidRound> {
        let (first, end) = self.next_batch().ok_or(InvalidRound::Ended)?;
        InvalidRound::check(outcomes, end - first, self.contenders.len())?;
        let words = end.div_ceil(64) as usize;
        for &grasp in &self.contenders {
            self.columns[grasp].resize(words, 0);
        }
        // Row by row over the shard layout's bytes, visiting only the set bits.
        let row_bytes = BitRows::row_bytes(outcomes.width());
        for (offset, row) in outcomes
            .as_bytes()
            .chunks_exact(row_bytes.max(1))
            .enumerate()
        {
            let index = first + offset as u64;
            let (word, bit) = ((index / 64) as usize, index % 64);
            for (byte_index, &byte) in row.iter().enumerate() {
                let mut rest = byte;
                while rest != 0 {
                    let column = byte_index * 8 + rest.trailing_zeros() as usize;
                    rest &= rest - 1;
                    let Some(&grasp) = self.contenders.get(column) else {
                        break;
                    };
                    self.columns[grasp][word] |= 1 << bit;
                    self.successes[grasp] += 1;
                }
            }
        }
        self.rows = end;
        self.rounds += 1;
        self.decide();
        Ok(())
    }

    /// What the race did, once it has ended: for result.json.
    pub fn report(&self) -> Option<RaceReport> {
        Some(RaceReport {
            config: self.config,
            end: self.end?,
            ruled_out: self.ruled_out.clone(),
        })
    }

    /// `(a_only, b_only)` over the words `words` of the columns (64 rows each): rows where
    /// only `a`, and only `b`, succeeded.
    fn discordant_in(&self, a: usize, b: usize, words: Range<usize>) -> (u64, u64) {
        let (ca, cb) = (&self.columns[a], &self.columns[b]);
        let word = |c: &Vec<u64>, i: usize| c.get(i).copied().unwrap_or(0);
        words.fold((0, 0), |(ao, bo), i| {
            let (x, y) = (word(ca, i), word(cb, i));
            (
                ao + u64::from((x & !y).count_ones()),
                bo + u64::from((y & !x).count_ones()),
            )
        })
    }

    /// `(leader_only, other_only)` over every row so far, for each contender against
    /// `leader`: the counts over whole words are carried from round to round (a word is final
    /// once the rows pass it), so a round counts only the words it wrote; a new leader is
    /// counted afresh.
    fn discordant_with(&mut self, leader: usize) -> Vec<(u64, u64)> {
        if self.carried.leader != Some(leader) {
            self.carried = CarriedCounts {
                leader: Some(leader),
                words: 0,
                counts: vec![(0, 0); self.columns.len()],
            };
        }
        let (carried_words, whole_words) = (self.carried.words, (self.rows / 64) as usize);
        let all_words = self.rows.div_ceil(64) as usize;
        let mut totals = Vec::with_capacity(self.contenders.len());
        for &grasp in &self.contenders {
            let (a, b) = self.discordant_in(leader, grasp, carried_words..whole_words);
            let (tail_a, tail_b) = self.discordant_in(leader, grasp, whole_words..all_words);
            let carried = &mut self.carried.counts[grasp];
            carried.0 += a;
            carried.1 += b;
            totals.push((carried.0 + tail_a, carried.1 + tail_b));
        }
        self.carried.words = whole_words;
        totals
    }

    /// This round's share of delta for one ordered pair: `r^-1.2`, normalised by
    /// `zeta(1.2)`, spends less of delta on the first rounds than `1 / (r (r + 1))` did and
    /// more on the tens to hundreds of rounds where near-equal grasps are decided (the log
    /// term at round 50 is 6.4 instead of 7.8, at round 500 9.2 instead of 12.4).
    fn pair_delta(&self) -> f64 {
        let k = self.columns.len() as f64;
        let r = self.rounds as f64;
        self.config.delta / (k * (k - 1.0)).max(1.0) / (ZETA_1_2 * r.powf(ROUND_EXPONENT))
    }

    /// After a round: rule out every contender proved worse than the leader, then end the
    /// race if the leader is certified or the budget is spent. The leader stays the leader (a
    /// contender ruled out has fewer successes than it).
    ///
    /// Cheap by design (issue 15: the bookkeeping must stay far below the evaluations): the
    /// bound is computed in full only where it can change a decision. `p_low >= 1/2`, the
    /// condition of a positive bound, is one relative entropy (`m kl(w/m, 1/2) >= log`, where
    /// the bound's bisection crosses 1/2); the bound never exceeds the estimate, so a
    /// contender estimated `epsilon` or more better than the leader blocks the certificate
    /// without one; and once one contender blocks it no other is asked.
    fn decide(&mut self) {
        let Some(leader) = self.leader() else {
            return;
        };
        let d = self.pair_delta();
        let log = (3.0 / d).ln();
        let epsilon = self.config.epsilon;
        let mut certified = true;
        let mut still_in = Vec::with_capacity(self.contenders.len());
        let counts = self.discordant_with(leader);
        for (&grasp, &(leader_only, other_only)) in self.contenders.iter().zip(&counts) {
            if grasp == leader {
                still_in.push(grasp);
                continue;
            }
            let discordant = leader_only + other_only;
            let proved = 2 * leader_only > discordant
                && discordant as f64 * kl(leader_only as f64 / discordant as f64, 0.5) >= log;
            if proved {
                let margin = paired_lower_bound(self.rows, leader_only, other_only, d);
                if margin > 0.0 {
                    self.ruled_out[grasp] = Some(RuledOut {
                        round: self.rounds,
                        by: leader,
                        margin_lower_bound: margin,
                    });
                    continue;
                }
            }
            still_in.push(grasp);
            // Proved no better than the leader: the bound is at least 0 > -epsilon.
            if certified && !proved {
                // The bound is below the estimate q (2p - 1); where the estimate is already
                // at or below -epsilon, so is the bound.
                let estimate = (leader_only as f64 - other_only as f64) / self.rows as f64;
                certified = estimate > -epsilon
                    && sign_test_allows(leader_only, discordant, self.rows, epsilon, log)
                    && paired_lower_bound(self.rows, leader_only, other_only, d) > -epsilon;
            }
        }
        self.contenders = still_in;
        let (rounds, perturbations) = (self.rounds, self.rows);
        self.end = if certified {
            Some(RaceEnd::Certified {
                leader,
                rounds,
                perturbations,
            })
        } else if self.rows >= self.config.max_perturbations {
            Some(RaceEnd::BudgetHit {
                leader,
                rounds,
                perturbations,
            })
        } else {
            None
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardUniform};

    fn uniform(rng: &mut ChaCha8Rng) -> f64 {
        StandardUniform.sample(rng)
    }

    /// Arms with these success rates on shared perturbations: each row draws one uniform `u`
    /// and arm `i` succeeds when `u` falls in its own window, so arms are strongly paired (as
    /// grasps on one perturbed part are) but not identical.
    fn run_race(rates: &[f64], config: RaceConfig, seed: u64) -> Race {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut race = Race::new(rates.len(), config).expect("valid");
        while let Some((first, end)) = race.next_batch() {
            let mut outcomes = BitRows::zeroed(end - first, race.contenders().len());
            for row in 0..end - first {
                let u = uniform(&mut rng);
                let jitter = uniform(&mut rng);
                for (j, &g) in race.contenders().iter().enumerate() {
                    if u < rates[g] || (jitter < 0.05 && u < rates[g] + 0.1) {
                        outcomes.set(row, j);
                    }
                }
            }
            race.absorb(&outcomes).expect("fits");
        }
        race
    }

    #[test]
    fn the_bound_covers_the_true_difference_at_least_one_minus_delta_of_the_time() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let d = 0.1;
        for &(pa, pb, n) in &[(0.6, 0.5, 50u64), (0.9, 0.9, 200), (0.3, 0.7, 30)] {
            let mut misses = 0;
            let trials = 2_000;
            for _ in 0..trials {
                let (mut a_only, mut b_only) = (0, 0);
                for _ in 0..n {
                    let u = uniform(&mut rng);
                    let shared = uniform(&mut rng) < 0.7;
                    let w = uniform(&mut rng);
                    // Correlated: b reads a's uniform 70% of the time, its own otherwise, so
                    // both keep their rates.
                    let (xa, xb) = (u < pa, if shared { u < pb } else { w < pb });
                    a_only += u64::from(xa && !xb);
                    b_only += u64::from(xb && !xa);
                }
                if paired_lower_bound(n, a_only, b_only, d) > pa - pb {
                    misses += 1;
                }
            }
            assert!(
                f64::from(misses) / f64::from(trials) <= d,
                "{pa} {pb} {n}: {misses} misses"
            );
        }
        assert_eq!(paired_lower_bound(0, 0, 0, 0.05), -1.0);
        // Identical columns: no difference, the bound just below zero.
        let identical = paired_lower_bound(1000, 0, 0, 0.05);
        assert!((-0.01..0.0).contains(&identical), "{identical}");
        // Positive where one grasp wins every disagreement (an empirical Bernstein bound is
        // still below -0.1 here):
        // 30 of 200 rows discordant, all for a.
        let clear = paired_lower_bound(200, 30, 0, 0.001);
        assert!(clear > 0.03, "{clear}");
        // And it orders: more wins for a, a higher bound.
        assert!(paired_lower_bound(200, 30, 10, 0.01) < paired_lower_bound(200, 35, 5, 0.01));
    }

    #[test]
    fn the_rounds_shares_of_delta_sum_below_delta() {
        let mut race = Race::new(10, RaceConfig::default()).expect("valid");
        let pairs = 10.0 * 9.0;
        let mut total = 0.0;
        for r in 1..=1_000_000 {
            race.rounds = r;
            total += race.pair_delta() * pairs;
        }
        // The rounds past a million add at most the tail integral of r^-1.2.
        let tail = RaceConfig::default().delta / ZETA_1_2 * (1e6f64).powf(-0.2) / 0.2;
        assert!(
            total + tail <= RaceConfig::default().delta,
            "{total} + {tail}"
        );
        assert!(
            total > 0.9 * RaceConfig::default().delta,
            "{total}: the shares use delta"
        );
    }

    #[test]
    fn carried_counts_equal_counting_every_row_afresh() {
        // Close rates, so the leader changes now and then; batches of 7 cross word edges.
        let rates = [0.50, 0.52, 0.51, 0.30];
        let config = RaceConfig {
            epsilon: 0.001,
            delta: 0.05,
            batch: 7,
            max_perturbations: 700,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut race = Race::new(rates.len(), config).expect("valid");
        let mut leaders = Vec::new();
        while let Some((first, end)) = race.next_batch() {
            let mut outcomes = BitRows::zeroed(end - first, race.contenders().len());
            for row in 0..end - first {
                let u = uniform(&mut rng);
                for (j, &g) in race.contenders().iter().enumerate() {
                    if u < rates[g] || uniform(&mut rng) < 0.1 {
                        outcomes.set(row, j);
                    }
                }
            }
            race.absorb(&outcomes).expect("fits");
            let leader = race.leader().expect("a leader");
            leaders.push(leader);
            let words = race.rows.div_ceil(64) as usize;
            let carried = race.clone().discordant_with(leader);
            for (&g, &counts) in race.contenders().iter().zip(&carried) {
                assert_eq!(
                    counts,
                    race.discordant_in(leader, g, 0..words),
                    "round {}",
                    race.rounds
                );
            }
        }
        leaders.dedup();
        assert!(leaders.len() > 2, "the leader changed: {leaders:?}");
    }

    #[test]
    fn the_quick_check_only_refuses_what_the_full_bound_refuses() {
        let (epsilon, d) = (0.03f64, 1e-6f64);
        let log = (3.0 / d).ln();
        let mut refused = 0;
        for rows in [20u64, 100, 1000, 5000] {
            for discordant in [0, 1, rows / 50, rows / 10, rows / 3, rows] {
                for wins in [
                    0,
                    discordant / 3,
                    discordant / 2,
                    discordant * 3 / 4,
                    discordant,
                ] {
                    let bound = paired_lower_bound(rows, wins, discordant - wins, d);
                    if !sign_test_allows(wins, discordant, rows, epsilon, log) {
                        refused += 1;
                        assert!(bound <= -epsilon, "{rows} {discordant} {wins}: {bound}");
                    }
                }
            }
        }
        assert!(refused > 10, "the check refuses often ({refused})");
        // The closed form at the edge equals the bisection's limit.
        let n = 300;
        let closed = kl_lower(n, n, log);
        assert!((n as f64 * kl(1.0, closed) - log).abs() < 1e-9);
    }

    #[test]
    fn the_race_returns_an_epsilon_good_grasp_at_least_one_minus_delta_of_the_time() {
        let rates = [0.50, 0.62, 0.80, 0.78, 0.81, 0.30, 0.79, 0.10];
        let best = 0.81;
        let config = RaceConfig {
            epsilon: 0.03,
            delta: 0.1,
            batch: 20,
            max_perturbations: 20_000,
        };
        let runs = 200;
        let mut wrong = 0;
        let mut rows = Vec::new();
        for seed in 0..runs {
            let race = run_race(&rates, config, seed);
            let Some(RaceEnd::Certified {
                leader,
                perturbations,
                ..
            }) = race.end()
            else {
                panic!("seed {seed}: {:?}", race.end());
            };
            if rates[leader] < best - config.epsilon {
                wrong += 1;
            }
            rows.push(perturbations);
        }
        assert!(
            f64::from(wrong) / runs as f64 <= config.delta,
            "{wrong} of {runs} wrong"
        );
        rows.sort_unstable();
        // Far fewer rows than the budget: paired bounds separate close grasps quickly.
        assert!(
            rows[rows.len() / 2] < 20_000 / 4,
            "median {}",
            rows[rows.len() / 2]
        );
    }

    #[test]
    fn clearly_worse_grasps_leave_early_and_the_best_never_does() {
        let rates = [0.9, 0.2, 0.1, 0.0, 0.5];
        for seed in 0..20 {
            let race = run_race(&rates, RaceConfig::default(), seed);
            assert_eq!(race.ruled_out(0), None, "seed {seed}");
            for g in 1..4 {
                let out = race.ruled_out(g).expect("ruled out");
                assert_eq!(out.by, 0);
                assert!(out.margin_lower_bound > 0.0);
                assert!(race.trials(g) <= race.trials(0));
            }
            assert!(matches!(
                race.end(),
                Some(RaceEnd::Certified { leader: 0, .. })
            ));
        }
    }

    #[test]
    fn equal_grasps_end_at_the_budget_without_a_certificate_when_epsilon_is_tight() {
        let config = RaceConfig {
            epsilon: 0.001,
            delta: 0.05,
            batch: 10,
            max_perturbations: 200,
        };
        let race = run_race(&[0.5, 0.5, 0.5], config, 3);
        assert!(
            matches!(
                race.end(),
                Some(RaceEnd::BudgetHit {
                    perturbations: 200,
                    rounds: 20,
                    ..
                })
            ),
            "{:?}",
            race.end()
        );
        assert_eq!(race.next_batch(), None);
        assert_eq!(
            race.clone().absorb(&BitRows::zeroed(10, 3)),
            Err(InvalidRound::Ended)
        );
        let report = race.report().expect("ended");
        assert_eq!(report.ruled_out, vec![None; 3]);
    }

    #[test]
    fn the_race_is_deterministic_and_checks_its_input() {
        let rates = [0.7, 0.72, 0.4];
        let a = run_race(&rates, RaceConfig::default(), 11);
        let b = run_race(&rates, RaceConfig::default(), 11);
        assert_eq!(a.end(), b.end());
        assert_eq!(a.contenders(), b.contenders());
        let mut race = Race::new(3, RaceConfig::default()).expect("valid");
        assert_eq!(
            race.absorb(&BitRows::zeroed(1, 3)),
            Err(InvalidRound::Rows {
                expected: 20,
                got: 1
            })
        );
        assert_eq!(
            race.absorb(&BitRows::zeroed(20, 2)),
            Err(InvalidRound::Width {
                expected: 3,
                got: 2
            })
        );
        assert_eq!(race.report(), None, "not ended");
        // One grasp alone is the best at once; none has no leader.
        let single = Race::new(1, RaceConfig::default()).expect("valid");
        assert!(matches!(
            single.end(),
            Some(RaceEnd::Certified { leader: 0, .. })
        ));
        let empty = Race::new(0, RaceConfig::default()).expect("valid");
        assert_eq!(
            (empty.end(), empty.next_batch(), empty.leader()),
            (None, None, None)
        );
    }

    #[test]
    fn settings_outside_their_ranges_are_refused_by_name() {
        let refused = |c: RaceConfig| c.validate().expect_err("refused").name;
        let d = RaceConfig::default();
        for epsilon in [0.0, 1.0, -0.1, f64::NAN] {
            assert_eq!(refused(RaceConfig { epsilon, ..d }), "epsilon");
        }
        for delta in [0.0, 1.0, 2.0] {
            assert_eq!(refused(RaceConfig { delta, ..d }), "delta");
        }
        assert_eq!(refused(RaceConfig { batch: 1, ..d }), "batch");
        assert_eq!(
            refused(RaceConfig {
                max_perturbations: 10,
                batch: 20,
                ..d
            }),
            "max-perturbations"
        );
    }
}
