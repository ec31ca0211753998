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

class ClusterError(RuntimeError):
    """A run through workers failed (no worker reachable, refused token, a shard out of
    attempts, ...)."""

class Part:
    """A part: an extruded polygon, its centre of mass and its tolerance."""

    def __init__(
        self,
        vertices: Sequence[Tuple[float, float]],
        *,
        com: Optional[Tuple[float, float]] = None,
        tolerance: Optional[dict[str, Any]] = None,
        name: str = "part",
        units: str = "mm",
        description: Optional[str] = None,
    ) -> None:
        """A part as a part file gives it (docs/part-format.md): `com` defaults to the area
        centroid, `tolerance` (`{"vertex_sigma": {"fraction_of_r_max": 0.02}, "com_sigma":
        {"absolute": 1.5}}`) to 0.02 and 0.07 R_max. Raises InvalidPart."""

    @staticmethod
    def from_file(
        path: Union[str, PathLike[str]],
        *,
        outline: Optional[str] = None,
        layer: Optional[str] = None,
        units: Optional[str] = None,
        arc_tolerance: Optional[float] = None,
        join_gap: Optional[float] = None,
        tolerance: Optional[dict[str, Any]] = None,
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
        """The largest distance from the COM to a vertex: the model's length scale."""

class PlanOutcome:
    """A plan's result."""

    @property
    def best(self) -> Optional[int]:
        """g*: the id of the grasp with the highest Q (lowest id on ties)."""
    @property
    def q_star(self) -> float: ...
    @property
    def q(self) -> npt.NDArray[np.float64]:
        """Q per candidate grasp, shape (grasps,)."""
    @property
    def q_lower95(self) -> npt.NDArray[np.float64]:
        """The 95% Wilson lower bound of each Q."""
    @property
    def successes(self) -> npt.NDArray[np.uint64]: ...
    @property
    def trials(self) -> npt.NDArray[np.uint64]: ...
    @property
    def matrix(self) -> npt.NDArray[np.bool_]:
        """The success matrix, shape (perturbations, grasps). Raises InvalidParameter when
        the plan ran with matrix=False."""
    def to_json(self) -> str:
        """result.json as `grasp plan` writes it."""
    def to_dict(self) -> dict[str, Any]:
        """result.json as a dict."""
    def save(self, folder: Union[str, PathLike[str]]) -> None:
        """Write result.json and whisker.svg into `folder`, all or nothing."""
    def _repr_svg_(self) -> str:
        """The whisker diagram (shown by Jupyter)."""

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
    vertex_sigma: Optional[float] = None,
    com_sigma: Optional[float] = None,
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
) -> PlanOutcome:
    """Plan grasps in-process; through `workers` ("host:port") or `workers_dns`; or submitted
    to a running `grasp coordinator` (`coordinator="http://host:port"`). `strategy` is
    "uniform", "elimination", "race" (certified best-grasp search with `epsilon`, `delta`,
    `batch`, `max_perturbations`; its certificate is `to_dict()["search"]`) or "thompson"
    (Thompson sampling with `top`, `batch`, `max_perturbations`; no guarantee). `mode` is "sync"
    (default: the same numbers everywhere), "async" (the first `first` shards; the result
    records which) or "backup". The GIL is released while it runs; `progress(evaluated,
    total)` is called as perturbations finish (an exception it raises is raised when the plan
    ends). Keywords are `grasp plan`'s flags; what is not given keeps the CLI's default
    (N = 100, seed 1, shard size 25, ...); the token comes from `token_file` or GRASP_TOKEN.
    With a coordinator: a result its store holds for the same job comes back at once unless
    `no_cache`; a coordinator that goes away mid-job is tried again for `reconnect_for`
    seconds (default 60), following the resumed job to the same result.
    Raises InvalidParameter, InvalidPart or ClusterError."""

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
