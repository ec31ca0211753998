//! From drawn pieces to closed loops: pieces joined end to end within the join gap, zero-length
//! and duplicate pieces dropped, and every loop flattened to a polygon that remembers which
//! entity drew each edge.

use std::collections::{HashMap, HashSet};

use grasp_core::geometry::Point;

use crate::curve::{Budget, Curve};
use crate::error::{At, ImportError};
use crate::{Piece, Source};

/// A curve with the index of the entity (in the drawing's source list) that drew it.
pub(crate) type Drawn = (Curve, usize);

/// A closed chain of curves, each running from the previous one's end.
#[derive(Debug, Clone)]
pub(crate) struct Loop {
    pub curves: Vec<Drawn>,
}

/// A chain of curves that does not close.
#[derive(Debug, Clone)]
pub(crate) struct OpenChain {
    pub curves: Vec<Drawn>,
}

/// What joining found, and what it dropped.
#[derive(Debug, Default)]
pub(crate) struct Joined {
    pub loops: Vec<Loop>,
    pub open: Vec<OpenChain>,
    pub zero_length: usize,
    pub duplicates: usize,
    /// Points where more than two ends meet ([`ImportError::Junction`]): a chain stops there.
    pub junctions: Vec<ImportError>,
}

/// A grid of free piece ends, for the neighbours of a point in constant time.
struct Ends {
    cell: f64,
    grid: HashMap<(i64, i64), Vec<(usize, bool)>>,
}

impl Ends {
    fn key(&self, p: Point) -> (i64, i64) {
        (
            (p.x / self.cell).floor() as i64,
            (p.y / self.cell).floor() as i64,
        )
    }

    fn insert(&mut self, p: Point, end: (usize, bool)) {
        let key = self.key(p);
        self.grid.entry(key).or_default().push(end);
    }

    /// The free ends within `gap` of `p`: (piece, whether it is the piece's end).
    fn near(&self, p: Point, gap: f64, chains: &[Vec<Drawn>], used: &[bool]) -> Vec<(usize, bool)> {
        let (kx, ky) = self.key(p);
        let mut found = Vec::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &(piece, is_end) in self.grid.get(&(kx + dx, ky + dy)).into_iter().flatten() {
                    if used[piece] {
                        continue;
                    }
                    if (end_point(&chains[piece], is_end) - p).norm() <= gap {
                        found.push((piece, is_end));
                    }
                }
            }
        }
        found
    }
}

fn end_point(chain: &[Drawn], at_end: bool) -> Point {
    if at_end {
        chain[chain.len() - 1].0.end()
    } else {
        chain[0].0.start()
    }
}

fn reversed(chain: Vec<Drawn>) -> Vec<Drawn> {
    chain
        .into_iter()
        .rev()
        .map(|(c, s)| (c.reversed(), s))
        .collect()
}

/// A key that two copies of one drawn curve share, whichever way each runs: its two ends and
/// its middle, rounded to the join gap.
fn duplicate_key(curve: &Curve, gap: f64) -> [i64; 6] {
    let round = |p: Point| [(p.x / gap).round() as i64, (p.y / gap).round() as i64];
    let (mut a, mut b) = (round(curve.start()), round(curve.end()));
    if b < a {
        std::mem::swap(&mut a, &mut b);
    }
    let m = round(curve.middle());
    [a[0], a[1], b[0], b[1], m[0], m[1]]
}

/// Join the pieces into loops and open chains. Ends closer than `gap` meet; where more than two
/// ends meet, which way the outline goes is ambiguous: the chain stops there, open, and the
/// junction is recorded.
pub(crate) fn join(pieces: Vec<Piece>, gap: f64, sources: &[Source]) -> Joined {
    let mut joined = Joined::default();
    let mut seen: HashSet<[i64; 6]> = HashSet::new();
    let mut chains: Vec<Vec<Drawn>> = Vec::new();
    for piece in pieces {
        let before = piece.curves.len();
        let curves: Vec<Drawn> = piece
            .curves
            .into_iter()
            .filter(|c| !c.is_degenerate(gap))
            .map(|c| (c, piece.source))
            .collect();
        joined.zero_length += before - curves.len();
        if curves.is_empty() {
            continue;
        }
        // A lone curve drawn twice (a line on top of a line) is drawn once.
        if curves.len() == 1 && !seen.insert(duplicate_key(&curves[0].0, gap)) {
            joined.duplicates += 1;
            continue;
        }
        let first = curves[0].0.start();
        let last = curves[curves.len() - 1].0.end();
        if piece.closed && (first - last).norm() <= gap {
            joined.loops.push(Loop { curves });
        } else {
            chains.push(curves);
        }
    }
    let mut ends = Ends {
        cell: gap.max(f64::MIN_POSITIVE),
        grid: HashMap::new(),
    };
    for (i, chain) in chains.iter().enumerate() {
        ends.insert(end_point(chain, false), (i, false));
        ends.insert(end_point(chain, true), (i, true));
    }
    let mut used = vec![false; chains.len()];
    for i in 0..chains.len() {
        if used[i] {
            continue;
        }
        used[i] = true;
        let mut chain = chains[i].clone();
        let mut start = end_point(&chain, false);
        // Extend forward from the end; when that stops short, turn round once and extend
        // from the other end, so an open chain is found whole whichever piece it began from.
        let mut turned = false;
        loop {
            let end = end_point(&chain, true);
            let next = ends.near(end, gap, &chains, &used);
            let closes = (end - start).norm() <= gap;
            if next.len() + usize::from(closes) > 1 {
                let mut entities: Vec<String> = next
                    .iter()
                    .map(|&(p, _)| sources[chains[p][0].1].to_string())
                    .collect();
                entities.push(sources[chain[chain.len() - 1].1].to_string());
                if closes {
                    entities.push(sources[chain[0].1].to_string());
                }
                entities.dedup();
                joined.junctions.push(ImportError::Junction {
                    at: At([end.x, end.y]),
                    entities,
                });
            }
            let dead_end = next.len() + usize::from(closes) != 1;
            if closes && !dead_end {
                joined.loops.push(Loop { curves: chain });
                break;
            }
            let Some(&(piece, is_end)) = next.first().filter(|_| !dead_end) else {
                if turned {
                    joined.open.push(OpenChain { curves: chain });
                    break;
                }
                turned = true;
                chain = reversed(chain);
                start = end_point(&chain, false);
                continue;
            };
            used[piece] = true;
            let more = chains[piece].clone();
            chain.extend(if is_end { reversed(more) } else { more });
        }
    }
    joined
}

impl OpenChain {
    pub fn start(&self) -> Point {
        self.curves[0].0.start()
    }
    pub fn end(&self) -> Point {
        self.curves[self.curves.len() - 1].0.end()
    }
}

/// A loop or chain flattened: its vertices, and for each the source of the edge it starts.
#[derive(Debug, Clone)]
pub(crate) struct Polygon {
    pub points: Vec<Point>,
    pub sources: Vec<usize>,
}

/// Flatten curves end to end, dropping points within `gap` of the one before (the last curve's
/// end is the first curve's start, within the gap, and is not repeated).
pub(crate) fn flatten(
    curves: &[Drawn],
    tolerance: f64,
    gap: f64,
    budget: &mut Budget,
) -> Result<Polygon, ImportError> {
    let mut polygon = Polygon {
        points: Vec::new(),
        sources: Vec::new(),
    };
    let mut points = Vec::new();
    for (curve, source) in curves {
        points.clear();
        curve
            .flatten_into(tolerance, &mut points, budget)
            .map_err(|_| ImportError::TooMuch {
                what: format!("flattening the drawing at an arc tolerance of {tolerance:e} gives too many points (give a larger --arc-tolerance)"),
                max: crate::curve::MAX_FLATTENED_POINTS,
            })?;
        for &p in &points {
            let repeats = polygon
                .points
                .last()
                .is_some_and(|&q| (p - q).norm() <= gap);
            if !repeats {
                polygon.points.push(p);
                polygon.sources.push(*source);
            }
        }
    }
    while polygon.points.len() > 1
        && (polygon.points[polygon.points.len() - 1] - polygon.points[0]).norm() <= gap
    {
        polygon.points.pop();
        polygon.sources.pop();
    }
    Ok(polygon)
}

impl Polygon {
    /// The shoelace area, positive counter-clockwise.
    pub fn signed_area(&self) -> f64 {
        grasp_core::geometry::signed_area(&self.points)
    }

    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in &self.points {
            lo = [lo[0].min(p.x), lo[1].min(p.y)];
            hi = [hi[0].max(p.x), hi[1].max(p.y)];
        }
        (lo, hi)
    }

    /// The polygon as a `geo` shape, for point-in-polygon tests.
    pub fn shape(&self) -> geo::Polygon<f64> {
        let ring: geo::LineString<f64> = self
            .points
            .iter()
            .map(|q| geo::Coord { x: q.x, y: q.y })
            .collect();
        geo::Polygon::new(ring, vec![])
    }
}

/// Whether `p` lies strictly inside `shape`.
pub(crate) fn contains(shape: &geo::Polygon<f64>, p: Point) -> bool {
    use geo::Contains;
    shape.contains(&geo::Point::new(p.x, p.y))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn source(kind: &str) -> Source {
        Source {
            kind: kind.to_owned(),
            ..Source::default()
        }
    }

    fn line(a: (f64, f64), b: (f64, f64), source: usize) -> Piece {
        Piece {
            source,
            curves: vec![Curve::Line {
                from: Point::new(a.0, a.1),
                to: Point::new(b.0, b.1),
            }],
            closed: false,
        }
    }

    #[test]
    fn lines_in_any_order_and_direction_join_into_one_loop() {
        let sources: Vec<Source> = (0..4).map(|_| source("LINE")).collect();
        let pieces = vec![
            line((10.0, 0.0), (10.0, 5.0), 0),
            line((0.0, 0.0), (10.0, 0.0), 1),
            line((0.0, 5.0), (0.0, 0.0), 2),
            line((0.0, 5.0), (10.0, 5.0), 3),
        ];
        let joined = join(pieces, 1e-9, &sources);
        assert_eq!(joined.loops.len(), 1);
        assert!(joined.open.is_empty());
        let polygon =
            flatten(&joined.loops[0].curves, 0.1, 1e-9, &mut Budget::new(100)).expect("flat");
        assert_eq!(polygon.points.len(), 4);
        assert!((polygon.signed_area().abs() - 50.0).abs() < 1e-12);
    }

    #[test]
    fn ends_within_the_gap_meet_and_beyond_it_do_not() {
        let sources: Vec<Source> = (0..3).map(|_| source("LINE")).collect();
        let pieces = || {
            vec![
                line((0.0, 0.0), (10.0, 0.0), 0),
                line((10.0, 0.0005), (5.0, 8.0), 1),
                line((5.0, 8.0), (0.0, 0.0), 2),
            ]
        };
        assert_eq!(join(pieces(), 1e-3, &sources).loops.len(), 1);
        let apart = join(pieces(), 1e-4, &sources);
        assert!(apart.loops.is_empty());
        // One chain, found whole from its middle piece: it runs between the two ends apart.
        assert_eq!(apart.open.len(), 1);
        assert_eq!(apart.open[0].curves.len(), 3);
        let ends = [apart.open[0].start(), apart.open[0].end()];
        assert!(ends.contains(&Point::new(10.0, 0.0)) && ends.contains(&Point::new(10.0, 0.0005)));
    }

    #[test]
    fn zero_length_and_duplicate_pieces_are_dropped_and_counted() {
        let sources: Vec<Source> = (0..5).map(|_| source("LINE")).collect();
        let pieces = vec![
            line((0.0, 0.0), (10.0, 0.0), 0),
            line((10.0, 0.0), (0.0, 0.0), 1), // the same line drawn backwards
            line((10.0, 0.0), (10.0, 0.0), 2),
            line((10.0, 0.0), (5.0, 8.0), 3),
            line((5.0, 8.0), (0.0, 0.0), 4),
        ];
        let joined = join(pieces, 1e-9, &sources);
        assert_eq!(
            (joined.loops.len(), joined.zero_length, joined.duplicates),
            (1, 1, 1)
        );
    }

    #[test]
    fn three_ends_at_one_point_stop_the_chain_and_are_recorded_naming_the_entities() {
        let sources = vec![
            source("LINE a"),
            source("LINE b"),
            source("LINE c"),
            source("LINE d"),
        ];
        let pieces = vec![
            line((0.0, 0.0), (10.0, 0.0), 0),
            line((10.0, 0.0), (5.0, 8.0), 1),
            line((10.0, 0.0), (20.0, 0.0), 2),
            line((5.0, 8.0), (0.0, 0.0), 3),
        ];
        let joined = join(pieces, 1e-9, &sources);
        assert!(joined.loops.is_empty());
        match &joined.junctions[..] {
            [ImportError::Junction { entities, .. }, ..] => {
                assert!(entities.iter().any(|e| e == "LINE c"), "{entities:?}")
            }
            other => panic!("expected a junction, got {other:?}"),
        }
    }
}
