"""The grasp planner for toleranced parts: the Rust engine of the `grasp` command line.

Parameters keep the CLI's names and defaults (`grasp plan --help`); results are the CLI's
numbers for the same part, parameters and seed.
"""

from os import PathLike
from typing import Any, Callable, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

class InvalidPart(ValueError):
    """The part is not one the planner can work on (the message names the problem)."""

class InvalidParameter(ValueError):
    """A planning parameter is out of its range or contradicts another."""

class InvalidResult(ValueError):
    """A file or text that is not a plan's result (result.json, matrix.bin)."""

class Stopped(RuntimeError):
    """A run stopped before its end by its progress callback (it returned False)."""

class ClusterError(RuntimeError):
    """A run through workers failed (no worker reachable, refused token, a shard out of
    attempts, ...)."""

ArrayLike2 = Union[npt.ArrayLike, Sequence[Sequence[float]]]
"""Any (n, 2) array-like of numbers: a numpy array, a list of (x, y) or [x, y]."""

Tolerance = dict[str, Any]
"""`{"vertex_sigma": s, "com_sigma": s}`, each s a fraction of R_max (a number or
`{"fraction_of_r_max": f}`) or `{"absolute": length}`; a key left out keeps its default."""

class Part:
    """A part: an extruded polygon, its centre of mass and its tolerance. Equal parts are the
    same part file; parts pickle and copy."""

    def __init__(
        self,
        vertices: ArrayLike2,
        *,
        com: Optional[Sequence[float]] = None,
        tolerance: Optional[Tolerance] = None,
        gripper: Optional[dict[str, Any]] = None,
        name: str = "part",
        units: str = "mm",
        description: Optional[str] = None,
    ) -> None:
        """A part as a part file gives it (docs/part-format.md): `com` defaults to the area
        centroid, `tolerance` to 0.02 and 0.07 R_max, `gripper` (any fields of a gripper file)
        to none. Raises InvalidPart naming the problem (a vertex that is not finite, by its
        index), InvalidParameter for a bad tolerance or gripper, TypeError for what is not an
        outline."""

    @staticmethod
    def from_json(text: str) -> Part:
        """A part from the text of a part file (as `to_json` gives it)."""
    def to_json(self) -> str:
        """The part file (JSON) of this part."""
    def with_tolerance(self, tolerance: Tolerance) -> Part:
        """The same part with another tolerance (missing keys kept from this part's)."""
    @property
    def tolerance(self) -> Tolerance:
        """The tolerance as the part file states it."""
    @property
    def gripper(self) -> Optional[dict[str, Any]]:
        """The part file's gripper: the fields it names, or None."""
    @property
    def sigmas(self) -> Tuple[float, float]:
        """The tolerance's standard deviations in part units: (vertex, com)."""
    def __eq__(self, other: object) -> bool: ...

    @staticmethod
    def from_file(
        path: Union[str, PathLike[str]],
        *,
        outline: Optional[str] = None,
        layer: Optional[str] = None,
        units: Optional[str] = None,
        arc_tolerance: Optional[float] = None,
        join_gap: Optional[float] = None,
        tolerance: Optional[Tolerance] = None,
    ) -> Part:
        """Read a part file (JSON) or import a drawing (.dxf, .svg; docs/drawings.md) with
        the keywords of `grasp import`. Raises OSError if it cannot be read, InvalidPart if it
        is not a valid part or drawing (the message names the entity), InvalidParameter for a
        drawing keyword on a part file or an unknown unit."""

    @property
    def drawing(self) -> Optional[dict[str, Any]]:
        """The drawing the part was imported from: file, format, outline, units_from,
        arc_tolerance, flattened_vertices and holes ([{"source", "area"}]); None otherwise."""

    @property
    def name(self) -> str: ...
    @property
    def vertices(self) -> npt.NDArray[np.float64]:
        """The outline, shape (n, 2), counter-clockwise."""
    @property
    def com(self) -> Tuple[float, float]: ...
    @property
    def r_max(self) -> float:
        """The largest distance from the nominal outline's area centroid to a vertex: the
        model's length scale (fractional sigmas are fractions of it)."""

class PlanOutcome:
    """A plan's result, made from the files `grasp plan` writes (result.json, whisker.svg,
    matrix.bin) however it ran; it pickles, copies and loads back."""

    @staticmethod
    def from_json(text: str) -> PlanOutcome:
        """A result from a result.json's text (without its whisker diagram). Raises
        InvalidResult."""
    @staticmethod
    def load(path: Union[str, PathLike[str]]) -> PlanOutcome:
        """A result saved by `save` or `grasp plan --out`: a folder or its result.json."""
    @property
    def best(self) -> Optional[int]:
        """g*: the id of the grasp with the highest Q (lowest id on ties)."""
    @property
    def q_star(self) -> float: ...
    @property
    def physics_best(self) -> Optional[int]:
        """judge="physics": the physics' g* (None for a model-only plan)."""
    @property
    def p(self) -> Optional[npt.NDArray[np.float64]]:
        """judge="physics": P per grasp, NaN where never simulated."""
    @property
    def p_interval95(self) -> Optional[npt.NDArray[np.float64]]:
        """judge="physics": P's Wilson 95% interval per grasp (grasps x 2)."""
    @property
    def model_error(self) -> Optional[npt.NDArray[np.bool_]]:
        """judge="physics": whether Q lies above P's 95% upper bound, per grasp."""
    @property
    def strategy(self) -> str:
        """"uniform", "elimination", "race" or "thompson"."""
    @property
    def q(self) -> npt.NDArray[np.float64]:
        """Q per candidate grasp, shape (grasps,): successes / trials."""
    @property
    def q_lower95(self) -> npt.NDArray[np.float64]:
        """The 95% Wilson lower bound of each Q."""
    @property
    def successes(self) -> npt.NDArray[np.int64]: ...
    @property
    def trials(self) -> npt.NDArray[np.int64]: ...
    @property
    def contact(self) -> npt.NDArray[np.float64]:
        """Each grasp's contact point on the nominal part, shape (grasps, 2)."""
    @property
    def approach(self) -> npt.NDArray[np.float64]:
        """Each grasp's approach direction, a unit vector, shape (grasps, 2)."""
    @property
    def phi_deg(self) -> npt.NDArray[np.float64]:
        """Each grasp's approach angle to its edge's normal, degrees."""
    @property
    def edge(self) -> npt.NDArray[np.int64]:
        """The nominal edge each grasp's contact lies on."""
    @property
    def nominal_success(self) -> npt.NDArray[np.bool_]: ...
    @property
    def matrix(self) -> npt.NDArray[np.bool_]:
        """The success matrix, shape (perturbations, grasps), read-only and the same array on
        every access. Raises InvalidParameter when the plan ran with matrix=False."""
    @property
    def evaluated(self) -> npt.NDArray[np.bool_]:
        """Which cells of `matrix` were evaluated (read-only, cached): each round's rows on
        the grasps it evaluated (after an asynchronous run only the shards used), so
        `evaluated.sum(0)` is `trials`. Raises InvalidParameter when the plan ran with
        matrix=False, InvalidResult for a Thompson result.json that predates the rounds'
        grasps."""
    def convergence(
        self, *, window: int = 20, change: float = 0.05, min_perturbations: int = 100
    ) -> dict[str, Any]:
        """The convergence study (`grasp study convergence`): arrays `n`, `q_star`, `best`
        after every prefix, with `settles_at` and the stopping rule's `stops_at` (or None).
        Needs a uniform plan's matrix; raises InvalidParameter otherwise."""
    def elimination(self, m1: int, elimination: float) -> dict[str, float]:
        """The adaptive study (`grasp study adaptive`): one elimination step after `m1`
        perturbations dropping the share `elimination` of the grasps, simulated exactly on
        the matrix: `expected`, `worst` (relative Q*) and `eta_hat` (relative evaluations)."""
    def to_pandas(self) -> Any:
        """The grasps as a pandas DataFrame indexed by grasp id (needs pandas)."""
    def to_json(self) -> str:
        """result.json as `grasp plan` writes it."""
    def to_dict(self) -> dict[str, Any]:
        """result.json as a dict."""
    def save(self, folder: Union[str, PathLike[str]]) -> None:
        """Write result.json, whisker.svg and (when kept) matrix.bin into `folder`, all or
        nothing."""
    def _repr_svg_(self) -> Optional[str]:
        """The whisker diagram (shown by Jupyter)."""

def load(path: Union[str, PathLike[str]]) -> PlanOutcome:
    """A saved result: `PlanOutcome.load(path)`."""

class SimulationOutcome:
    """A simulation's result: simulation.json as `grasp simulate` writes it."""

    @staticmethod
    def from_json(text: str) -> SimulationOutcome: ...
    @property
    def ids(self) -> npt.NDArray[np.int64]: ...
    @property
    def rate(self) -> npt.NDArray[np.float64]:
        """Each grasp's physics success rate."""
    @property
    def interval95(self) -> npt.NDArray[np.float64]:
        """Each rate's 95% Wilson interval, shape (grasps, 2)."""
    @property
    def successes(self) -> npt.NDArray[np.int64]: ...
    @property
    def trials(self) -> npt.NDArray[np.int64]: ...
    @property
    def nominal_held(self) -> npt.NDArray[np.bool_]: ...
    def to_json(self) -> str: ...
    def to_dict(self) -> dict[str, Any]: ...
    def save(self, folder: Union[str, PathLike[str]]) -> None:
        """Write simulation.json (and a single grasp's motion pictures), all or nothing."""
    def _repr_svg_(self) -> Optional[str]: ...

def simulate(
    part: Part,
    *,
    grasps: Optional[Sequence[int]] = None,
    perturbations: int = 20,
    max_attempts: int = 32,
    threads: int = 0,
    sim_config: Optional[dict[str, Any]] = None,
    time_step: Optional[float] = None,
    progress: Optional[Callable[[int, int], object]] = None,
    seed: Optional[int] = None,
    dc: Optional[float] = None,
    rho: Optional[float] = None,
    angles: Optional[int] = None,
    max_angle: Optional[float] = None,
    angle_list: Optional[Sequence[float]] = None,
    jaw_width: Optional[float] = None,
    jaw_width_abs: Optional[float] = None,
    mu: Optional[float] = None,
    gripper: Optional[dict[str, Any]] = None,
    stroke: Optional[float] = None,
    stroke_abs: Optional[float] = None,
    jaw_depth: Optional[float] = None,
    jaw_depth_abs: Optional[float] = None,
    approach_gap: Optional[float] = None,
    approach_gap_abs: Optional[float] = None,
    closing_force: Optional[float] = None,
    vertex_sigma: Optional[float] = None,
    com_sigma: Optional[float] = None,
    vertex_sigma_abs: Optional[float] = None,
    com_sigma_abs: Optional[float] = None,
    mode: Optional[str] = None,
    coordinator: Optional[str] = None,
    no_cache: bool = False,
    reconnect_for: Optional[float] = None,
    workers: Optional[Sequence[str]] = None,
    workers_dns: Optional[str] = None,
    resolve_timeout: Optional[float] = None,
    shard_size: Optional[int] = None,
    shard_deadline: Optional[float] = None,
    shard_attempts: Optional[int] = None,
    worker_slots: Optional[int] = None,
    max_message_bytes: Optional[int] = None,
    token_file: Optional[Union[str, PathLike[str]]] = None,
    tls_ca: Optional[Union[str, PathLike[str]]] = None,
    tls_domain: Optional[str] = None,
) -> SimulationOutcome:
    """The candidates pushed in rigid-body physics on the plan's perturbed parts, as `grasp
    simulate`: in-process, through workers (`workers`, `workers_dns`, mode "sync" or
    "backup") or as a coordinator's job (`coordinator`). Stoppable like `plan`. Raises
    InvalidParameter, InvalidPart, ClusterError, Stopped."""

def inspect(
    part: Part,
    *,
    samples: int = 100,
    max_attempts: Optional[int] = None,
    seed: Optional[int] = None,
    dc: Optional[float] = None,
    rho: Optional[float] = None,
    angles: Optional[int] = None,
    max_angle: Optional[float] = None,
    angle_list: Optional[Sequence[float]] = None,
    jaw_width: Optional[float] = None,
    jaw_width_abs: Optional[float] = None,
    mu: Optional[float] = None,
    gripper: Optional[dict[str, Any]] = None,
    stroke: Optional[float] = None,
    stroke_abs: Optional[float] = None,
    jaw_depth: Optional[float] = None,
    jaw_depth_abs: Optional[float] = None,
    approach_gap: Optional[float] = None,
    approach_gap_abs: Optional[float] = None,
    closing_force: Optional[float] = None,
    vertex_sigma: Optional[float] = None,
    com_sigma: Optional[float] = None,
    vertex_sigma_abs: Optional[float] = None,
    com_sigma_abs: Optional[float] = None,
) -> dict[str, Any]:
    """What `grasp inspect` shows, as numbers and arrays: area, r_max, d_max, centroid, com,
    sigmas, jaw_width, filtered_vertices, candidates (contact, approach, phi_deg, edge per
    grasp) and samples (K, n, 2), sample_com (K, 2), valid (K,): the plan's perturbations
    0 to K - 1 for this seed."""

def tolerance(
    part: Part,
    *,
    grasp: Optional[int] = None,
    threshold: float = 0.9,
    perturbations: int = 500,
    plan_perturbations: int = 100,
    com: str = "centroid",
    max_scale: float = 64.0,
    sweep_max: Optional[float] = None,
    sweep_steps: int = 16,
    seed: Optional[int] = None,
    dc: Optional[float] = None,
    rho: Optional[float] = None,
    angles: Optional[int] = None,
    max_angle: Optional[float] = None,
    angle_list: Optional[Sequence[float]] = None,
    jaw_width: Optional[float] = None,
    jaw_width_abs: Optional[float] = None,
    mu: Optional[float] = None,
    gripper: Optional[dict[str, Any]] = None,
    stroke: Optional[float] = None,
    stroke_abs: Optional[float] = None,
    jaw_depth: Optional[float] = None,
    jaw_depth_abs: Optional[float] = None,
    approach_gap: Optional[float] = None,
    approach_gap_abs: Optional[float] = None,
    closing_force: Optional[float] = None,
    vertex_sigma: Optional[float] = None,
    com_sigma: Optional[float] = None,
    vertex_sigma_abs: Optional[float] = None,
    com_sigma_abs: Optional[float] = None,
) -> dict[str, Any]:
    """The tolerance bounds of one grasp (Section V-E): tolerance.json as `grasp tolerance`
    writes it. Raises InvalidParameter."""

def optimise_tolerances(
    part: Part,
    target: Optional[float] = None,
    *,
    failure_cost: Optional[float] = None,
    volume: int = 1,
    grasp: Optional[int] = None,
    by_bound: bool = False,
    cost: Optional[dict[str, Any]] = None,
    perturbations: int = 500,
    check_perturbations: int = 5000,
    rungs: int = 16,
    plan_perturbations: int = 100,
    com: str = "gaussian",
    seed: Optional[int] = None,
    dc: Optional[float] = None,
    rho: Optional[float] = None,
    angles: Optional[int] = None,
    max_angle: Optional[float] = None,
    angle_list: Optional[Sequence[float]] = None,
    jaw_width: Optional[float] = None,
    jaw_width_abs: Optional[float] = None,
    mu: Optional[float] = None,
    gripper: Optional[dict[str, Any]] = None,
    stroke: Optional[float] = None,
    stroke_abs: Optional[float] = None,
    jaw_depth: Optional[float] = None,
    jaw_depth_abs: Optional[float] = None,
    approach_gap: Optional[float] = None,
    approach_gap_abs: Optional[float] = None,
    closing_force: Optional[float] = None,
    vertex_sigma: Optional[float] = None,
    com_sigma: Optional[float] = None,
    vertex_sigma_abs: Optional[float] = None,
    com_sigma_abs: Optional[float] = None,
    workers: Optional[Sequence[str]] = None,
    workers_dns: Optional[str] = None,
    resolve_timeout: Optional[float] = None,
    shard_size: Optional[int] = None,
    shard_deadline: Optional[float] = None,
    shard_attempts: Optional[int] = None,
    worker_slots: Optional[int] = None,
    max_message_bytes: Optional[int] = None,
    token_file: Optional[Union[str, PathLike[str]]] = None,
    tls_ca: Optional[Union[str, PathLike[str]]] = None,
    tls_domain: Optional[str] = None,
    mode: Optional[str] = None,
) -> dict[str, Any]:
    """The least-cost tolerance of every vertex keeping one grasp's Q (or its 95% lower bound,
    by_bound=True) at or above target, or (failure_cost instead of target) with the least
    manufacturing plus expected failure cost per part, with each vertex's influence, a
    validation and a certificate (docs/tolerance-costs.md): allocation.json as `grasp
    tolerance optimise` writes it. `cost` is the cost file's contents (a `com` entry chooses
    the COM's tolerance too). Through workers (`workers`, `workers_dns`, mode "sync" or
    "backup") every Q estimate runs on them and the allocation is the same. Raises
    InvalidParameter (and ClusterError through workers)."""

class LocalCluster:
    """Worker processes on this machine, on loopback with a token of their own:
    `with LocalCluster(4) as cluster: plan(part, **cluster.keywords)`."""

    def __init__(
        self,
        n_workers: int = 2,
        *,
        threads: int = 1,
        binary: Optional[Union[str, PathLike[str]]] = None,
    ) -> None: ...
    @property
    def workers(self) -> list[str]: ...
    @property
    def token_file(self) -> str: ...
    @property
    def keywords(self) -> dict[str, Any]:
        """`workers` and `token_file`, as `plan`'s keywords."""
    def close(self) -> None: ...
    def __enter__(self) -> LocalCluster: ...
    def __exit__(self, *exc: object) -> bool: ...

def plan(
    part: Part,
    *,
    perturbations: Optional[int] = None,
    seed: Optional[int] = None,
    schedule: Optional[Sequence[int]] = None,
    elimination: Optional[float] = None,
    dc: Optional[float] = None,
    rho: Optional[float] = None,
    angles: Optional[int] = None,
    max_angle: Optional[float] = None,
    angle_list: Optional[Sequence[float]] = None,
    jaw_width: Optional[float] = None,
    jaw_width_abs: Optional[float] = None,
    mu: Optional[float] = None,
    gripper: Optional[dict[str, Any]] = None,
    stroke: Optional[float] = None,
    stroke_abs: Optional[float] = None,
    jaw_depth: Optional[float] = None,
    jaw_depth_abs: Optional[float] = None,
    approach_gap: Optional[float] = None,
    approach_gap_abs: Optional[float] = None,
    closing_force: Optional[float] = None,
    vertex_sigma: Optional[float] = None,
    com_sigma: Optional[float] = None,
    vertex_sigma_abs: Optional[float] = None,
    com_sigma_abs: Optional[float] = None,
    length_tolerance: Optional[float] = None,
    length_margin: Optional[float] = None,
    angle_margin: Optional[float] = None,
    slip_closure: bool = False,
    strict_vertex_closure: bool = False,
    max_attempts: Optional[int] = None,
    strategy: Optional[str] = None,
    epsilon: Optional[float] = None,
    delta: Optional[float] = None,
    batch: Optional[int] = None,
    max_perturbations: Optional[int] = None,
    top: Optional[int] = None,
    threads: int = 0,
    matrix: bool = True,
    mode: Optional[str] = None,
    first: Optional[int] = None,
    progress: Optional[Callable[[int, int], object]] = None,
    coordinator: Optional[str] = None,
    no_cache: bool = False,
    reconnect_for: Optional[float] = None,
    workers: Optional[Sequence[str]] = None,
    workers_dns: Optional[str] = None,
    resolve_timeout: Optional[float] = None,
    shard_size: Optional[int] = None,
    shard_deadline: Optional[float] = None,
    shard_attempts: Optional[int] = None,
    worker_slots: Optional[int] = None,
    max_message_bytes: Optional[int] = None,
    token_file: Optional[Union[str, PathLike[str]]] = None,
    tls_ca: Optional[Union[str, PathLike[str]]] = None,
    tls_domain: Optional[str] = None,
    judge: str = "model",
    sim_config: Optional[dict[str, Any]] = None,
    time_step: Optional[float] = None,
) -> PlanOutcome:
    """Plan grasps for a toleranced part (help(grasp.plan) documents every keyword).
    Ctrl-C stops it within a second (through a coordinator, cancelling the job); so does a
    `progress` returning False (raising Stopped) or raising (its exception is raised). For a
    search, a last progress call (used, used) completes a bar. Raises InvalidParameter,
    InvalidPart, ClusterError, Stopped."""

def jobs(
    *,
    store: Optional[Union[str, PathLike[str]]] = None,
    coordinator: Optional[str] = None,
    token_file: Optional[Union[str, PathLike[str]]] = None,
    state: Optional[str] = None,
    part_hash: Optional[str] = None,
    since_ms: Optional[int] = None,
    until_ms: Optional[int] = None,
    limit: int = 100,
) -> list[dict[str, Any]]:
    """The jobs of a coordinator's job store, newest first, as dicts (job_id, kind, state,
    part_name, part_hash, submitted_ms, ended_ms, evaluated, total): from the store file
    (`store=`) or a running coordinator (`coordinator=`, its ListJobs). `state` is "running",
    "done", "failed" or "cancelled"; `part_hash` a hex prefix. Raises InvalidParameter or
    ClusterError."""

def job(
    job_id: str,
    *,
    store: Optional[Union[str, PathLike[str]]] = None,
    coordinator: Optional[str] = None,
    token_file: Optional[Union[str, PathLike[str]]] = None,
) -> dict[str, Any]:
    """One stored job: job_id, state, result_json (result.json or simulation.json text, when
    done) and error (when failed or cancelled); from a store file also the listing's fields."""

def follow(
    job_id: str,
    *,
    coordinator: str,
    token_file: Optional[Union[str, PathLike[str]]] = None,
    reconnect_for: Optional[float] = None,
    progress: Optional[Callable[[int, int], object]] = None,
) -> dict[str, Any]:
    """Follow a job on a coordinator by its id to its end (after a lost connection, say),
    trying a coordinator that goes away again for `reconnect_for` seconds (default 60);
    returns the dict `job` gives."""
