//! Why a drawing gives no part. Every variant is the drawing's or the settings' fault (a
//! command line reports it with exit status 2) and names the entity, layer or id concerned.

use std::fmt;

/// A point in a message, in part units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct At(pub [f64; 2]);

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({:.6}, {:.6})", self.0[0], self.0[1])
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImportError {
    #[error("cannot read {path}: {reason}")]
    Unreadable { path: String, reason: String },
    #[error("{path} is {bytes} bytes, more than the limit of {max} bytes for a drawing")]
    TooLarge { path: String, bytes: u64, max: u64 },
    #[error("{path} is not a drawing grasp reads: the file name must end in .dxf or .svg")]
    UnknownFormat { path: String },
    #[error("{path} is not a readable DXF file: {reason}")]
    NotDxf { path: String, reason: String },
    #[error("{path} is not a readable SVG file: {reason}")]
    NotSvg { path: String, reason: String },
    #[error("invalid import setting: {0}")]
    InvalidSetting(String),
    #[error(
        "{entity} would change the outline but cannot be read ({why}): explode it into lines, arcs and polylines in the CAD program, or leave its layer out with --layer"
    )]
    Unsupported { entity: String, why: String },
    #[error("{entity} is not a valid curve: {problem}")]
    BadEntity { entity: String, problem: String },
    #[error("{insert} inserts block {block:?}, which the drawing does not define")]
    MissingBlock { insert: String, block: String },
    #[error("block {block:?} inserts itself (directly or through other blocks)")]
    BlockCycle { block: String },
    #[error("{what}: more than the limit of {max}; the drawing is too large to import")]
    TooMuch { what: String, max: usize },
    #[error("no closed outline in the drawing{}{found}", layer_note(.layer))]
    NoOutline {
        layer: Option<String>,
        found: String,
    },
    #[error(
        "the outline is open: the chain of {count} entities from {first} ends at {at} on {last}{}; join it in the CAD program or widen --join-gap (now {gap:e})",
        nearest_note(.nearest)
    )]
    OpenChain {
        count: usize,
        first: String,
        last: String,
        at: At,
        nearest: Option<(f64, String)>,
        gap: f64,
    },
    #[error(
        "{} ends meet at {at} ({}): the outline is ambiguous there; remove the extra entities or choose a layer with --layer",
        .entities.len(), .entities.join(", ")
    )]
    Junction { at: At, entities: Vec<String> },
    #[error(
        "the drawing holds {} separate outlines; choose one with --outline ID (a handle, block name or SVG id) or --layer NAME:\n{}",
        .candidates.len(), list(.candidates)
    )]
    SeveralOutlines { candidates: Vec<String> },
    #[error("no closed outline is drawn by {id:?}; the closed outlines are:\n{}", list(.candidates))]
    OutlineNotFound { id: String, candidates: Vec<String> },
    #[error("the outline ({outline}) {problem}")]
    InvalidOutline { outline: String, problem: String },
    #[error(
        "the outline ({outline}) flattens to {count} vertices at an arc tolerance of {tolerance:e}, more than the limit of {max}: give a larger --arc-tolerance"
    )]
    TooManyVertices {
        outline: String,
        count: usize,
        tolerance: f64,
        max: usize,
    },
}

fn layer_note(layer: &Option<String>) -> String {
    match layer {
        Some(layer) => format!(" on layer {layer:?}"),
        None => String::new(),
    }
}

fn nearest_note(nearest: &Option<(f64, String)>) -> String {
    match nearest {
        Some((distance, entity)) => {
            format!(", {distance:e} from the nearest free end (on {entity})")
        }
        None => String::new(),
    }
}

fn list(candidates: &[String]) -> String {
    candidates
        .iter()
        .map(|c| format!("  - {c}"))
        .collect::<Vec<_>>()
        .join("\n")
}
