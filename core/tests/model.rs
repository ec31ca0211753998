//! Known answers of the push and closure model: hand-worked cases for every push region,
//! contact type and closure mode, each checked through the same code path the planner uses.

use grasp_core::candidates::{Grasp, JawSide};
use grasp_core::contact::{ContactKind, Jaw, JawCorner, first_contact};
use grasp_core::evaluate::{Evaluator, Scratch};
use grasp_core::geometry::{Point, Vector, rotate};
use grasp_core::gripper::{Gripper, JawWidth};
use grasp_core::model::{ClosureOptions, Margins, ModelConfig};
use grasp_core::outcome::{ClosureMode, FailureReason, Outcome};
use grasp_core::part::{Part, PartSpec};
use grasp_core::push::{Push, PushCase, analyze_push};
use grasp_core::sampling::{PerturbationSampler, PerturbedPart, SamplerConfig};
use grasp_core::tolerance::{Sigma, ToleranceSpec};

fn part(vertices: &[(f64, f64)], com: Option<(f64, f64)>, sigma: f64) -> Part {
    Part::from_spec(PartSpec {
        name: "hand-built".into(),
        units: "mm".into(),
        description: None,
        vertices: vertices.iter().map(|&(x, y)| [x, y]).collect(),
        com: com.map(|(x, y)| [x, y]),
        tolerance: Some(ToleranceSpec {
            vertex_sigma: Sigma::FractionOfRMax(sigma),
            com_sigma: Sigma::FractionOfRMax(sigma),
        }),
        gripper: None,
        drawing: None,
    })
    .expect("valid part")
}

/// A grasp at `contact` on the edge with inward normal `inward`, approach angle `phi_deg`.
fn grasp(contact: (f64, f64), inward: (f64, f64), phi_deg: f64, side: JawSide) -> Grasp {
    let inward = Vector::new(inward.0, inward.1).normalize();
    Grasp {
        id: 0,
        contact: Point::new(contact.0, contact.1),
        approach: rotate(inward, -phi_deg.to_radians()),
        jaw_side: side,
        phi: phi_deg.to_radians(),
        edge: 0,
        filtered_edge: 0,
    }
}

fn config(part: &Part, mu: f64, width: Option<f64>, closure: ClosureOptions) -> ModelConfig {
    let gripper = Gripper {
        jaw_width: width.map_or(JawWidth::FractionOfDMax(0.25), JawWidth::Absolute),
        mu,
        ..Gripper::default()
    };
    ModelConfig::new(part, &gripper, &Margins::default(), closure).expect("valid config")
}

fn push_of(part: &Part, g: &Grasp, config: &ModelConfig) -> Push {
    let jaw = Jaw::new(g, config.jaw_width);
    let contact =
        first_contact(part.vertices(), &jaw, config.length_tolerance).expect("jaw touches");
    analyze_push(part.vertices(), part.com(), &jaw, &contact, config)
}

fn outcome_of(part: &Part, g: &Grasp, config: ModelConfig) -> Outcome {
    let grasps = [*g];
    let evaluator = Evaluator::new(&grasps, config);
    let mut outcomes = Vec::new();
    evaluator.evaluate(
        part.vertices(),
        part.com(),
        &[0],
        &mut Scratch::default(),
        &mut outcomes,
    );
    outcomes[0]
}

/// Q of one grasp over `n` perturbations of `part` (its own tolerance).
fn q_of(part: &Part, g: &Grasp, config: ModelConfig, n: u64) -> (f64, Vec<Outcome>) {
    let grasps = [*g];
    let evaluator = Evaluator::new(&grasps, config);
    let sampler = PerturbationSampler::new(part, 7, SamplerConfig::default());
    let mut perturbed = PerturbedPart::default();
    let mut scratch = Scratch::default();
    let mut outcomes = Vec::new();
    let mut all = Vec::new();
    for k in 0..n {
        assert!(sampler.draw_into(k, &mut perturbed).is_valid());
        evaluator.evaluate(
            &perturbed.vertices,
            perturbed.com,
            &[0],
            &mut scratch,
            &mut outcomes,
        );
        all.push(outcomes[0]);
    }
    let q = all.iter().filter(|o| o.is_success()).count() as f64 / n as f64;
    (q, all)
}

fn aligned_case(push: &Push) -> Option<(PushCase, f64, f64)> {
    match push {
        Push::Aligned(a) => Some((a.case, a.b_lo, a.b_hi)),
        _ => None,
    }
}

/// 60 x 30 rectangle, COM (30, 15): r = 15 above the bottom edge; mu = 0.7 gives
/// r mu = 10.5; w = 0.25 D_max = 16.77; the length margin is 0.01 R_max = 0.335.
fn rectangle() -> Part {
    part(
        &[(0.0, 0.0), (60.0, 0.0), (60.0, 30.0), (0.0, 30.0)],
        None,
        0.0,
    )
}

const UP: (f64, f64) = (0.0, 1.0);

#[test]
fn flat_push_covering_the_com_succeeds_and_one_missing_it_fails() {
    let r = rectangle();
    let c = config(&r, 0.7, None, ClosureOptions::default());
    // Jaw from (40, 0) extending left over [23.2, 40]: covers x = 30.
    let covering = grasp((40.0, 0.0), UP, 0.0, JawSide::Left);
    let push = push_of(&r, &covering, &c);
    let (case, b_lo, b_hi) = aligned_case(&push).expect("aligned");
    assert_eq!(case, PushCase::Line);
    assert!((b_lo - (40.0 - c.jaw_width)).abs() < 1e-9 && b_lo == b_hi);
    assert_eq!(
        outcome_of(&r, &covering, c),
        Outcome::Success(ClosureMode::Friction)
    );
    // Over [3.2, 20]: misses the COM.
    let missing = grasp((20.0, 0.0), UP, 0.0, JawSide::Left);
    assert_eq!(
        push_of(&r, &missing, &c),
        Push::Failed(FailureReason::ComNotCovered)
    );
    assert_eq!(
        outcome_of(&r, &missing, c),
        Outcome::Failure(FailureReason::ComNotCovered)
    );
}

#[test]
fn corner_on_edge_push_regions() {
    let r = rectangle();
    let c = config(&r, 0.7, None, ClosureOptions::default());
    // theta = 10 deg: r tan(theta) = 2.645, so zero-slip needs xi in [-10.5, -2.98).
    let at = |x: f64| grasp((x, 0.0), UP, 10.0, JawSide::Right);
    // xi = -6: zero-slip, aligned where it touched.
    let (case, b_lo, b_hi) = aligned_case(&push_of(&r, &at(24.0), &c)).expect("aligned");
    assert_eq!(case, PushCase::ZeroSlip);
    assert!((b_lo - 24.0).abs() < 1e-9 && b_lo == b_hi);
    // xi = -14: outside the inverse friction cone, conservative slip toward xi = -r mu.
    let (case, b_lo, b_hi) = aligned_case(&push_of(&r, &at(16.0), &c)).expect("aligned");
    assert_eq!(case, PushCase::ConservativeSlip);
    assert!((b_lo - 16.0).abs() < 1e-9, "{b_lo}");
    assert!((b_hi - 19.5).abs() < 1e-9, "{b_hi}");
    assert_eq!(
        outcome_of(&r, &at(16.0), c),
        Outcome::Success(ClosureMode::Friction)
    );
    // xi = -2.9: inside the band but within the margin of the rotation condition.
    assert_eq!(
        push_of(&r, &at(27.1), &c),
        Push::Failed(FailureReason::RotationAway)
    );
    // xi = +2: rotates away from alignment.
    assert_eq!(
        push_of(&r, &at(32.0), &c),
        Push::Failed(FailureReason::RotationAway)
    );
    // theta = 40 deg > alpha = 35 deg, xi = -20: slips with no guaranteed path.
    let steep = grasp((10.0, 0.0), UP, 40.0, JawSide::Right);
    assert_eq!(
        push_of(&r, &steep, &c),
        Push::Failed(FailureReason::UnsafeSlip)
    );
    // A narrow jaw (5 mm) aligned at 22 covers [22, 27]: the COM is not covered.
    let narrow = config(&r, 0.7, Some(5.0), ClosureOptions::default());
    assert_eq!(
        push_of(&r, &at(22.0), &narrow),
        Push::Failed(FailureReason::ComNotCovered)
    );
}

#[test]
fn either_jaw_corner_can_make_the_first_contact() {
    let r = rectangle();
    let c = config(&r, 0.7, None, ClosureOptions::default());
    let w = c.jaw_width;
    // phi = +10 deg with the jaw on the left: the far corner, at x = p - w / cos(10 deg), hits
    // first. Place it at x = 24 (xi = -6, zero-slip).
    let p = 24.0 + w / 10f64.to_radians().cos();
    let g = grasp((p, 0.0), UP, 10.0, JawSide::Left);
    let jaw = Jaw::new(&g, w);
    let contact = first_contact(r.vertices(), &jaw, c.length_tolerance).expect("touches");
    assert_eq!(
        contact.kind,
        ContactKind::CornerOnEdge {
            edge: 0,
            corner: JawCorner::Far
        }
    );
    let (case, b_lo, _) = aligned_case(&push_of(&r, &g, &c)).expect("aligned");
    assert_eq!(case, PushCase::ZeroSlip);
    assert!((b_lo - 24.0).abs() < 1e-9, "{b_lo}");
    assert_eq!(
        outcome_of(&r, &g, c),
        Outcome::Success(ClosureMode::Friction)
    );
}

/// The L-bracket: centroid (26.5, 16.5), outside the material, 6.5 above the inner horizontal
/// edge y = 10 and 16.5 right of the inner vertical edge x = 10. R_max = 56.0 (margin 0.56),
/// D_max = 100 (w = 25).
fn l_bracket() -> Part {
    part(
        &[
            (0.0, 0.0),
            (80.0, 0.0),
            (80.0, 10.0),
            (10.0, 10.0),
            (10.0, 60.0),
            (0.0, 60.0),
        ],
        None,
        0.0,
    )
}

const DOWN: (f64, f64) = (0.0, -1.0);

#[test]
fn a_flat_push_with_the_com_behind_the_edge_succeeds() {
    // Pushing the inner edge y = 10 down from inside the notch: the COM lies behind the edge
    // (on the jaw's side, r = -6.5). The notes' table fails every such push; flat on the edge,
    // the push's forces are all vertical, so only the COM foot x = 26.5 matters, and the jaw
    // over [25, 50] covers it.
    let l = l_bracket();
    let c = config(&l, 0.7, None, ClosureOptions::default());
    let g = grasp((50.0, 10.0), DOWN, 0.0, JawSide::Right);
    let (case, b_lo, _) = aligned_case(&push_of(&l, &g, &c)).expect("aligned");
    assert_eq!(case, PushCase::Line);
    // Edge coordinates run from (80, 10) toward -x: the jaw covers [30, 55].
    assert!((b_lo - 30.0).abs() < 1e-9, "{b_lo}");
    assert_eq!(
        outcome_of(&l, &g, c),
        Outcome::Success(ClosureMode::Friction)
    );
    // Over [40, 65] it does not cover the COM foot, behind the edge as in front of it.
    let missing = grasp((65.0, 10.0), DOWN, 0.0, JawSide::Right);
    assert_eq!(
        push_of(&l, &missing, &c),
        Push::Failed(FailureReason::ComNotCovered)
    );
}

#[test]
fn a_zero_slip_push_with_the_com_behind_the_edge_sticks_by_the_com_distance() {
    // The jaw corner touches the inner edge y = 10 at x = 21.5, tilted 10 degrees, extending
    // toward the COM foot: xi = -5, r = -6.5. The notes' inverse friction cone (|xi| <= |r| mu
    // = 4.55) would call it a slip, and behind the edge a slip runs away from the COM foot. But
    // the table's pressure lies on the material, centred on the COM: its mean distance from the
    // COM is at least 11.3 (`support_distance_bound`), and with that the sticking force's
    // tangent stays at or below 0.19 (limit tan(34.5 deg) = 0.687).
    let l = l_bracket();
    let c = config(&l, 0.7, None, ClosureOptions::default());
    let at = |x: f64| grasp((x, 10.0), DOWN, -10.0, JawSide::Left);
    let (case, b_lo, b_hi) = aligned_case(&push_of(&l, &at(21.5), &c)).expect("aligned");
    assert_eq!(case, PushCase::ZeroSlip);
    // Covering x in [21.5, 46.5], edge coordinates [33.5, 58.5].
    assert!((b_lo - 33.5).abs() < 1e-9 && b_lo == b_hi, "{b_lo}");
    assert_eq!(
        outcome_of(&l, &at(21.5), c),
        Outcome::Success(ClosureMode::Friction)
    );
    // From x = 47, tilted the other way and extending toward the COM foot over [22, 47]:
    // xi = -20.5, the sticking tangent reaches 0.79 as the turn ends (T = 0); it slips, away
    // from the COM foot, so the push fails though the jaw would cover the foot where it touched.
    let far = grasp((47.0, 10.0), DOWN, 10.0, JawSide::Right);
    assert_eq!(
        push_of(&l, &far, &c),
        Push::Failed(FailureReason::UnsafeSlip)
    );
}

/// A block whose short bottom edge (0,0)-(10,0) is followed by an edge rising 5 degrees to
/// (40, 2.62); the COM (13, 15) lies 3 beyond the short edge's end.
fn tipping_block() -> Part {
    let rise = 30.0 * 5f64.to_radians().tan();
    part(
        &[
            (0.0, 0.0),
            (10.0, 0.0),
            (40.0, rise),
            (40.0, 30.0),
            (0.0, 30.0),
        ],
        Some((13.0, 15.0)),
        0.0,
    )
}

#[test]
fn a_flat_push_that_misses_the_com_tips_over_the_edge_end_onto_the_next_edge() {
    // A 20 mm jaw flat on the short edge over [0.5, 20.5] does not cover the COM foot x = 13,
    // which lies beyond the edge's end (10, 0), a vertex on the face. The part tips over it:
    // xi = -3 sticks (|xi| <= r mu - m = 10.2), the 5-degree edge comes down, and there the COM
    // foot lies 4.3 from the vertex, inside the 10.5 of jaw ahead of it.
    let block = tipping_block();
    let c = config(&block, 0.7, Some(20.0), ClosureOptions::default());
    let g = grasp((0.5, 0.0), UP, 0.0, JawSide::Right);
    let (case, b_lo, b_hi) = aligned_case(&push_of(&block, &g, &c)).expect("aligned");
    assert_eq!(case, PushCase::Pivot);
    // On edge 1, from (10, 0): the jaw covers 9.5 behind the vertex and 10.5 ahead.
    assert!((b_lo + 9.5).abs() < 1e-9 && b_lo == b_hi, "{b_lo}");
    // The second jaw, parallel to the tilted edge, meets the top edge's corner (40, 30).
    assert_eq!(
        outcome_of(&block, &g, c),
        Outcome::Success(ClosureMode::Vertex)
    );
    // A 12 mm jaw reaches only 2.5 ahead of the vertex: the tipped jaw misses the COM foot too,
    // and nothing is left to tip over (the jaw's own end is not a vertex of the part).
    let short = config(&block, 0.7, Some(12.0), ClosureOptions::default());
    assert_eq!(
        push_of(&block, &g, &short),
        Push::Failed(FailureReason::ComNotCovered)
    );
}

#[test]
fn a_marginal_push_that_turns_too_slowly_for_a_stroke_fails() {
    // theta = 15 deg: r tan(theta) = 4.02. From x = 21 (xi = -9) the push turns the part
    // within a fraction of its size; from x = 25.5 (xi = -4.5, outside the rotation margin by
    // 0.15) it needs far more than the stroke of 2 R_max = 67: the slow, marginal push the
    // notes warn about, which the physics leaves unsettled.
    let r = rectangle();
    let c = config(&r, 0.7, None, ClosureOptions::default());
    let at = |x: f64| grasp((x, 0.0), UP, 15.0, JawSide::Right);
    let (case, _, _) = aligned_case(&push_of(&r, &at(21.0), &c)).expect("aligned");
    assert_eq!(case, PushCase::ZeroSlip);
    assert_eq!(
        push_of(&r, &at(25.5), &c),
        Push::Failed(FailureReason::LongPush)
    );
    // With no stroke limit the same push is the zero-slip success the notes' table gives.
    let unlimited = ModelConfig {
        push_travel_limit: f64::INFINITY,
        ..c
    };
    assert_eq!(
        outcome_of(&r, &at(25.5), unlimited),
        Outcome::Success(ClosureMode::Friction)
    );
}

#[test]
fn a_second_jaw_corner_landing_on_a_vertex_closes_nothing() {
    // The triangle (0,0), (60,0), (20,40) pushed at (20, 0): the jaw lies over [20, 35], so
    // the second jaw's near corner comes down exactly on the apex, a corner on a vertex whose
    // contact normal is undecided. The lower far corner, which alone would pass the
    // two-contact test, does not touch first.
    let triangle = part(&[(0.0, 0.0), (60.0, 0.0), (20.0, 40.0)], None, 0.0);
    let c = config(&triangle, 0.7, None, ClosureOptions::default());
    let g = grasp((20.0, 0.0), UP, 7.5, JawSide::Right);
    assert!(aligned_case(&push_of(&triangle, &g, &c)).is_some());
    assert_eq!(
        outcome_of(&triangle, &g, c),
        Outcome::Failure(FailureReason::NoClosure)
    );
    // Half a millimetre to the left the apex lies inside the band: vertex closure.
    let inside = grasp((19.5, 0.0), UP, 7.5, JawSide::Right);
    assert_eq!(
        outcome_of(&triangle, &inside, c),
        Outcome::Success(ClosureMode::Vertex)
    );
}

#[test]
fn blocked_zero_slip_rotation_ends_in_a_two_point_contact() {
    // A 1 mm bump under the bottom edge at x in [38, 40] stops the rotation about (26, 0).
    let bumped = part(
        &[
            (0.0, 0.0),
            (38.0, 0.0),
            (38.0, -1.0),
            (40.0, -1.0),
            (40.0, 0.0),
            (60.0, 0.0),
            (60.0, 30.0),
            (0.0, 30.0),
        ],
        Some((30.0, 15.0)),
        0.0,
    );
    let c = config(&bumped, 0.7, None, ClosureOptions::default());
    let g = grasp((26.0, 0.0), UP, 10.0, JawSide::Right);
    match push_of(&bumped, &g, &c) {
        Push::TwoPoint(two) => {
            assert!((two.first - Point::new(26.0, 0.0)).norm() < 1e-9);
            assert!((two.other - Point::new(38.0, -1.0)).norm() < 1e-9);
        }
        other => panic!("expected a two-point push, got {other:?}"),
    }
    assert_eq!(
        outcome_of(&bumped, &g, c),
        Outcome::Success(ClosureMode::Friction)
    );
}

/// A block whose bottom dips between two feet: pivoting on (0, 0), the face meets the foot
/// (10, 1) before the edge to (5, 3) comes down. The top is parallel to the feet's bridge.
fn two_footed(com: (f64, f64)) -> Part {
    part(
        &[
            (0.0, 0.0),
            (5.0, 3.0),
            (10.0, 1.0),
            (20.0, 3.0),
            (20.0, 17.0),
            (0.0, 15.0),
        ],
        Some(com),
        0.0,
    )
}

#[test]
fn a_pivot_stopped_by_a_second_vertex_ends_on_both() {
    // A 20 mm jaw over x in [-5, 15] touches (0, 0) first; the COM (3, 8) is 3 to its side,
    // |xi| = 3 <= r mu - m: the vertex sticks and the part turns toward the edge to (5, 3),
    // 31 degrees up, but the foot (10, 1), 5.7 degrees up and 10 from the pivot, lies inside the
    // jaw's 15 ahead: the face comes to rest on both feet, with the COM foot 3.8 along the bridge.
    let feet = two_footed((3.0, 8.0));
    let c = config(&feet, 0.7, Some(20.0), ClosureOptions::default());
    let g = grasp((15.0, -10.0), UP, 0.0, JawSide::Left);
    let jaw = Jaw::new(&g, c.jaw_width);
    let contact = first_contact(feet.vertices(), &jaw, c.length_tolerance).expect("touches");
    assert_eq!(contact.kind, ContactKind::FaceOnVertex { vertex: 0 });
    match push_of(&feet, &g, &c) {
        Push::TwoPoint(two) => {
            assert!((two.first - Point::new(0.0, 0.0)).norm() < 1e-9);
            assert!((two.other - Point::new(10.0, 1.0)).norm() < 1e-9);
            let bridge = Vector::new(10.0, 1.0).normalize();
            assert!((two.across - bridge).norm() < 1e-9);
            // The jaw still covers [-5, 15] of the bridge's line, now tilted with it.
            assert!((two.jaw_start - Point::new(0.0, 0.0) + bridge * 5.0).norm() < 1e-9);
        }
        other => panic!("expected a two-point push, got {other:?}"),
    }
    // The second jaw, parallel to the bridge, lands flat on the top edge over both feet.
    assert_eq!(
        outcome_of(&feet, &g, c),
        Outcome::Success(ClosureMode::Friction)
    );
    // A 14 mm jaw over [-5, 9] ends 9 ahead of the pivot: it meets the dip's edge with its
    // end, not the foot, and where the part goes then is unknown.
    let short = config(&feet, 0.7, Some(14.0), ClosureOptions::default());
    let g_short = grasp((9.0, -10.0), UP, 0.0, JawSide::Left);
    let jaw = Jaw::new(&g_short, short.jaw_width);
    let contact = first_contact(feet.vertices(), &jaw, short.length_tolerance).expect("touches");
    assert_eq!(contact.kind, ContactKind::FaceOnVertex { vertex: 0 });
    assert_eq!(
        push_of(&feet, &g_short, &short),
        Push::Failed(FailureReason::BlockedPush)
    );
    // With the COM over x = 11 (sticking with mu = 2) the bridge does not cover its foot.
    let beyond = two_footed((11.0, 8.0));
    let c = config(&beyond, 2.0, Some(20.0), ClosureOptions::default());
    assert_eq!(
        push_of(&beyond, &g, &c),
        Push::Failed(FailureReason::ComNotCovered)
    );
}

#[test]
fn anything_in_the_path_of_a_conservative_slip_fails_it() {
    // A 0.5 mm bump under the bottom edge at x in [30, 32], in the region the jaw can sweep
    // while sliding from x = 16 (xi = -14) toward x = 19.5 and turning down onto the edge.
    let bumped = part(
        &[
            (0.0, 0.0),
            (30.0, 0.0),
            (30.0, -0.5),
            (32.0, -0.5),
            (32.0, 0.0),
            (60.0, 0.0),
            (60.0, 30.0),
            (0.0, 30.0),
        ],
        Some((30.0, 15.0)),
        0.0,
    );
    let c = config(&bumped, 0.7, None, ClosureOptions::default());
    let slipping = grasp((16.0, 0.0), UP, 10.0, JawSide::Right);
    assert_eq!(
        push_of(&bumped, &slipping, &c),
        Push::Failed(FailureReason::BlockedPush)
    );
    // Without the bump the same push is a conservative slip.
    let r = rectangle();
    let (case, ..) = aligned_case(&push_of(&r, &slipping, &c)).expect("aligned");
    assert_eq!(case, PushCase::ConservativeSlip);
}

/// A pentagon with a bottom vertex at (25, -4) between gently rising edges.
fn pentagon(com: Option<(f64, f64)>) -> Part {
    part(
        &[
            (0.0, 0.0),
            (25.0, -4.0),
            (60.0, 0.0),
            (60.0, 30.0),
            (0.0, 30.0),
        ],
        com,
        0.0,
    )
}

#[test]
fn face_on_vertex_sticks_or_slides() {
    let p = pentagon(None);
    let c = config(&p, 0.7, Some(20.0), ClosureOptions::default());
    // Band x in [15, 35] from p = (35, -10): the vertex touches the face, 5 mm left of the COM
    // foot; |xi| = 5 <= r mu: it sticks while the right edge comes down.
    let g = grasp((35.0, -10.0), UP, 0.0, JawSide::Left);
    let jaw = Jaw::new(&g, c.jaw_width);
    let contact = first_contact(p.vertices(), &jaw, c.length_tolerance).expect("touches");
    assert_eq!(contact.kind, ContactKind::FaceOnVertex { vertex: 1 });
    let (case, b_lo, b_hi) = aligned_case(&push_of(&p, &g, &c)).expect("aligned");
    assert_eq!(case, PushCase::VertexStick);
    assert_eq!(b_lo, b_hi);
    assert_eq!(
        outcome_of(&p, &g, c),
        Outcome::Success(ClosureMode::Friction)
    );

    // COM at (40, 5): xi = 15 > r mu = 6.3, the vertex slides; with the band x in [23, 43]
    // both extremes still cover the COM foot.
    let p = pentagon(Some((40.0, 5.0)));
    let g = grasp((43.0, -10.0), UP, 0.0, JawSide::Left);
    let (case, b_lo, b_hi) = aligned_case(&push_of(&p, &g, &c)).expect("aligned");
    assert_eq!(case, PushCase::VertexSlide);
    assert!(b_hi - b_lo > 0.5, "{b_lo} {b_hi}");
    assert_eq!(
        outcome_of(&p, &g, c),
        Outcome::Success(ClosureMode::Friction)
    );
}

#[test]
fn contact_edge_cases_fail_conservatively() {
    let r = rectangle();
    let c = config(&r, 0.7, None, ClosureOptions::default());
    // The near corner exactly on vertex (0, 0).
    let g = grasp((0.0, 0.0), UP, 10.0, JawSide::Right);
    assert_eq!(
        outcome_of(&r, &g, c),
        Outcome::Failure(FailureReason::AmbiguousContact)
    );
    // A band beside the part.
    let g = grasp((100.0, 0.0), UP, 0.0, JawSide::Right);
    assert_eq!(
        outcome_of(&r, &g, c),
        Outcome::Failure(FailureReason::NoContact)
    );
}

/// Each closure mode on a part where only it can close, under a small tolerance: Q = 1 and
/// every success is of that mode, so a stubbed mode cannot pass.
#[test]
fn friction_closure_alone() {
    let r = part(
        &[(0.0, 0.0), (60.0, 0.0), (60.0, 30.0), (0.0, 30.0)],
        None,
        0.0005,
    );
    let c = config(&r, 0.7, None, ClosureOptions::default());
    let g = grasp((40.0, 0.0), UP, 0.0, JawSide::Left);
    let (q, outcomes) = q_of(&r, &g, c, 50);
    assert_eq!(q, 1.0, "{outcomes:?}");
    assert!(
        outcomes
            .iter()
            .all(|&o| o == Outcome::Success(ClosureMode::Friction))
    );
}

/// A roof whose peak is the only place jaw 2 can close with mu = 0.3: its 45 degree flanks are
/// far outside a 16.7 degree cone.
fn roof(sigma: f64) -> Part {
    part(
        &[
            (0.0, 0.0),
            (60.0, 0.0),
            (60.0, 10.0),
            (30.0, 40.0),
            (0.0, 10.0),
        ],
        None,
        sigma,
    )
}

#[test]
fn vertex_closure_alone() {
    let r = roof(0.0005);
    let c = config(&r, 0.3, None, ClosureOptions::default());
    let g = grasp((40.0, 0.0), UP, 0.0, JawSide::Left);
    let (q, outcomes) = q_of(&r, &g, c, 50);
    assert_eq!(q, 1.0, "{outcomes:?}");
    assert!(
        outcomes
            .iter()
            .all(|&o| o == Outcome::Success(ClosureMode::Vertex))
    );
    // With the COM at x = 45 and the window [38, 58] off the peak, jaw 2 lands on a flank:
    // the push is fine, closure is not.
    let shifted = part(
        &[
            (0.0, 0.0),
            (60.0, 0.0),
            (60.0, 10.0),
            (30.0, 40.0),
            (0.0, 10.0),
        ],
        Some((45.0, 10.0)),
        0.0,
    );
    let off_peak = grasp((58.0, 0.0), UP, 0.0, JawSide::Left);
    assert_eq!(
        outcome_of(
            &shifted,
            &off_peak,
            config(&shifted, 0.3, Some(20.0), ClosureOptions::default())
        ),
        Outcome::Failure(FailureReason::NoClosure)
    );
}

/// Jaw 2's right corner lands on the steep edge (60, 30)-(50, 20), slides down it to (50, 20),
/// and closes with friction on the gentle edge beyond. The COM (49, 10) sits so that jaw 1's
/// push from (51.5, 0) at phi = -5 deg is a zero-slip push (xi = -2.5 in [-r mu, -r tan 5 deg)),
/// so the aligned position is a single point, and still covers the COM after jaw 1 slides
/// 1.5 mm with the part.
fn slide_part(sigma: f64) -> Part {
    part(
        &[
            (0.0, 0.0),
            (60.0, 0.0),
            (60.0, 30.0),
            (50.0, 20.0),
            (0.0, 15.0),
        ],
        Some((49.0, 10.0)),
        sigma,
    )
}

#[test]
fn slip_closure_alone() {
    let p = slide_part(0.0005);
    let g = grasp((51.5, 0.0), UP, -5.0, JawSide::Left);
    let slip_on = ClosureOptions {
        slip: true,
        ..ClosureOptions::default()
    };
    let (q, outcomes) = q_of(&p, &g, config(&p, 0.3, Some(20.0), slip_on), 50);
    assert_eq!(q, 1.0, "{outcomes:?}");
    assert!(
        outcomes
            .iter()
            .all(|&o| o == Outcome::Success(ClosureMode::Slip))
    );
    // Off by default: the same grasp has no closure.
    let (q, outcomes) = q_of(
        &p,
        &g,
        config(&p, 0.3, Some(20.0), ClosureOptions::default()),
        50,
    );
    assert_eq!(q, 0.0);
    assert!(
        outcomes
            .iter()
            .all(|&o| o == Outcome::Failure(FailureReason::NoClosure))
    );
}

#[test]
fn strict_vertex_closure_needs_the_vertex_over_a_contact() {
    // The peak at x = 30 with the jaw window [24.8, 40] but the bottom edge only under part of
    // it is not needed here: strict closure still holds (30 lies over jaw 1's contact).
    let r = roof(0.0);
    let strict = ClosureOptions {
        strict_vertex: true,
        ..ClosureOptions::default()
    };
    let g = grasp((40.0, 0.0), UP, 0.0, JawSide::Left);
    assert_eq!(
        outcome_of(&r, &g, config(&r, 0.3, None, strict)),
        Outcome::Success(ClosureMode::Vertex)
    );
}
