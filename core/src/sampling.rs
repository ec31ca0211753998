//! Tolerance sampling: perturbation `k` of a job is drawn from its own random stream, keyed by
//! `(job seed, k)`, so it is the same whichever other indices are drawn, in whatever order, on
//! whatever thread or machine (model notes, "Reproducibility").
//!
//! The stream is ChaCha8 with the job seed as key and `k` as the 64-bit stream number. A draw
//! that is not a valid part (self-intersecting, reversed, or with coincident consecutive
//! vertices) is redrawn from the *same* stream, up to [`SamplerConfig::max_attempts`] times; an
//! index that never yields a valid polygon is reported as [`Draw::Invalid`] and fails every
//! grasp downstream.
//!
//! ```
//! use grasp_core::part::Part;
//! use grasp_core::sampling::{PerturbationSampler, PerturbedPart, SamplerConfig};
//! let part = Part::from_json_str(r#"{"name":"r","vertices":[[0,0],[40,0],[40,20],[0,20]]}"#).unwrap();
//! let sampler = PerturbationSampler::new(&part, 7, SamplerConfig::default());
//! let mut a = PerturbedPart::default();
//! let mut b = PerturbedPart::default();
//! sampler.draw_into(3, &mut a);
//! sampler.draw_into(0, &mut b);
//! sampler.draw_into(3, &mut b);
//! assert_eq!(a, b);
//! ```

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::geometry::{NearbyEdges, Point, Vector, has_self_intersection, signed_area};
use crate::part::Part;
use crate::tolerance::Sigmas;

/// How perturbations are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SamplerConfig {
    /// Draws tried per index before the index is declared invalid (at least 1).
    pub max_attempts: u32,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        SamplerConfig { max_attempts: 32 }
    }
}

/// One perturbed part: the nominal vertices and COM moved by the tolerance noise. Vertex `i`
/// corresponds to nominal vertex `i`, so edge indices carry over.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PerturbedPart {
    pub vertices: Vec<Point>,
    pub com: Point,
}

/// What drawing one index produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Draw {
    /// A valid polygon, after `redraws` rejected attempts.
    Valid { redraws: u32 },
    /// No valid polygon in `attempts` tries; the output buffer holds the last rejected draw.
    Invalid { attempts: u32 },
}

impl Draw {
    pub fn is_valid(self) -> bool {
        matches!(self, Draw::Valid { .. })
    }
    /// Rejected attempts spent on this index.
    pub fn redraws(self) -> u32 {
        match self {
            Draw::Valid { redraws } => redraws,
            Draw::Invalid { attempts } => attempts,
        }
    }
}

/// Draws perturbations of one nominal part for one job seed.
#[derive(Debug, Clone)]
pub struct PerturbationSampler {
    nominal: Vec<Point>,
    com: Point,
    sigmas: Sigmas,
    key: [u8; 32],
    config: SamplerConfig,
    /// The nominal outline's edge pairs by distance, for the simple-polygon test of each draw.
    nearby: Option<NearbyEdges>,
}

impl PerturbationSampler {
    /// A sampler for `part` with the part's own tolerance.
    pub fn new(part: &Part, seed: u64, config: SamplerConfig) -> Self {
        let sigmas = part.tolerance().resolve(part.r_max());
        Self::with_sigmas(part.vertices().to_vec(), part.com(), sigmas, seed, config)
    }

    /// A sampler for an explicit nominal outline (counter-clockwise) and sigmas in part units.
    pub fn with_sigmas(
        nominal: Vec<Point>,
        com: Point,
        sigmas: Sigmas,
        seed: u64,
        config: SamplerConfig,
    ) -> Self {
        // The key is a pure function of the seed (PCG expansion inside `seed_from_u64`).
        let key = ChaCha8Rng::seed_from_u64(seed).get_seed();
        PerturbationSampler {
            nearby: NearbyEdges::new(&nominal),
            nominal,
            com,
            sigmas,
            key,
            config: SamplerConfig {
                max_attempts: config.max_attempts.max(1),
            },
        }
    }

    pub fn sigmas(&self) -> Sigmas {
        self.sigmas
    }

    /// The random stream of perturbation `index`.
    fn stream(&self, index: u64) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::from_seed(self.key);
        rng.set_stream(index);
        rng
    }

    /// Draw perturbation `index` into `out`, reusing its allocation.
    pub fn draw_into(&self, index: u64, out: &mut PerturbedPart) -> Draw {
        self.draw_into_unless(index, out, || false)
            .unwrap_or(Draw::Invalid {
                attempts: self.config.max_attempts,
            })
    }

    /// [`PerturbationSampler::draw_into`], asking `abandoned` before every attempt: `None` as
    /// soon as it says yes, so a hopeless tolerance on a large part cannot hold a caller that
    /// went away for all its redraws.
    pub fn draw_into_unless(
        &self,
        index: u64,
        out: &mut PerturbedPart,
        abandoned: impl Fn() -> bool,
    ) -> Option<Draw> {
        let mut rng = self.stream(index);
        let n = self.nominal.len();
        out.vertices.clear();
        out.vertices.extend_from_slice(&self.nominal);
        for attempt in 0..self.config.max_attempts {
            if abandoned() {
                return None;
            }
            for (v, nominal) in out.vertices.iter_mut().zip(&self.nominal) {
                *v = nominal + gaussian(&mut rng, self.sigmas.vertex);
            }
            out.com = self.com + gaussian(&mut rng, self.sigmas.com);
            if self.is_valid(&out.vertices) {
                return Some(Draw::Valid { redraws: attempt });
            }
        }
        debug_assert_eq!(out.vertices.len(), n);
        Some(Draw::Invalid {
            attempts: self.config.max_attempts,
        })
    }

    /// [`is_valid_outline`] of a draw of this sampler, the simple-polygon test from the nominal
    /// outline's nearby edge pairs.
    fn is_valid(&self, vertices: &[Point]) -> bool {
        match &self.nearby {
            Some(nearby) => {
                distinct_and_counter_clockwise(vertices) && !nearby.crosses_itself(vertices)
            }
            None => is_valid_outline(vertices),
        }
    }

    /// Draw perturbation `index` into a new buffer.
    pub fn draw(&self, index: u64) -> (PerturbedPart, Draw) {
        let mut out = PerturbedPart::default();
        let draw = self.draw_into(index, &mut out);
        (out, draw)
    }
}

#[inline]
fn gaussian(rng: &mut ChaCha8Rng, sigma: f64) -> Vector {
    let x: f64 = StandardNormal.sample(rng);
    let y: f64 = StandardNormal.sample(rng);
    Vector::new(x * sigma, y * sigma)
}

/// A perturbed outline is a part only if it is still a simple, counter-clockwise polygon with
/// distinct consecutive vertices: otherwise its edges no longer correspond to the nominal ones.
pub fn is_valid_outline(vertices: &[Point]) -> bool {
    distinct_and_counter_clockwise(vertices) && !has_self_intersection(vertices)
}

/// The first two tests of [`is_valid_outline`]: consecutive vertices distinct, positive area.
fn distinct_and_counter_clockwise(vertices: &[Point]) -> bool {
    let n = vertices.len();
    (0..n).all(|i| vertices[i] != vertices[(i + 1) % n]) && signed_area(vertices) > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::part::PartSpec;
    use crate::tolerance::{Sigma, ToleranceSpec};

    fn rectangle(vertex_sigma: f64, com_sigma: f64) -> Part {
        Part::from_spec(PartSpec {
            name: "r".into(),
            units: "mm".into(),
            description: None,
            vertices: vec![[0.0, 0.0], [40.0, 0.0], [40.0, 20.0], [0.0, 20.0]],
            com: None,
            tolerance: Some(ToleranceSpec {
                vertex_sigma: Sigma::FractionOfRMax(vertex_sigma),
                com_sigma: Sigma::FractionOfRMax(com_sigma),
            }),
            gripper: None,
            drawing: None,
        })
        .expect("valid")
    }

    #[test]
    fn zero_tolerance_reproduces_the_nominal_part() {
        let part = rectangle(0.0, 0.0);
        let sampler = PerturbationSampler::new(&part, 1, SamplerConfig::default());
        let (p, draw) = sampler.draw(5);
        assert_eq!(draw, Draw::Valid { redraws: 0 });
        assert_eq!(p.vertices, part.vertices());
        assert_eq!(p.com, part.com());
    }

    #[test]
    fn seeds_and_indices_give_different_draws() {
        let part = rectangle(0.02, 0.07);
        let a = PerturbationSampler::new(&part, 1, SamplerConfig::default());
        let b = PerturbationSampler::new(&part, 2, SamplerConfig::default());
        assert_ne!(a.draw(0).0, a.draw(1).0);
        assert_ne!(a.draw(0).0, b.draw(0).0);
        assert_eq!(a.draw(9).0, a.clone().draw(9).0);
    }

    #[test]
    fn empirical_sigma_matches_the_tolerance() {
        let part = rectangle(0.05, 0.1);
        let sampler = PerturbationSampler::new(&part, 11, SamplerConfig::default());
        let sigmas = sampler.sigmas();
        let n = 4000;
        let (mut sum2_v, mut sum2_c) = (0.0, 0.0);
        for k in 0..n {
            let (p, draw) = sampler.draw(k);
            assert!(draw.is_valid());
            sum2_v += (p.vertices[2] - part.vertices()[2]).norm_squared() / 2.0;
            sum2_c += (p.com - part.com()).norm_squared() / 2.0;
        }
        let sd_v = (sum2_v / n as f64).sqrt();
        let sd_c = (sum2_c / n as f64).sqrt();
        // 4000 samples of a chi-square with 2 dof: relative error of the sd about 1%.
        assert!((sd_v / sigmas.vertex - 1.0).abs() < 0.05, "{sd_v}");
        assert!((sd_c / sigmas.com - 1.0).abs() < 0.05, "{sd_c}");
    }

    #[test]
    fn hopeless_tolerance_is_reported_invalid_after_bounded_attempts() {
        // A thin triangle with sigma = R_max: most draws flip or cross.
        let part = Part::from_spec(PartSpec {
            name: "sliver".into(),
            units: "mm".into(),
            description: None,
            vertices: vec![[0.0, 0.0], [100.0, 0.0], [100.0, 0.1]],
            com: None,
            tolerance: Some(ToleranceSpec {
                vertex_sigma: Sigma::FractionOfRMax(1.0),
                com_sigma: Sigma::FractionOfRMax(0.0),
            }),
            gripper: None,
            drawing: None,
        })
        .expect("valid");
        let sampler = PerturbationSampler::new(&part, 3, SamplerConfig { max_attempts: 1 });
        let outcomes: Vec<Draw> = (0..200).map(|k| sampler.draw(k).1).collect();
        // A triangle is always simple; about half the draws are clockwise.
        let invalid = outcomes.iter().filter(|d| !d.is_valid()).count();
        assert!((60..140).contains(&invalid), "{invalid}");
        assert!(outcomes.iter().all(|d| matches!(
            d,
            Draw::Valid { redraws: 0 } | Draw::Invalid { attempts: 1 }
        )));
        let patient = PerturbationSampler::new(&part, 3, SamplerConfig { max_attempts: 32 });
        let redrawn: Vec<Draw> = (0..200).map(|k| patient.draw(k).1).collect();
        assert!(redrawn.iter().all(|d| d.is_valid()));
        assert!(redrawn.iter().any(|d| d.redraws() > 0));
    }

    #[test]
    fn outline_validity() {
        let square = [
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(1.0, 1.0),
            Point::new(0.0, 1.0),
        ];
        assert!(is_valid_outline(&square));
        let mut reversed = square;
        reversed.reverse();
        assert!(!is_valid_outline(&reversed));
        let repeated = [square[0], square[1], square[1], square[2]];
        assert!(!is_valid_outline(&repeated));
    }
}
