//! Command-line flags shared by the commands, and their conversion into core configurations.

use std::path::PathBuf;

use clap::Args;
use grasp_core::candidates::{CandidateConfig, DEFAULT_ANGLE_COUNT, DEFAULT_MAX_ANGLE_DEG};
use grasp_core::gripper::{GripperSpec, InvalidGripper};
use grasp_core::model::Margins;
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanSettings};
use grasp_core::tolerance::{Sigma, ToleranceSpec};

use grasp_proto::serve::ClientTls;

use crate::CliError;
use anyhow::Context;
use grasp_coordinator::files::{BadInput, read_bounded_text};
use grasp_coordinator::scheduler::{
    ClusterConfig, ClusterSettings, DEFAULT_MAX_MESSAGE_BYTES, DEFAULT_RESOLVE_TIMEOUT_SECS,
    DEFAULT_SHARD_DEADLINE_SECS, DEFAULT_WORKER_SLOTS, read_ca,
};
use grasp_proto::limits::DEFAULT_SHARD_ATTEMPTS;
use grasp_sim::config::SimConfig;

/// The part argument: a part file, or a drawing imported on the way in.
#[derive(Debug, Args)]
pub struct PartArg {
    /// The part: a part file (JSON; docs/part-format.md) or a drawing (.dxf, .svg;
    /// docs/drawings.md).
    pub part: PathBuf,

    #[command(flatten)]
    pub drawing: DrawingArgs,
}

impl PartArg {
    /// A part file or drawing read with the default import settings.
    pub fn file(part: PathBuf) -> PartArg {
        PartArg {
            part,
            drawing: DrawingArgs::default(),
        }
    }
}

/// How a drawing becomes a part (docs/drawings.md): which outline, its units, how finely its
/// curves are flattened.
#[derive(Debug, Clone, Default, Args)]
#[command(next_help_heading = "Drawings (.dxf, .svg)")]
pub struct DrawingArgs {
    /// The outline, when the drawing holds several: a DXF entity handle, a DXF block name or
    /// an SVG element or group id.
    #[arg(long, value_name = "ID")]
    pub outline: Option<String>,

    /// Read only this DXF layer (or, in an SVG, the elements inside this group id).
    #[arg(long, value_name = "NAME")]
    pub layer: Option<String>,

    /// The drawing's length unit when it states none (DXF $INSUNITS, an SVG width in mm or
    /// in): mm, in or m. Default: mm, with a warning.
    #[arg(long, value_name = "UNITS")]
    pub units: Option<grasp_cad::Units>,

    /// Chord error of flattened arcs and curves, in part units (default: 0.002 R_max).
    #[arg(long, value_name = "LENGTH")]
    pub arc_tolerance: Option<f64>,

    /// Entity ends closer than this join, in part units (default: 1e-6 of the drawing's
    /// extent).
    #[arg(long, value_name = "LENGTH")]
    pub join_gap: Option<f64>,

    /// The vertex standard deviation, in part units, written into the imported part (the COM's
    /// stays at its default; --vertex-sigma and --com-sigma still override both); the
    /// drawing's own tolerance notes are not read.
    #[arg(long, value_name = "SIGMA")]
    pub tolerance: Option<f64>,
}

impl DrawingArgs {
    /// The import settings these flags give.
    pub fn settings(&self) -> grasp_cad::ImportSettings {
        grasp_cad::ImportSettings {
            outline: self.outline.clone(),
            layer: self.layer.clone(),
            units: self.units,
            arc_tolerance: self.arc_tolerance,
            join_gap: self.join_gap,
            tolerance: self.tolerance.map(|sigma| ToleranceSpec {
                vertex_sigma: Sigma::Absolute(sigma),
                ..ToleranceSpec::default()
            }),
        }
    }

    /// The flags given, by name: they apply to drawings only.
    pub fn given(&self) -> Vec<String> {
        let settings = self.settings();
        let flags = settings.given().into_iter();
        flags
            .map(|name| format!("--{}", name.replace('_', "-")))
            .collect()
    }
}

/// Model parameters: candidate generation, gripper, tolerance and seed.
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    /// Filtering distance d_C for the candidate contact points, as a fraction of R_max.
    #[arg(
        long = "dc",
        allow_negative_numbers = true,
        value_name = "FRACTION",
        default_value_t = CandidateConfig::default().filter_distance
    )]
    pub filter_distance: f64,

    /// Sample density rho: nominal contact points per mean-length edge of the filtered part.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "RHO",
        default_value_t = CandidateConfig::default().density
    )]
    pub rho: f64,

    /// Number of approach angles, evenly spaced over +-`--max-angle` degrees inclusive.
    #[arg(long, value_name = "COUNT", default_value_t = DEFAULT_ANGLE_COUNT)]
    pub angles: usize,

    /// Largest approach angle magnitude in degrees, for `--angles`.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "DEG",
        default_value_t = DEFAULT_MAX_ANGLE_DEG
    )]
    pub max_angle: f64,

    /// Explicit approach angles in degrees, comma-separated (instead of --angles).
    #[arg(
        long,
        value_name = "DEG,...",
        value_delimiter = ',',
        allow_hyphen_values = true,
        conflicts_with_all = ["angles", "max_angle"]
    )]
    pub angle_list: Option<Vec<f64>>,

    #[command(flatten)]
    pub gripper: GripperArgs,

    /// Vertex standard deviation as a fraction of R_max (default: the part file's, else 0.02).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        conflicts_with = "vertex_sigma_abs"
    )]
    pub vertex_sigma: Option<f64>,

    /// Vertex standard deviation in part units.
    #[arg(long, allow_negative_numbers = true, value_name = "LENGTH")]
    pub vertex_sigma_abs: Option<f64>,

    /// COM standard deviation as a fraction of R_max (default: the part file's, else 0.07).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        conflicts_with = "com_sigma_abs"
    )]
    pub com_sigma: Option<f64>,

    /// COM standard deviation in part units.
    #[arg(long, allow_negative_numbers = true, value_name = "LENGTH")]
    pub com_sigma_abs: Option<f64>,

    /// Job seed: perturbation k is drawn from the stream keyed by (seed, k).
    #[arg(long, default_value_t = PlanConfig::default().seed)]
    pub seed: u64,
}

impl ModelArgs {
    /// The plan settings these flags give for `part` (`PlanSettings::resolve` applies the
    /// rules: one angle grid, one jaw width): the gripper flags, then the `--gripper` file's
    /// fields, then the part file's gripper.
    pub fn settings_for(&self, part: &Part) -> Result<PlanSettings, CliError> {
        let listed = self.angle_list.is_some();
        let mut settings = PlanSettings {
            dc: Some(self.filter_distance),
            rho: Some(self.rho),
            angles: (!listed).then_some(self.angles),
            max_angle: (!listed).then_some(self.max_angle),
            angle_list: self.angle_list.clone(),
            seed: Some(self.seed),
            ..PlanSettings::default()
        };
        self.gripper.apply(&mut settings, part)?;
        Ok(settings)
    }

    /// The plan configuration these flags give for `part` (everything else at its default),
    /// resolved and checked once: its candidates, gripper and seed are the commands' model.
    pub fn config_for(&self, part: &Part) -> Result<PlanConfig, CliError> {
        Ok(self.settings_for(part)?.resolve()?)
    }

    /// The part's own tolerance with any flags applied on top.
    pub fn tolerance(&self, from_part: ToleranceSpec) -> ToleranceSpec {
        let pick = |rel: Option<f64>, abs: Option<f64>, fallback: Sigma| match (rel, abs) {
            (_, Some(a)) => Sigma::Absolute(a),
            (Some(r), None) => Sigma::FractionOfRMax(r),
            (None, None) => fallback,
        };
        ToleranceSpec {
            vertex_sigma: pick(
                self.vertex_sigma,
                self.vertex_sigma_abs,
                from_part.vertex_sigma,
            ),
            com_sigma: pick(self.com_sigma, self.com_sigma_abs, from_part.com_sigma),
        }
    }
}

/// The model's rules beyond candidates and gripper: its conservative margins and the closure
/// modes tried besides friction closure (docs/model.md). The defaults are the model's own
/// (`Margins::default()`, `ClosureOptions::default()`).
#[derive(Debug, Clone, Args)]
pub struct RuleArgs {
    /// Physical length margin on coverage and rotation conditions, fraction of R_max.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        default_value_t = Margins::default().length_margin
    )]
    pub length_margin: f64,

    /// Contact-detection tolerance: points this close (fraction of R_max) to the first contact
    /// touch together.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        default_value_t = Margins::default().length_tolerance
    )]
    pub length_tolerance: f64,

    /// Angle margin on friction-cone limits, degrees.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "DEG",
        default_value_t = Margins::default().angle_margin_deg
    )]
    pub angle_margin: f64,

    /// Try slip closure where friction and vertex closure fail (conservative form; off by
    /// default, see docs/model.md).
    #[arg(long)]
    pub slip_closure: bool,

    /// The paper's strict vertex closure (vertex opposite a touching part of jaw 1).
    #[arg(long)]
    pub strict_vertex_closure: bool,
}

impl RuleArgs {
    /// These flags on top of `settings`.
    pub fn apply(&self, settings: PlanSettings) -> PlanSettings {
        PlanSettings {
            length_tolerance: Some(self.length_tolerance),
            length_margin: Some(self.length_margin),
            angle_margin: Some(self.angle_margin),
            slip_closure: Some(self.slip_closure),
            strict_vertex_closure: Some(self.strict_vertex_closure),
            ..settings
        }
    }
}

/// Where the workers of a distributed run are, and how shards travel to them.
#[derive(Debug, Clone, Args)]
pub struct ClusterArgs {
    /// Run through these workers (`host:port,...`) instead of in-process.
    #[arg(
        long,
        value_name = "HOST:PORT,...",
        value_delimiter = ',',
        conflicts_with = "workers_dns"
    )]
    pub workers: Option<Vec<String>>,

    /// Run through every worker a name resolves to (`name:port`, e.g. a compose service or a
    /// Kubernetes headless service), resolved again during and before each round.
    #[arg(long, value_name = "NAME:PORT")]
    pub workers_dns: Option<String>,

    /// Seconds a round waits for its first healthy worker (gRPC health SERVING): workers still
    /// starting, or a --workers-dns name that resolves to nothing yet.
    #[arg(long, value_name = "SECONDS", default_value_t = DEFAULT_RESOLVE_TIMEOUT_SECS)]
    pub resolve_timeout: f64,

    /// Perturbation indices per shard sent to a worker (default: chosen for each round, shards
    /// of about 70,000 evaluations but at least 4 per worker; async: 25).
    #[arg(long, value_name = "ROWS")]
    pub shard_size: Option<u64>,

    /// Seconds a worker may take for one shard before it is retried elsewhere.
    #[arg(long, value_name = "SECONDS", default_value_t = DEFAULT_SHARD_DEADLINE_SECS)]
    pub shard_deadline: f64,

    /// Attempts per shard before the job fails (answers from a busy worker do not count).
    #[arg(long, value_name = "COUNT", default_value_t = DEFAULT_SHARD_ATTEMPTS)]
    pub shard_attempts: u32,

    /// Calls in flight to one worker at once, over all jobs (at most the worker's
    /// --max-concurrent-shards); further shards wait their turn.
    #[arg(long, value_name = "COUNT", default_value_t = DEFAULT_WORKER_SLOTS)]
    pub worker_slots: usize,

    /// Largest gRPC message sent to or accepted from workers (and, for `grasp coordinator`,
    /// clients), in bytes; a job whose result would not fit is refused before it starts.
    #[arg(long, value_name = "BYTES", default_value_t = DEFAULT_MAX_MESSAGE_BYTES)]
    pub max_message_bytes: usize,

    /// File holding the bearer token for workers and coordinator (or set GRASP_TOKEN).
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,

    /// Talk TLS to workers (and to --coordinator), trusting this CA certificate (PEM).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,

    /// The name the servers' certificates must carry (default: the host in each address).
    #[arg(long, value_name = "NAME", requires = "tls_ca")]
    pub tls_domain: Option<String>,
}

impl ClusterArgs {
    /// The flags as the library's cluster settings: its one check and resolution.
    pub fn settings(&self) -> ClusterSettings {
        ClusterSettings {
            workers: self.workers.clone(),
            workers_dns: self.workers_dns.clone(),
            resolve_timeout: Some(self.resolve_timeout),
            shard_size: self.shard_size,
            shard_deadline: Some(self.shard_deadline),
            shard_attempts: Some(self.shard_attempts),
            worker_slots: Some(self.worker_slots),
            max_message_bytes: Some(self.max_message_bytes),
            token_file: self.token_file.clone(),
            tls_ca: self.tls_ca.clone(),
            tls_domain: self.tls_domain.clone(),
        }
    }

    /// The cluster configuration, or `None` when no workers are named. The shard flags are
    /// checked either way: a bad value is an error even where it would not be used.
    pub fn config(&self) -> Result<Option<ClusterConfig>, CliError> {
        Ok(self.settings().resolve()?)
    }
}

/// The client TLS settings from a CA file and an optional server name.
pub fn read_client_tls(
    ca: Option<&std::path::Path>,
    domain: Option<&str>,
) -> Result<Option<ClientTls>, CliError> {
    Ok(ca.map(|path| read_ca(path, domain)).transpose()?)
}

/// How a job goes to a running coordinator instead (`--coordinator`).
#[derive(Debug, Clone, clap::Args)]
pub struct RemoteArgs {
    /// Submit the job to a running `grasp coordinator` (`http://host:port`) instead.
    #[arg(long, value_name = "URL", conflicts_with_all = ["workers", "workers_dns"])]
    pub coordinator: Option<String>,

    /// With --coordinator: when it goes away mid-job (restarted, say), keep trying this long
    /// to follow the same job to its result.
    #[arg(long, value_name = "SECONDS", default_value_t = grasp_coordinator::client::DEFAULT_RECONNECT_FOR.as_secs_f64(), requires = "coordinator")]
    pub reconnect_for: f64,

    /// With --coordinator: compute the job even if the coordinator's store holds the result
    /// of the same job.
    #[arg(long, requires = "coordinator")]
    pub no_cache: bool,
}

impl RemoteArgs {
    /// `--reconnect-for`, checked.
    pub fn reconnect_for(&self) -> Result<std::time::Duration, crate::BadFlags> {
        if !(self.reconnect_for.is_finite() && (0.0..=86_400.0).contains(&self.reconnect_for)) {
            return Err(crate::BadFlags::out_of_range(
                "reconnect-for",
                self.reconnect_for,
                "from 0 to 86400 seconds",
            ));
        }
        Ok(std::time::Duration::from_secs_f64(self.reconnect_for))
    }
}

/// The gripper's flags (docs/part-format.md, "The gripper"), shared by every command that
/// judges grasps.
#[derive(Debug, Clone, Default, Args)]
pub struct GripperArgs {
    /// The gripper (JSON, docs/part-format.md "The gripper"): its fields override the part
    /// file's gripper, and the gripper flags override both.
    #[arg(long, value_name = "FILE", help_heading = "Gripper")]
    pub gripper: Option<PathBuf>,

    /// Jaw width as a fraction of D_max, the largest vertex-to-vertex distance [default: 0.25].
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        conflicts_with = "jaw_width_abs",
        help_heading = "Gripper"
    )]
    pub jaw_width: Option<f64>,

    /// Jaw width in part units (instead of --jaw-width).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "LENGTH",
        help_heading = "Gripper"
    )]
    pub jaw_width_abs: Option<f64>,

    /// Friction coefficient mu between jaws and part [default: 0.7].
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "MU",
        help_heading = "Gripper"
    )]
    pub mu: Option<f64>,

    /// Stroke: jaw 1's longest push after first touching the part, as a fraction of R_max;
    /// a push that needs more fails (the model's long_push, the simulator's push_unsettled)
    /// [default: 2].
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        conflicts_with = "stroke_abs",
        help_heading = "Gripper"
    )]
    pub stroke: Option<f64>,

    /// Stroke in part units (instead of --stroke).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "LENGTH",
        help_heading = "Gripper"
    )]
    pub stroke_abs: Option<f64>,

    /// The jaws' thickness behind their faces, as a fraction of R_max (the simulator's)
    /// [default: 0.25].
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        conflicts_with = "jaw_depth_abs",
        help_heading = "Gripper"
    )]
    pub jaw_depth: Option<f64>,

    /// Jaw depth in part units (instead of --jaw-depth).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "LENGTH",
        help_heading = "Gripper"
    )]
    pub jaw_depth_abs: Option<f64>,

    /// Gap between jaw 1 and the part when the push starts, as a fraction of R_max (the
    /// simulator's) [default: 0.02].
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        conflicts_with = "approach_gap_abs",
        help_heading = "Gripper"
    )]
    pub approach_gap: Option<f64>,

    /// Approach gap in part units (instead of --approach-gap).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "LENGTH",
        help_heading = "Gripper"
    )]
    pub approach_gap_abs: Option<f64>,

    /// Jaw 2's closing force, in units of the force that slides the part on the table (the
    /// simulator's) [default: 5].
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FORCE",
        help_heading = "Gripper"
    )]
    pub closing_force: Option<f64>,
}

impl GripperArgs {
    /// Set the gripper of `settings` for `part`: these flags, then the `--gripper` file's
    /// fields, then the part file's gripper (the defaults stay for the rest).
    pub fn apply(&self, settings: &mut PlanSettings, part: &Part) -> Result<(), CliError> {
        settings.jaw_width = self.jaw_width;
        settings.jaw_width_abs = self.jaw_width_abs;
        settings.mu = self.mu;
        settings.jaw_depth = self.jaw_depth;
        settings.jaw_depth_abs = self.jaw_depth_abs;
        settings.stroke = self.stroke;
        settings.stroke_abs = self.stroke_abs;
        settings.approach_gap = self.approach_gap;
        settings.approach_gap_abs = self.approach_gap_abs;
        settings.closing_force = self.closing_force;
        if let Some(path) = &self.gripper {
            settings.fill_gripper_from(&read_gripper_file(path)?);
        }
        if let Some(gripper) = part.gripper() {
            settings.fill_gripper_from(gripper);
        }
        Ok(())
    }
}

/// The largest gripper file read: a few numbers, with room for a description.
const MAX_GRIPPER_FILE_BYTES: u64 = 64 * 1024;

/// A gripper file (every field optional), checked: the error names the file and the field.
pub fn read_gripper_file(path: &std::path::Path) -> Result<GripperSpec, CliError> {
    let text = grasp_coordinator::files::read_bounded_text(path, MAX_GRIPPER_FILE_BYTES)?;
    GripperSpec::from_json_str(&text).map_err(|e| {
        let problem = match e {
            InvalidGripper::Json(e) => anyhow::anyhow!(
                "{} is not a gripper file (docs/part-format.md, \"The gripper\"): {e}",
                path.display()
            ),
            InvalidGripper::Parameter(e) => anyhow::anyhow!("{}: {e}", path.display()),
        };
        grasp_coordinator::files::BadInput(problem).into()
    })
}

/// The simulation's constants (`grasp simulate`, `grasp plan --judge physics`).
#[derive(Debug, Args)]
pub struct SimArgs {
    /// The simulation's constants as JSON (any fields of docs/model.md's table; the rest keep
    /// their defaults).
    #[arg(long, value_name = "FILE")]
    pub sim_config: Option<PathBuf>,

    /// The simulation's time step in seconds (overrides --sim-config's).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub time_step: Option<f64>,
}

impl SimArgs {
    /// Whether any of these flags was given.
    pub fn given(&self) -> bool {
        self.sim_config.is_some() || self.time_step.is_some()
    }

    /// The simulation's constants: defaults, then `--sim-config`, then `--time-step`; checked.
    pub fn config(&self) -> Result<SimConfig, CliError> {
        let mut config = match &self.sim_config {
            None => SimConfig::default(),
            Some(path) => {
                let text = read_bounded_text(path, 1024 * 1024)?;
                serde_json::from_str(&text)
                    .with_context(|| {
                        // The gripper's numbers were simulation constants before they were the
                        // gripper's: say where they went.
                        let moved = ["approach_gap", "max_push_travel", "grip_force"]
                            .iter()
                            .any(|name| text.contains(name));
                        format!(
                            "{} is not a simulation configuration{}",
                            path.display(),
                            if moved {
                                " (approach_gap, max_push_travel and grip_force are the gripper's \
                                 now: --approach-gap, --stroke, --closing-force or --gripper FILE)"
                            } else {
                                ""
                            }
                        )
                    })
                    .map_err(BadInput)?
            }
        };
        if let Some(step) = self.time_step {
            config.time_step = step;
        }
        config.validate()?;
        Ok(config)
    }
}
