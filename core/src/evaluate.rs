//! f_gamma over one part: every active grasp's outcome on one (perturbed) part, with the push
//! results batched into similar configuration sets (Algorithm 1, steps 3 to 18).
//!
//! For each grasp: f_C (first contact), then f_alpha (the push). Successful aligned pushes are
//! grouped by the edge they end on; per edge, f_beta computes the closure intervals once over
//! the union of the group's positions, and each grasp succeeds iff its whole interval of
//! positions lies in one of them. Two-point pushes are closed one by one.
//!
//! ```
//! use grasp_core::candidates::{CandidateConfig, generate_candidates};
//! use grasp_core::evaluate::{Evaluator, Scratch};
//! use grasp_core::gripper::Gripper;
//! use grasp_core::model::{ClosureOptions, Margins, ModelConfig};
//! use grasp_core::part::Part;
//! let part = Part::from_json_str(r#"{"name":"r","vertices":[[0,0],[60,0],[60,30],[0,30]]}"#).unwrap();
//! let grasps = generate_candidates(&part, &CandidateConfig::default()).unwrap().grasps;
//! let config = ModelConfig::new(&part, &Gripper::default(), &Margins::default(),
//!                               ClosureOptions::default()).unwrap();
//! let evaluator = Evaluator::new(&grasps, config);
//! let active: Vec<usize> = (0..grasps.len()).collect();
//! let mut outcomes = Vec::new();
//! evaluator.evaluate(part.vertices(), part.com(), &active, &mut Scratch::default(), &mut outcomes);
//! assert!(outcomes.iter().any(|o| o.is_success()));
//! ```

use crate::candidates::Grasp;
use crate::closure::{ClosureSpans, EdgeView, closure_spans, slip_closure_at, two_point_closure};
use crate::contact::{ContactBounds, Jaw, first_contact, first_contact_near};
use crate::geometry::{Point, largest_displacement};
use crate::model::ModelConfig;
use crate::outcome::{ClosureMode, FailureReason, Outcome};
use crate::push::{PUSH_CASES, Push, PushCase, PushedPart, analyze_push_on};

/// Reusable buffers for [`Evaluator::evaluate`], one per thread.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    aligned: Vec<(usize, f64, f64, usize)>,
    queries: Vec<(f64, f64)>,
    view: EdgeView,
    events: Vec<f64>,
    spans: ClosureSpans,
    /// Push cases of the last evaluation, indexed like [`PushCase::ALL`].
    pub push_cases: [u32; PUSH_CASES],
}

/// The most (candidate, edge) entries [`NominalContacts`] holds (32 bytes each): 32 MiB.
pub const MAX_CONTACT_BOUND_EDGES: usize = 1 << 20;

/// Every candidate's [`ContactBounds`] on the nominal outline, so that f_C on a perturbation
/// visits only the edges that can touch. Built once per job (it costs about one f_C per
/// candidate), shared by every shard; none for a job whose bounds would take more than
/// [`MAX_CONTACT_BOUND_EDGES`] entries, which evaluates every edge as before.
#[derive(Debug, Clone, PartialEq)]
pub struct NominalContacts {
    nominal: Vec<Point>,
    bounds: Vec<ContactBounds>,
}

impl NominalContacts {
    /// The bounds of `grasps`' first jaws (of width `jaw_width`) on `nominal` (none beyond
    /// [`MAX_CONTACT_BOUND_EDGES`]).
    pub fn new(nominal: &[Point], grasps: &[Grasp], jaw_width: f64) -> NominalContacts {
        let within = grasps.len().saturating_mul(nominal.len()) <= MAX_CONTACT_BOUND_EDGES;
        let bounds = if within {
            grasps
                .iter()
                .map(|g| ContactBounds::new(nominal, &Jaw::new(g, jaw_width)))
                .collect()
        } else {
            Vec::new()
        };
        NominalContacts {
            nominal: nominal.to_vec(),
            bounds,
        }
    }

    /// How far the farthest vertex of `vertices` lies from its nominal place; `None` for an
    /// outline of another vertex count.
    fn displacement(&self, vertices: &[Point]) -> Option<f64> {
        (vertices.len() == self.nominal.len())
            .then(|| largest_displacement(vertices, &self.nominal))
    }
}

/// Evaluates a fixed candidate set under one model configuration.
#[derive(Debug, Clone)]
pub struct Evaluator<'a> {
    grasps: &'a [Grasp],
    jaws: Vec<Jaw>,
    config: ModelConfig,
    /// The candidates' first-contact bounds on the nominal outline, when known.
    nominal: Option<&'a NominalContacts>,
}

impl<'a> Evaluator<'a> {
    pub fn new(grasps: &'a [Grasp], config: ModelConfig) -> Self {
        let jaws = grasps
            .iter()
            .map(|g| Jaw::new(g, config.jaw_width))
            .collect();
        Evaluator {
            grasps,
            jaws,
            config,
            nominal: None,
        }
    }

    /// The same evaluator, finding first contacts from `nominal`'s bounds (the same outcomes,
    /// sooner, on outlines near the nominal one). `nominal` must belong to these grasps under
    /// this configuration's jaw width; one without bounds for every grasp (another candidate
    /// count, or beyond the size limit) is ignored.
    pub fn near(self, nominal: &'a NominalContacts) -> Self {
        let fits = nominal.bounds.len() == self.grasps.len();
        Evaluator {
            nominal: fits.then_some(nominal),
            ..self
        }
    }

    pub fn grasps(&self) -> &[Grasp] {
        self.grasps
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Outcomes of the grasps `active` (indices into the candidate set) on the part with
    /// `vertices` (counter-clockwise) and `com`; `outcomes[j]` belongs to `active[j]`.
    pub fn evaluate(
        &self,
        vertices: &[Point],
        com: Point,
        active: &[usize],
        scratch: &mut Scratch,
        outcomes: &mut Vec<Outcome>,
    ) {
        let config = &self.config;
        outcomes.clear();
        outcomes.resize(active.len(), Outcome::Failure(FailureReason::NoClosure));
        scratch.aligned.clear();
        scratch.push_cases = [0; PUSH_CASES];
        let part = PushedPart::new(vertices, com);
        let near = self
            .nominal
            .and_then(|nominal| Some((nominal, nominal.displacement(vertices)?)));
        for (slot, &g) in active.iter().enumerate() {
            let jaw = &self.jaws[g];
            let contact = match near {
                Some((nominal, displacement)) => first_contact_near(
                    vertices,
                    jaw,
                    config.length_tolerance,
                    &nominal.bounds[g],
                    displacement,
                ),
                None => first_contact(vertices, jaw, config.length_tolerance),
            };
            let Some(contact) = contact else {
                outcomes[slot] = Outcome::Failure(FailureReason::NoContact);
                continue;
            };
            match analyze_push_on(&part, jaw, &contact, config) {
                Push::Failed(reason) => outcomes[slot] = Outcome::Failure(reason),
                Push::Aligned(push) => {
                    scratch.push_cases[case_index(push.case)] += 1;
                    scratch
                        .aligned
                        .push((push.edge, push.b_lo, push.b_hi, slot));
                }
                Push::TwoPoint(push) => {
                    scratch.push_cases[case_index(PushCase::TwoPoint)] += 1;
                    outcomes[slot] = match two_point_closure(vertices, &push, config) {
                        Some(mode) => Outcome::Success(mode),
                        None => Outcome::Failure(FailureReason::NoClosure),
                    };
                }
            }
        }
        // Similar configuration sets: aligned pushes grouped by edge.
        scratch
            .aligned
            .sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        let mut start = 0;
        while start < scratch.aligned.len() {
            let edge = scratch.aligned[start].0;
            let end = start
                + scratch.aligned[start..]
                    .iter()
                    .take_while(|a| a.0 == edge)
                    .count();
            scratch.queries.clear();
            for &(_, lo, hi, _) in &scratch.aligned[start..end] {
                match scratch.queries.last_mut() {
                    Some(last) if lo <= last.1 => last.1 = last.1.max(hi),
                    _ => scratch.queries.push((lo, hi)),
                }
            }
            scratch.view.load(vertices, edge);
            closure_spans(
                &scratch.view,
                &scratch.queries,
                config,
                &mut scratch.events,
                &mut scratch.spans,
            );
            for &(_, lo, hi, slot) in &scratch.aligned[start..end] {
                outcomes[slot] = match scratch.spans.query(lo, hi) {
                    Some(mode) => Outcome::Success(mode),
                    None if config.closure.slip
                        && lo == hi
                        && slip_closure_at(&scratch.view, vertices, com, lo, config) =>
                    {
                        Outcome::Success(ClosureMode::Slip)
                    }
                    None => Outcome::Failure(FailureReason::NoClosure),
                };
            }
            start = end;
        }
    }
}

fn case_index(case: PushCase) -> usize {
    PushCase::ALL.iter().position(|&c| c == case).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::part::Part;
    use crate::plan::{JobContext, PlanConfig};

    #[test]
    fn bounds_beyond_their_limit_are_left_out_and_change_nothing() {
        let part = Part::from_json_str(r#"{"name":"r","vertices":[[0,0],[60,0],[60,30],[0,30]]}"#)
            .expect("valid part");
        // The job's candidates, model and bounds, as every shard has them.
        let job = JobContext::new(&part, &PlanConfig::default()).expect("defaults");
        let (grasps, config, nominal) = (&job.candidates.grasps, job.model, &job.nominal_contacts);
        assert_eq!(nominal.bounds.len(), grasps.len());
        // So many candidates that their bounds would pass the limit: none are kept.
        let many: Vec<Grasp> = grasps
            .iter()
            .cycle()
            .take(MAX_CONTACT_BOUND_EDGES / part.vertices().len() + 1)
            .copied()
            .collect();
        let too_many = NominalContacts::new(part.vertices(), &many, config.jaw_width);
        assert!(too_many.bounds.is_empty());
        let active: Vec<usize> = (0..grasps.len()).collect();
        let moved: Vec<Point> = part
            .vertices()
            .iter()
            .map(|v| v + crate::geometry::Vector::new(0.3, -0.2))
            .collect();
        let outcomes = |evaluator: &Evaluator| {
            let mut outcomes = Vec::new();
            evaluator.evaluate(
                &moved,
                part.com(),
                &active,
                &mut Scratch::default(),
                &mut outcomes,
            );
            outcomes
        };
        let plain = outcomes(&Evaluator::new(grasps, config));
        assert_eq!(
            outcomes(&Evaluator::new(grasps, config).near(nominal)),
            plain
        );
        assert_eq!(
            outcomes(&Evaluator::new(&many, config).near(&too_many))[..],
            plain[..]
        );
        assert!(
            Evaluator::new(&many, config)
                .near(&too_many)
                .nominal
                .is_none()
        );
    }
}
