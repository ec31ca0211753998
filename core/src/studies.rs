//! Analyses behind the paper's studies, computed from the success matrix of one
//! non-adaptive run: Q* at every prefix of the perturbations (Section V-D, Fig. 10), the
//! suggested stopping rule, and the outcome of one adaptive elimination step simulated exactly
//! (Section V-F, Figs. 14 and 15): expected and worst case over the random tie-breaking.
//!
//! ```
//! use grasp_core::plan::SuccessMatrix;
//! use grasp_core::studies::{prefix_q_star, simulate_elimination};
//! // Two perturbations, three grasps: grasp 0 succeeds on both, grasp 2 on the second only.
//! let mut matrix = SuccessMatrix::zeroed(2, 3);
//! matrix.bits.set(0, 0);
//! matrix.bits.set(1, 0);
//! matrix.bits.set(1, 2);
//! let prefix = prefix_q_star(&matrix);
//! assert_eq!(prefix[1].q_star, 1.0);
//! // After one perturbation keep one grasp: grasp 0 is the only one with a success.
//! let outcome = simulate_elimination(&matrix, 1, 1);
//! assert_eq!((outcome.expected, outcome.worst), (1.0, 1.0));
//! ```

use crate::plan::SuccessMatrix;

/// Q* after the first `n` perturbations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrefixPoint {
    pub n: u64,
    pub q_star: f64,
    /// The best grasp at this prefix (lowest id among ties).
    pub best: usize,
}

/// Q* and the best grasp after each prefix `1..=rows` of the matrix.
pub fn prefix_q_star(matrix: &SuccessMatrix) -> Vec<PrefixPoint> {
    let mut counts = vec![0u64; matrix.grasps()];
    let mut points = Vec::with_capacity(matrix.rows() as usize);
    for row in 0..matrix.rows() {
        for (g, count) in counts.iter_mut().enumerate() {
            *count += u64::from(matrix.get(row, g));
        }
        let (best, top) =
            counts.iter().enumerate().fold(
                (0, 0),
                |(b, t), (g, &c)| if c > t { (g, c) } else { (b, t) },
            );
        points.push(PrefixPoint {
            n: row + 1,
            q_star: top as f64 / (row + 1) as f64,
            best,
        });
    }
    points
}

/// The prefix after which the best grasp never changes again.
pub fn best_settles_at(points: &[PrefixPoint]) -> Option<u64> {
    let last = points.last()?.best;
    let unsettled = points.iter().rposition(|p| p.best != last);
    Some(unsettled.map_or(1, |i| points[i + 1].n))
}

/// The paper's suggested stopping rule, fenced: stop at the first prefix `n >= window` and
/// `n >= min_perturbations` at which Q* has varied by less than `tolerance` (relative to its
/// largest value) over the last `window` prefixes. `None` if it never stops.
///
/// Unfenced (`min_perturbations` 0) the rule is unsafe: in the first draws some grasps succeed
/// on every one, Q* sits at 1 for a whole window and the rule stops there (docs/results.md,
/// "Number of perturbations"). It carries no guarantee even fenced; `--strategy race` is the
/// stopping rule with one.
pub fn stopping_point(
    points: &[PrefixPoint],
    window: usize,
    tolerance: f64,
    min_perturbations: u64,
) -> Option<u64> {
    let window = window.max(1);
    points.windows(window).find_map(|w| {
        let (lo, hi) = w.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| {
            (lo.min(p.q_star), hi.max(p.q_star))
        });
        let n = w[w.len() - 1].n;
        (n >= min_perturbations && hi > 0.0 && (hi - lo) / hi < tolerance).then_some(n)
    })
}

/// One adaptive elimination step after `m1` perturbations, keeping `keep` grasps, simulated
/// on a non-adaptive run's matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EliminationOutcome {
    /// E[Q*(adaptive)] / Q*(non-adaptive) over the uniformly random choice among tied grasps.
    pub expected: f64,
    /// The same when the tie-break keeps the tied grasps with the lowest final Q.
    pub worst: f64,
    /// Grasp evaluations relative to the non-adaptive run: (|G| m1 + keep (N - m1)) / (N |G|).
    pub eta_hat: f64,
}

/// Simulate keeping the `keep` grasps with the most successes in the first `m1` perturbations
/// (ties broken at random), which are then evaluated on all `N` rows. A survivor's final Q is its
/// count over all rows, so the adaptive Q* is the largest final Q among the survivors.
pub fn simulate_elimination(matrix: &SuccessMatrix, m1: u64, keep: usize) -> EliminationOutcome {
    let counts = SuccessCounts::new(matrix);
    let m1 = m1.min(matrix.rows());
    simulate_elimination_with(&counts.prefix(m1), &counts.total, matrix.rows(), m1, keep)
}

/// Per-grasp success counts of a matrix, for simulating many eliminations without rereading it.
#[derive(Debug, Clone)]
pub struct SuccessCounts {
    /// `by_row[r][g]`: successes of grasp `g` in rows `0..=r`.
    by_row: Vec<Vec<u64>>,
    /// Successes over all rows.
    pub total: Vec<u64>,
}

impl SuccessCounts {
    pub fn new(matrix: &SuccessMatrix) -> SuccessCounts {
        let mut running = vec![0u64; matrix.grasps()];
        let mut by_row = Vec::with_capacity(matrix.rows() as usize);
        for row in 0..matrix.rows() {
            for (g, count) in running.iter_mut().enumerate() {
                *count += u64::from(matrix.get(row, g));
            }
            by_row.push(running.clone());
        }
        SuccessCounts {
            by_row,
            total: running,
        }
    }

    /// Successes in the first `rows` rows.
    pub fn prefix(&self, rows: u64) -> Vec<u64> {
        match rows {
            0 => vec![0; self.total.len()],
            r => self.by_row[(r as usize).min(self.by_row.len()) - 1].clone(),
        }
    }
}

/// [`simulate_elimination`] from counts: `early[g]` successes in the first `m1` of `n` rows,
/// `total[g]` in all of them.
pub fn simulate_elimination_with(
    early: &[u64],
    total: &[u64],
    n: u64,
    m1: u64,
    keep: usize,
) -> EliminationOutcome {
    let grasps = total.len();
    let keep = keep.clamp(1, grasps.max(1));
    let m1 = m1.min(n);
    let q_max = total.iter().copied().max().unwrap_or(0);
    let eta_hat = if n == 0 || grasps == 0 {
        1.0
    } else {
        (grasps as f64 * m1 as f64 + keep as f64 * (n - m1) as f64) / (n as f64 * grasps as f64)
    };
    if q_max == 0 {
        // Nothing succeeds anywhere: every choice is as good as the full run.
        return EliminationOutcome {
            expected: 1.0,
            worst: 1.0,
            eta_hat,
        };
    }
    let mut by_early: Vec<u64> = early.to_vec();
    by_early.sort_unstable_by(|a, b| b.cmp(a));
    let cut = by_early[keep - 1];
    // Sure survivors (strictly above the cut) and the tied group at the cut.
    let sure_best = (0..grasps)
        .filter(|&g| early[g] > cut)
        .map(|g| total[g])
        .max()
        .unwrap_or(0);
    let sure = (0..grasps).filter(|&g| early[g] > cut).count();
    let mut tied: Vec<u64> = (0..grasps)
        .filter(|&g| early[g] == cut)
        .map(|g| total[g])
        .collect();
    tied.sort_unstable_by(|a, b| b.cmp(a));
    let t = tied.len();
    let k = keep - sure;
    // The best of a uniform k-subset of t is the i-th largest (1-based) with probability
    // C(t - i, k - 1) / C(t, k); P(1) = k / t, P(i + 1) / P(i) = (t - i - k + 1) / (t - i).
    let mut expected = 0.0;
    let mut p = k as f64 / t as f64;
    for (i, &q) in tied.iter().enumerate().take(t - k + 1) {
        expected += p * sure_best.max(q) as f64;
        let i = (i + 1) as f64;
        if (t as f64 - i) > 0.0 {
            p *= (t as f64 - i - k as f64 + 1.0) / (t as f64 - i);
        }
    }
    let worst = sure_best.max(tied[t - k]);
    EliminationOutcome {
        expected: expected / q_max as f64,
        worst: worst as f64 / q_max as f64,
        eta_hat,
    }
}

/// Spearman's rank correlation of paired samples (ties get their average rank); `None` for
/// fewer than two pairs or when either side is constant.
pub fn spearman(pairs: &[(f64, f64)]) -> Option<f64> {
    if pairs.len() < 2 {
        return None;
    }
    let xs = average_ranks(&pairs.iter().map(|p| p.0).collect::<Vec<_>>());
    let ys = average_ranks(&pairs.iter().map(|p| p.1).collect::<Vec<_>>());
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in xs.iter().zip(&ys) {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
        syy += (y - my) * (y - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// 1-based ranks, ties sharing their average rank.
fn average_ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0.0; values.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && values[order[end]] == values[order[start]] {
            end += 1;
        }
        let rank = (start + end + 1) as f64 / 2.0;
        for &i in &order[start..end] {
            ranks[i] = rank;
        }
        start = end;
    }
    ranks
}

#[cfg(test)]
mod tests {
    #[test]
    fn spearman_of_known_samples() {
        let monotone = [(1.0, 10.0), (2.0, 20.0), (3.0, 25.0), (4.0, 100.0)];
        assert_eq!(spearman(&monotone), Some(1.0));
        let reversed: Vec<(f64, f64)> = monotone.iter().map(|&(x, y)| (x, -y)).collect();
        assert_eq!(spearman(&reversed), Some(-1.0));
        // Ties: ranks (1, 2.5, 2.5, 4) against (1, 2, 3, 4): 0.9487 (= 3 / sqrt(10)).
        let tied = [(1.0, 1.0), (2.0, 2.0), (2.0, 3.0), (3.0, 4.0)];
        assert!((spearman(&tied).unwrap() - 3.0 / 10f64.sqrt()).abs() < 1e-12);
        assert_eq!(spearman(&[(1.0, 1.0), (1.0, 2.0)]), None);
        assert_eq!(spearman(&[(1.0, 1.0)]), None);
    }

    use super::*;

    /// A matrix from rows of '1'/'0' per grasp.
    fn matrix(rows: &[&str]) -> SuccessMatrix {
        let mut m = SuccessMatrix::zeroed(rows.len() as u64, rows[0].len());
        for (r, row) in rows.iter().enumerate() {
            for (g, c) in row.chars().enumerate() {
                if c == '1' {
                    m.bits.set(r as u64, g);
                }
            }
        }
        m
    }

    #[test]
    fn prefixes_track_the_running_best() {
        let m = matrix(&["010", "001", "001", "001"]);
        let p = prefix_q_star(&m);
        assert_eq!(
            p.iter().map(|x| x.best).collect::<Vec<_>>(),
            vec![1, 1, 2, 2]
        );
        assert_eq!(p[3].q_star, 0.75);
        assert_eq!(best_settles_at(&p), Some(3));
        // Q* = 1, 0.5, 0.67, 0.75: no two consecutive prefixes within 5%.
        assert_eq!(stopping_point(&p, 2, 0.05, 0), None);
        assert_eq!(stopping_point(&p, 2, 0.2, 0), Some(4));
        // Fenced: not before the minimum; a run shorter than the minimum never stops.
        assert_eq!(stopping_point(&p, 2, 0.2, 4), Some(4));
        assert_eq!(stopping_point(&p, 2, 0.2, 5), None);
    }

    #[test]
    fn the_stopping_rule_waits_for_a_quiet_window() {
        let p: Vec<PrefixPoint> = [1.0, 0.5, 0.67, 0.75, 0.76, 0.77, 0.77]
            .iter()
            .enumerate()
            .map(|(i, &q)| PrefixPoint {
                n: i as u64 + 1,
                q_star: q,
                best: 0,
            })
            .collect();
        // Windows of 3: [0.75, 0.76, 0.77] varies by 2.6%, the first under 5%.
        assert_eq!(stopping_point(&p, 3, 0.05, 0), Some(6));
        assert_eq!(stopping_point(&p, 3, 0.001, 0), None);
    }

    #[test]
    fn ties_are_averaged_exactly_and_the_worst_case_keeps_the_weakest() {
        // After one row grasps 0..4 are tied at 1 success; finally they have 4, 3, 2, 1.
        let m = matrix(&["1111", "1110", "1100", "1000"]);
        // Keep 2 of the 4 tied: best of a random pair. P(best is rank 1) = 1/2, rank 2 = 1/3,
        // rank 3 = 1/6: E = (4/2 + 3/3 + 2/6) / 4 = 3.333 / 4.
        let o = simulate_elimination(&m, 1, 2);
        assert!(
            (o.expected - (2.0 + 1.0 + 1.0 / 3.0) / 4.0).abs() < 1e-12,
            "{o:?}"
        );
        assert_eq!(o.worst, 2.0 / 4.0);
        assert!((o.eta_hat - (4.0 * 1.0 + 2.0 * 3.0) / 16.0).abs() < 1e-12);
        // Keeping everything loses nothing and costs everything.
        let all = simulate_elimination(&m, 1, 4);
        assert_eq!((all.expected, all.worst, all.eta_hat), (1.0, 1.0, 1.0));
        // After two rows the counts are 2, 2, 2, 1: keep 1 of the three tied (finals 4, 3, 2).
        let o = simulate_elimination(&m, 2, 1);
        assert!((o.expected - 3.0 / 4.0).abs() < 1e-12, "{o:?}");
        assert_eq!(o.worst, 0.5);
        // After three rows the counts are 3, 3, 2, 1: keeping three keeps grasp 0.
        let o = simulate_elimination(&m, 3, 3);
        assert_eq!((o.expected, o.worst), (1.0, 1.0));
    }

    #[test]
    fn the_expectation_matches_enumerating_every_subset() {
        // Six tied grasps with distinct finals, keep 3: average over all 20 subsets.
        let m = matrix(&["111111", "110101", "101100", "100010", "010001"]);
        let o = simulate_elimination(&m, 1, 3);
        let finals: Vec<u64> = (0..6)
            .map(|g| (0..5).filter(|&r| m.get(r, g)).count() as u64)
            .collect();
        assert_eq!(finals, vec![4, 3, 2, 3, 2, 3]);
        let mut sum = 0.0;
        let mut subsets = 0;
        for a in 0..6 {
            for b in a + 1..6 {
                for c in b + 1..6 {
                    sum += finals[a].max(finals[b]).max(finals[c]) as f64;
                    subsets += 1;
                }
            }
        }
        assert!(
            (o.expected - sum / subsets as f64 / 4.0).abs() < 1e-12,
            "{o:?}"
        );
    }
}
