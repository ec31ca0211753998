//! `grasp import`: a drawing (DXF, SVG) into a part file, with what the import read and left
//! out on standard error.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use grasp_core::part::Part;

use crate::args::DrawingArgs;
use crate::{CliError, import_drawing};
use grasp_coordinator::files::{check_output_file, write_atomically};

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The drawing: a .dxf or .svg file (docs/drawings.md).
    pub drawing: PathBuf,

    #[command(flatten)]
    pub settings: DrawingArgs,

    /// Write the part file here (default: standard output).
    #[arg(short = 'o', long = "output", value_name = "PART.json")]
    pub output: Option<PathBuf>,
}

pub fn run(args: ImportArgs) -> Result<(), CliError> {
    if grasp_cad::Format::of_path(&args.drawing).is_none() {
        return Err(grasp_coordinator::files::BadInput(anyhow::anyhow!(
            "{} is not a drawing grasp reads: the file name must end in .dxf or .svg",
            args.drawing.display()
        ))
        .into());
    }
    if let Some(output) = &args.output {
        check_output_file(output)?;
    }
    let imported = import_drawing(&args.drawing, &args.settings)?;
    let mut text =
        serde_json::to_string_pretty(&imported.spec).context("cannot format the part file")?;
    text.push('\n');
    match &args.output {
        Some(output) => write_atomically(output, text.as_bytes())?,
        None => print!("{text}"),
    }
    eprintln!("{}", summary(imported.part()));
    Ok(())
}

/// One paragraph on what was imported.
pub fn summary(part: &Part) -> String {
    let Some(drawing) = part.drawing() else {
        return format!("{}: not from a drawing", part.name());
    };
    let units = part.units();
    let hole_area = drawing.hole_area();
    format!(
        "imported {file} ({format}): the outline is {outline}\n  {flat} vertices flattened at an arc tolerance of {tol:.6} {units}, {kept} after merging collinear runs\n  area {area:.6} {units}^2, {holes} holes ({hole_area:.6} {units}^2) left out\n  units {units} from {from}",
        file = drawing.file,
        format = drawing.format.to_uppercase(),
        outline = drawing.outline,
        flat = drawing.flattened_vertices,
        tol = drawing.arc_tolerance,
        kept = part.vertices().len(),
        area = part.area(),
        holes = drawing.holes.len(),
        from = drawing.units_from,
    )
}
