//! Property tests of the foundation: f_C under rigid motion and mirroring, perturbation
//! streams, and filtering.

use grasp_core::candidates::{CandidateConfig, Grasp, generate_candidates};
use grasp_core::contact::{
    Contact, ContactBounds, ContactKind, Jaw, first_contact, first_contact_near,
};
use grasp_core::geometry::{
    NearbyEdges, Point, Vector, closest_on_segment, has_self_intersection, largest_displacement,
    rotate,
};
use grasp_core::part::{Part, PartSpec};
use grasp_core::sampling::{PerturbationSampler, PerturbedPart, SamplerConfig};
use grasp_core::simplify::filter_outline;
use grasp_core::tolerance::{Sigma, ToleranceSpec};
use proptest::prelude::*;

mod common;

/// A random star-shaped polygon (always simple), counter-clockwise, with `n` vertices.
fn star_polygon(n: usize) -> impl Strategy<Value = Vec<Point>> {
    common::star_polygon(n, 5.0..50.0, 0.1..0.9)
}

fn part_from(vertices: &[Point], vertex_sigma: f64) -> Part {
    Part::from_spec(PartSpec {
        name: "prop".into(),
        units: "mm".into(),
        description: None,
        vertices: vertices.iter().map(|v| [v.x, v.y]).collect(),
        com: None,
        tolerance: Some(ToleranceSpec {
            vertex_sigma: Sigma::FractionOfRMax(vertex_sigma),
            com_sigma: Sigma::FractionOfRMax(0.07),
        }),
        gripper: None,
        drawing: None,
    })
    .expect("star polygons are valid parts")
}

/// A perturbed part and one of its candidate grasps.
fn perturbed_case() -> impl Strategy<Value = (PerturbedPart, Grasp, f64)> {
    (4usize..24, any::<u64>(), any::<u64>(), 0.1f64..0.6).prop_flat_map(
        |(n, seed, index, width_fraction)| {
            star_polygon(n).prop_flat_map(move |outline| {
                let part = part_from(&outline, 0.02);
                let grasps = generate_candidates(&part, &CandidateConfig::default())
                    .expect("defaults are valid")
                    .grasps;
                let sampler = PerturbationSampler::new(&part, seed, SamplerConfig::default());
                let (perturbed, _) = sampler.draw(index);
                let width = width_fraction * part.d_max();
                (0..grasps.len()).prop_map(move |g| (perturbed.clone(), grasps[g], width))
            })
        },
    )
}

fn close(a: f64, b: f64, scale: f64) -> bool {
    (a - b).abs() <= 1e-7 * scale
}

fn assert_same_contact(a: &Contact, b: &Contact, kind_b: ContactKind, scale: f64) {
    assert_eq!(a.kind, kind_b);
    assert!(
        close(a.travel, b.travel, scale),
        "{} vs {}",
        a.travel,
        b.travel
    );
    assert!(close(a.span.0, b.span.0, scale) && close(a.span.1, b.span.1, scale));
    match (a.theta(), b.theta()) {
        (Some(x), Some(y)) => assert!((x - y).abs() < 1e-9),
        (None, None) => {}
        other => panic!("theta differs: {other:?}"),
    }
}

/// A nominal outline, an outline near it (every vertex moved by up to `scale`, often by
/// nothing, sometimes far), one of the nominal's candidate grasps, a jaw width and a length
/// tolerance (at times large, so that many features touch at once).
#[allow(clippy::type_complexity)]
fn near_nominal_case() -> impl Strategy<Value = (Vec<Point>, Vec<Point>, Grasp, f64, f64)> {
    (
        3usize..30,
        prop_oneof![Just(0.0), 0.0f64..0.5, 0.0f64..5.0, 0.0f64..60.0],
        prop_oneof![Just(5e-8), 0.0f64..0.5, 0.5f64..8.0],
        0.05f64..1.2,
    )
        .prop_flat_map(|(n, scale, tol, width_fraction)| {
            (
                star_polygon(n),
                prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0), n),
            )
                .prop_flat_map(move |(nominal, offsets)| {
                    let part = part_from(&nominal, 0.02);
                    let grasps = generate_candidates(&part, &CandidateConfig::default())
                        .expect("defaults are valid")
                        .grasps;
                    let near: Vec<Point> = nominal
                        .iter()
                        .zip(&offsets)
                        .map(|(v, o)| v + Vector::new(o.0, o.1) * scale)
                        .collect();
                    let width = width_fraction * part.d_max();
                    let nominal = nominal.clone();
                    (0..grasps.len())
                        .prop_map(move |g| (nominal.clone(), near.clone(), grasps[g], width, tol))
                })
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, .. ProptestConfig::default() })]

    /// The simple-polygon test from the nominal outline's nearby pairs is the full test, on
    /// copies displaced by nothing, a little, or enough to cross themselves everywhere.
    #[test]
    fn nearby_pairs_answer_as_every_pair(
        (nominal, near, _grasp, _width, _tol) in near_nominal_case(),
    ) {
        if let Some(nearby) = NearbyEdges::new(&nominal) {
            prop_assert_eq!(nearby.crosses_itself(&near), has_self_intersection(&near));
            prop_assert!(!nearby.crosses_itself(&nominal));
        } else {
            prop_assert!(nominal.len() < 4);
        }
    }

    /// The bounded f_C is f_C, to the last bit, whatever the displacement it is told is at
    /// least the true one (and falls back to it when told nothing useful).
    #[test]
    fn contact_from_nominal_bounds_is_the_full_contact(
        (nominal, near, grasp, width, tol) in near_nominal_case(),
        extra in prop_oneof![Just(0.0), 0.0f64..10.0],
    ) {
        let jaw = Jaw::new(&grasp, width);
        let bounds = ContactBounds::new(&nominal, &jaw);
        let displacement = largest_displacement(&near, &nominal);
        let full = first_contact(&near, &jaw, tol);
        prop_assert_eq!(first_contact_near(&near, &jaw, tol, &bounds, displacement + extra), full);
        prop_assert_eq!(first_contact_near(&near, &jaw, tol, &bounds, f64::INFINITY), full);
        prop_assert_eq!(first_contact_near(&nominal, &jaw, tol, &bounds, 0.0), first_contact(&nominal, &jaw, tol));
    }

    #[test]
    fn contact_is_invariant_under_rigid_motion(
        (part, grasp, width) in perturbed_case(),
        angle in -3.2f64..3.2,
        shift in (-1e3f64..1e3, -1e3f64..1e3),
    ) {
        let tol = 1e-9 * 50.0;
        let before = first_contact(&part.vertices, &Jaw::new(&grasp, width), tol);
        let shift = Vector::new(shift.0, shift.1);
        let motion = |p: Point| Point::from(rotate(p.coords, angle) + shift);
        let moved: Vec<Point> = part.vertices.iter().map(|&v| motion(v)).collect();
        let moved_grasp = Grasp {
            contact: motion(grasp.contact),
            approach: rotate(grasp.approach, angle),
            ..grasp
        };
        let after = first_contact(&moved, &Jaw::new(&moved_grasp, width), tol);
        match (before, after) {
            (None, None) => {}
            (Some(b), Some(a)) => {
                assert_same_contact(&a, &b, b.kind, 1e3);
                prop_assert!((a.point - motion(b.point)).norm() < 1e-6);
            }
            other => prop_assert!(false, "contact appeared or vanished: {other:?}"),
        }
    }

    #[test]
    fn contact_mirrors_with_the_part(
        (part, grasp, width) in perturbed_case(),
    ) {
        let tol = 1e-9 * 50.0;
        let n = part.vertices.len();
        let before = first_contact(&part.vertices, &Jaw::new(&grasp, width), tol);
        // Mirror x -> -x, then reverse to keep counter-clockwise order: vertex i becomes
        // n-1-i and edge i becomes n-2-i (mod n).
        let mirror = |p: Point| Point::new(-p.x, p.y);
        let mirrored: Vec<Point> = part.vertices.iter().rev().map(|&v| mirror(v)).collect();
        let mirrored_grasp = Grasp {
            contact: mirror(grasp.contact),
            approach: Vector::new(-grasp.approach.x, grasp.approach.y),
            jaw_side: grasp.jaw_side.mirrored(),
            ..grasp
        };
        let after = first_contact(&mirrored, &Jaw::new(&mirrored_grasp, width), tol);
        let edge = |e: usize| (2 * n - 2 - e) % n;
        let vertex = |v: usize| n - 1 - v;
        match (before, after) {
            (None, None) => {}
            (Some(b), Some(a)) => {
                let expected = match b.kind {
                    ContactKind::CornerOnEdge { edge: e, corner } => ContactKind::CornerOnEdge { edge: edge(e), corner },
                    ContactKind::FaceOnVertex { vertex: v } => ContactKind::FaceOnVertex { vertex: vertex(v) },
                    ContactKind::Line { edge: e } => ContactKind::Line { edge: edge(e) },
                    ContactKind::MultiPoint => ContactKind::MultiPoint,
                    ContactKind::CornerOnVertex { vertex: v, corner } => ContactKind::CornerOnVertex { vertex: vertex(v), corner },
                };
                assert_same_contact(&a, &b, expected, 50.0);
            }
            other => prop_assert!(false, "contact appeared or vanished: {other:?}"),
        }
    }

    #[test]
    fn perturbation_k_is_the_same_alone_or_among_others(
        n in 3usize..30,
        seed in any::<u64>(),
        indices in prop::collection::vec(0u64..1_000_000, 1..20),
        pick in any::<prop::sample::Index>(),
    ) {
        let outline: Vec<Point> = (0..n)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / n as f64;
                Point::new(30.0 * a.cos(), 20.0 * a.sin())
            })
            .collect();
        let part = part_from(&outline, 0.03);
        let k = indices[pick.index(indices.len())];
        let alone = PerturbationSampler::new(&part, seed, SamplerConfig::default()).draw(k);
        // The same index drawn after others, with a reused buffer, by another sampler instance.
        let sampler = PerturbationSampler::new(&part, seed, SamplerConfig::default());
        let mut buffer = PerturbedPart::default();
        let mut seen = None;
        for &i in indices.iter().rev() {
            let draw = sampler.draw_into(i, &mut buffer);
            if i == k {
                seen = Some((buffer.clone(), draw));
            }
        }
        prop_assert_eq!(seen, Some(alone));
    }

    #[test]
    fn filtering_never_adds_edges_and_stays_within_distance(
        outline in (4usize..60).prop_flat_map(star_polygon),
        distance in 0.0f64..8.0,
    ) {
        let kept = filter_outline(&outline, distance);
        prop_assert!(kept.len() <= outline.len());
        prop_assert!(kept.len() >= 3);
        prop_assert!(kept.windows(2).all(|w| w[0] < w[1]));
        let filtered: Vec<Point> = kept.iter().map(|&i| outline[i]).collect();
        let m = filtered.len();
        for v in &outline {
            let dist = (0..m)
                .map(|i| closest_on_segment(*v, filtered[i], filtered[(i + 1) % m]).0)
                .fold(f64::INFINITY, f64::min);
            prop_assert!(dist <= distance + 1e-9, "{} > {}", dist, distance);
        }
    }
}

#[test]
fn perturbations_do_not_depend_on_threads() {
    let outline: Vec<Point> = (0..20)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 20.0;
            Point::new(30.0 * a.cos(), 20.0 * a.sin())
        })
        .collect();
    let part = part_from(&outline, 0.02);
    let sampler = PerturbationSampler::new(&part, 42, SamplerConfig::default());
    let sequential: Vec<_> = (0..64).map(|k| sampler.draw(k)).collect();
    let mut parallel = vec![None; 64];
    std::thread::scope(|scope| {
        for (chunk_index, chunk) in parallel.chunks_mut(16).enumerate() {
            let sampler = &sampler;
            scope.spawn(move || {
                for (offset, slot) in chunk.iter_mut().enumerate().rev() {
                    *slot = Some(sampler.draw((chunk_index * 16 + offset) as u64));
                }
            });
        }
    });
    let parallel: Vec<_> = parallel.into_iter().map(|d| d.expect("drawn")).collect();
    assert_eq!(sequential, parallel);
}
