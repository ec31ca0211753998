//! `grasp inspect`: validate a part, print its key numbers, and draw it with its tolerance,
//! 100 perturbations and the candidate approach lines (the paper's Fig. 1).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use grasp_core::LENGTH_TOLERANCE_FRACTION;
use grasp_core::candidates::{CandidateSet, generate_candidates};
use grasp_core::contact::{ContactKind, Jaw, first_contact};
use grasp_core::part::{DrawingOrigin, Part};
use grasp_core::sampling::{PerturbationSampler, PerturbedPart, SamplerConfig};
use serde::Serialize;

use crate::args::{ModelArgs, PartArg};
use crate::{CliError, load_part_with_tolerance};
use grasp_coordinator::files::{check_output_dir, ensure_dir, safe_folder_name, write_atomically};
use grasp_coordinator::render::part::part_figure;

/// Perturbations drawn for the picture and the contact statistics.
const PICTURE_PERTURBATIONS: u64 = 100;

#[derive(Debug, Args)]
pub struct InspectArgs {
    #[command(flatten)]
    pub part: PartArg,

    #[command(flatten)]
    pub model: ModelArgs,

    /// Output folder for part.svg (default: grasp-out/<part name>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Print the summary as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// First-contact kinds counted over (perturbation, grasp) pairs.
#[derive(Debug, Default, Clone, Copy, Serialize, PartialEq, Eq)]
pub struct ContactCounts {
    pub corner_on_edge: u64,
    pub face_on_vertex: u64,
    pub line: u64,
    pub multi_point: u64,
    pub corner_on_vertex: u64,
    pub none: u64,
}

impl ContactCounts {
    fn add(&mut self, kind: Option<ContactKind>) {
        let slot = match kind {
            Some(ContactKind::CornerOnEdge { .. }) => &mut self.corner_on_edge,
            Some(ContactKind::FaceOnVertex { .. }) => &mut self.face_on_vertex,
            Some(ContactKind::Line { .. }) => &mut self.line,
            Some(ContactKind::MultiPoint) => &mut self.multi_point,
            Some(ContactKind::CornerOnVertex { .. }) => &mut self.corner_on_vertex,
            None => &mut self.none,
        };
        *slot += 1;
    }

    fn total(&self) -> u64 {
        self.corner_on_edge
            + self.face_on_vertex
            + self.line
            + self.multi_point
            + self.corner_on_vertex
            + self.none
    }
}

/// Where the jaw of each candidate first touches the nominal part.
#[derive(Debug, Default, Clone, Copy, Serialize)]
pub struct NominalContacts {
    /// At the grasp's own contact point p.
    pub at_contact_point: usize,
    /// Elsewhere first: a feature in the band protrudes (the paper's Fig. 2, C and D).
    pub elsewhere: usize,
    /// Not at all.
    pub miss: usize,
}

#[derive(Debug, Serialize)]
pub struct PerturbationSummary {
    pub drawn: u64,
    pub valid: u64,
    pub redraws: u64,
}

/// Everything `grasp inspect` reports.
#[derive(Debug, Serialize)]
pub struct InspectSummary {
    pub name: String,
    pub units: String,
    /// The drawing the part was imported from: its outline, flattening and holes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drawing: Option<DrawingOrigin>,
    pub vertices: usize,
    pub input_vertices: usize,
    pub merged_collinear: usize,
    pub clockwise_input: bool,
    pub area: f64,
    pub centroid: [f64; 2],
    pub com: [f64; 2],
    pub com_given: bool,
    pub r_max: f64,
    pub d_max: f64,
    pub filter_distance: f64,
    pub filtered_edges: usize,
    pub rho: f64,
    pub contact_points: usize,
    pub angles_deg: Vec<f64>,
    pub candidates: usize,
    pub jaw_width: f64,
    pub mu: f64,
    /// The gripper's stroke, in part units.
    pub stroke: f64,
    pub vertex_sigma: f64,
    pub com_sigma: f64,
    pub seed: u64,
    pub perturbations: PerturbationSummary,
    pub first_contacts: ContactCounts,
    pub nominal_contacts: NominalContacts,
    pub svg: PathBuf,
}

pub fn run(args: InspectArgs) -> Result<(), CliError> {
    let part = load_part_with_tolerance(&args.part, &args.model)?;
    let model = args.model.config_for(&part)?;
    let (candidate_config, gripper) = (&model.candidates, model.gripper);
    let candidates = generate_candidates(&part, candidate_config)?;
    let jaw_width = gripper.jaw_width.resolve(part.d_max());
    let tolerance = LENGTH_TOLERANCE_FRACTION * part.r_max();
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("grasp-out").join(safe_folder_name(part.name())));
    check_output_dir(&out_dir)?;
    let sampler = PerturbationSampler::new(&part, args.model.seed, SamplerConfig::default());
    let (perturbations, first_contacts, redraws) =
        sample_first_contacts(&sampler, &candidates, jaw_width, tolerance);
    let nominal_contacts = nominal_contacts(&part, &candidates, jaw_width, tolerance);

    let svg_path = out_dir.join("part.svg");
    let svg = part_figure(&part, &candidates, &perturbations, jaw_width);
    ensure_dir(&out_dir)?;
    write_atomically(&svg_path, svg.as_bytes())?;

    let sigmas = part.tolerance().resolve(part.r_max());
    let summary = InspectSummary {
        name: part.name().to_owned(),
        units: part.units().to_owned(),
        drawing: part.drawing().cloned(),
        vertices: part.vertices().len(),
        input_vertices: part.input_vertex_count(),
        merged_collinear: part.merged_vertices(),
        clockwise_input: part.was_clockwise(),
        area: part.area(),
        centroid: [part.centroid().x, part.centroid().y],
        com: [part.com().x, part.com().y],
        com_given: part.com_given(),
        r_max: part.r_max(),
        d_max: part.d_max(),
        filter_distance: candidate_config.filter_distance,
        filtered_edges: candidates.filtered.len(),
        rho: candidate_config.density,
        contact_points: candidates.contact_points,
        angles_deg: candidate_config.angles_deg.clone(),
        candidates: candidates.grasps.len(),
        jaw_width,
        mu: gripper.mu,
        stroke: gripper.stroke.resolve(part.r_max()),
        vertex_sigma: sigmas.vertex,
        com_sigma: sigmas.com,
        seed: args.model.seed,
        perturbations: PerturbationSummary {
            drawn: PICTURE_PERTURBATIONS,
            valid: perturbations.len() as u64,
            redraws,
        },
        first_contacts,
        nominal_contacts,
        svg: svg_path,
    };
    if args.json {
        let text = serde_json::to_string_pretty(&summary).context("cannot format the summary")?;
        println!("{text}");
    } else {
        print_summary(&summary);
    }
    Ok(())
}

/// The picture's perturbations (valid ones), how the first jaw touches each for every
/// candidate, and the redraws it took.
fn sample_first_contacts(
    sampler: &PerturbationSampler,
    candidates: &CandidateSet,
    jaw_width: f64,
    tolerance: f64,
) -> (Vec<PerturbedPart>, ContactCounts, u64) {
    let mut perturbations = Vec::with_capacity(PICTURE_PERTURBATIONS as usize);
    let mut first_contacts = ContactCounts::default();
    let mut redraws = 0u64;
    for k in 0..PICTURE_PERTURBATIONS {
        let mut perturbed = PerturbedPart::default();
        let draw = sampler.draw_into(k, &mut perturbed);
        redraws += u64::from(draw.redraws());
        if draw.is_valid() {
            for grasp in &candidates.grasps {
                let contact =
                    first_contact(&perturbed.vertices, &Jaw::new(grasp, jaw_width), tolerance);
                first_contacts.add(contact.map(|c| c.kind));
            }
            perturbations.push(perturbed);
        }
    }
    (perturbations, first_contacts, redraws)
}

fn nominal_contacts(
    part: &Part,
    candidates: &CandidateSet,
    jaw_width: f64,
    tolerance: f64,
) -> NominalContacts {
    let mut counts = NominalContacts::default();
    for grasp in &candidates.grasps {
        match first_contact(part.vertices(), &Jaw::new(grasp, jaw_width), tolerance) {
            None => counts.miss += 1,
            Some(c) if c.travel.abs() <= tolerance && c.span.0 <= tolerance => {
                counts.at_contact_point += 1
            }
            Some(_) => counts.elsewhere += 1,
        }
    }
    counts
}

fn percent(part: u64, whole: u64) -> String {
    if whole == 0 {
        "-".to_owned()
    } else {
        format!("{:.1}%", 100.0 * part as f64 / whole as f64)
    }
}

fn print_summary(s: &InspectSummary) {
    let u = &s.units;
    println!("part            {} ({u})", s.name);
    println!(
        "vertices        {} (file: {}, {} collinear merged{})",
        s.vertices,
        s.input_vertices,
        s.merged_collinear,
        if s.clockwise_input {
            ", clockwise order reversed"
        } else {
            ""
        }
    );
    println!(
        "area            {:.4} {u}^2, centroid ({:.4}, {:.4})",
        s.area, s.centroid[0], s.centroid[1]
    );
    if let Some(d) = &s.drawing {
        println!(
            "drawing         {} ({}), units from {}",
            d.file, d.format, d.units_from
        );
        println!("outline         {}", d.outline);
        println!(
            "flattened       {} vertices at an arc tolerance of {:.6} {u}",
            d.flattened_vertices, d.arc_tolerance
        );
        println!(
            "holes           {} ({:.4} {u}^2), not modelled: they cannot change a push-grasp on the outline",
            d.holes.len(),
            d.hole_area()
        );
    }
    println!(
        "COM             ({:.4}, {:.4}){}",
        s.com[0],
        s.com[1],
        if s.com_given { "" } else { " (area centroid)" }
    );
    println!("R_max           {:.4} {u}", s.r_max);
    println!("D_max           {:.4} {u}", s.d_max);
    println!(
        "filtered S_C    {} edges (d_C = {} R_max)",
        s.filtered_edges, s.filter_distance
    );
    println!(
        "candidates      {} grasps = {} contact points x {} angles (rho = {}, angles {:?} deg)",
        s.candidates,
        s.contact_points,
        s.angles_deg.len(),
        s.rho,
        s.angles_deg
    );
    println!(
        "jaw             width {:.4} {u} ({:.3} D_max), mu = {}, stroke {:.4} {u} ({:.3} R_max)",
        s.jaw_width,
        s.jaw_width / s.d_max,
        s.mu,
        s.stroke,
        s.stroke / s.r_max
    );
    println!(
        "tolerance       sigma_v = {:.4} {u} ({:.4} R_max), sigma_c = {:.4} {u} ({:.4} R_max)",
        s.vertex_sigma,
        s.vertex_sigma / s.r_max,
        s.com_sigma,
        s.com_sigma / s.r_max
    );
    println!(
        "perturbations   {} drawn with seed {}: {} valid, {} redraws",
        s.perturbations.drawn, s.seed, s.perturbations.valid, s.perturbations.redraws
    );
    let c = &s.first_contacts;
    let t = c.total();
    println!(
        "first contacts  corner-on-edge {}, face-on-vertex {}, line {}, multi-point {}, corner-on-vertex {}, none {} (of {t} grasp x perturbation pairs)",
        percent(c.corner_on_edge, t),
        percent(c.face_on_vertex, t),
        percent(c.line, t),
        percent(c.multi_point, t),
        percent(c.corner_on_vertex, t),
        percent(c.none, t)
    );
    let n = &s.nominal_contacts;
    println!(
        "nominal part    {} grasps touch at their contact point, {} touch another feature first, {} miss",
        n.at_contact_point, n.elsewhere, n.miss
    );
    println!("wrote           {}", s.svg.display());
}
