"""The package as a numpy user meets it: array-like inputs checked with the problem named,
results that pickle, load and convert, runs that Ctrl-C and a callback can stop, and the
simulator beside the planner."""

import copy
import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import grasp

ROOT = Path(__file__).resolve().parents[2]
L_BRACKET = ROOT / "examples" / "parts" / "l-bracket.json"
GRASP_BIN = Path(os.environ.get("GRASP_BIN", ROOT / "target" / "release" / "grasp"))
L_OUTLINE = [[0, 0], [80, 0], [80, 10], [10, 10], [10, 60], [0, 60]]


def without_run(result: dict) -> dict:
    return {key: value for key, value in result.items() if key != "run"}


# Inputs ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "outline",
    [
        np.array(L_OUTLINE, dtype=np.float64),
        np.array(L_OUTLINE, dtype=np.float32),
        np.array(L_OUTLINE, dtype=np.int64),
        L_OUTLINE,
        [tuple(p) for p in L_OUTLINE],
        [(np.float32(x), np.int16(y)) for x, y in L_OUTLINE],
    ],
    ids=["float64", "float32", "int64", "lists", "tuples", "numpy-scalars"],
)
def test_any_n_by_2_array_like_is_an_outline(outline):
    part = grasp.Part(outline, name="l")
    reference = grasp.Part(L_OUTLINE, name="l")
    assert part == reference
    assert part.vertices.dtype == np.float64 and part.vertices.shape == (6, 2)
    assert grasp.Part(outline, com=np.array([20.0, 15.0])).com == (20.0, 15.0)


def test_a_part_from_python_plans_as_the_part_file():
    from_file = grasp.Part.from_file(L_BRACKET)
    spec = json.loads(L_BRACKET.read_text())
    from_array = grasp.Part(np.array(spec["vertices"]), name=spec["name"])
    assert grasp.plan(from_array, perturbations=20).q.tolist() == grasp.plan(
        from_file, perturbations=20
    ).q.tolist()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_vertex_is_refused_by_its_index(bad):
    outline = np.array(L_OUTLINE, dtype=float)
    outline[3, 1] = bad
    with pytest.raises(grasp.InvalidPart, match="vertex 3 .*not a finite number"):
        grasp.Part(outline)
    with pytest.raises(grasp.InvalidPart, match="centre of mass"):
        grasp.Part(L_OUTLINE, com=(bad, 1.0))


@pytest.mark.parametrize(
    "outline, message",
    [
        ("0,0 1,0 0,1", "vertices: expected an \\(n, 2\\) array-like"),
        (5, "vertices: expected an \\(n, 2\\) array-like"),
        ([[0, 0], [1, 0, 2], [0, 1]], "vertices\\[1\\]: expected a pair .*3 values"),
        ([[0, 0], ["a", 0], [0, 1]], "vertices\\[1\\]: expected a number, got 'a'"),
        (np.zeros((4, 3)), "vertices\\[0\\]: expected a pair .*3 values"),
    ],
)
def test_what_is_not_an_outline_is_a_type_error_naming_it(outline, message):
    with pytest.raises(TypeError, match=message):
        grasp.Part(outline)


def test_a_tolerance_dict_keeps_the_defaults_it_leaves_out():
    default = grasp.Part(L_OUTLINE).tolerance
    only_vertex = grasp.Part(L_OUTLINE, tolerance={"vertex_sigma": np.float32(0.03)})
    assert only_vertex.tolerance["com_sigma"] == default["com_sigma"]
    assert only_vertex.tolerance["vertex_sigma"] == {"fraction_of_r_max": pytest.approx(0.03)}
    absolute = grasp.Part(L_OUTLINE, tolerance={"com_sigma": {"absolute": 2.5}})
    assert absolute.sigmas[1] == 2.5
    assert absolute.tolerance["vertex_sigma"] == default["vertex_sigma"]
    looser = absolute.with_tolerance({"vertex_sigma": 0.04})
    assert looser.tolerance["com_sigma"] == {"absolute": 2.5}
    for bad, message in [
        ({"vertex": 0.1}, 'unknown key "vertex"'),
        ({"vertex_sigma": -0.1}, "vertex_sigma must be a finite number >= 0"),
        ({"vertex_sigma": {"relative": 0.1}}, "tolerance.vertex_sigma: expected"),
        ({"com_sigma": 2.0}, "com_sigma = 2 R_max is larger than the limit"),
    ]:
        with pytest.raises(grasp.InvalidParameter, match=message):
            grasp.Part(L_OUTLINE, tolerance=bad)


@pytest.mark.parametrize(
    "keywords, message",
    [
        ({"perturbations": -1}, "invalid perturbations = -1"),
        ({"seed": -3}, "invalid seed = -3"),
        ({"vertex_sigma": 2.0}, "vertex_sigma = 2 R_max is larger than the limit"),
        ({"com_sigma_abs": 1e6}, "com_sigma_abs = 1e6 part units is larger"),
        ({"vertex_sigma": 0.01, "vertex_sigma_abs": 0.5}, "vertex_sigma and vertex_sigma_abs exclude"),
        ({"perturbations": 200, "strategy": "race"}, "within max_perturbations"),
    ],
)
def test_every_bad_keyword_is_an_invalid_parameter_naming_it(keywords, message):
    with pytest.raises(grasp.InvalidParameter, match=message):
        grasp.plan(grasp.Part(L_OUTLINE), **keywords)


def test_numpy_scalars_are_numbers_everywhere():
    part = grasp.Part(L_OUTLINE)
    plain = grasp.plan(part, perturbations=20, seed=3, mu=0.5, vertex_sigma=0.03)
    numpy = grasp.plan(
        part,
        perturbations=np.int64(20),
        seed=np.uint8(3),
        mu=np.float32(0.5),
        vertex_sigma=np.float64(0.03),
    )
    assert plain.q.tolist() == numpy.q.tolist()


def test_absolute_sigmas_are_the_command_lines(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    result = grasp.plan(part, perturbations=30, vertex_sigma_abs=0.4, com_sigma_abs=1.5)
    out = tmp_path / "cli"
    subprocess.run(
        [str(GRASP_BIN), "plan", str(L_BRACKET), "-n", "30", "--vertex-sigma-abs", "0.4",
         "--com-sigma-abs", "1.5", "--out", str(out), "-q"],
        check=True,
    )
    expected = json.loads((out / "result.json").read_text())
    assert without_run(result.to_dict()) == without_run(expected)


outlines = st.lists(
    st.tuples(st.floats(0.5, 10.0), st.floats(0.0, 2 * np.pi)), min_size=3, max_size=24
).map(
    # A star-shaped polygon around the origin: radii at sorted, distinct angles.
    lambda rays: [
        (r * np.cos(a), r * np.sin(a))
        for r, a in sorted({round(a, 3): (r, round(a, 3)) for r, a in rays}.values(), key=lambda p: p[1])
    ]
).filter(lambda points: len(points) >= 3)


@settings(max_examples=60, deadline=None)
@given(outlines, st.sampled_from(["array", "lists", "float32"]))
def test_property_an_outline_is_the_same_part_in_any_form(points, form):
    try:
        reference = grasp.Part(points)
    except grasp.InvalidPart:
        return  # a degenerate outline (collinear, self-touching): refused in every form
    given_form = {
        "array": np.array(points),
        "lists": [list(p) for p in points],
        "float32": np.array(points, dtype=np.float32).astype(np.float64),
    }[form]
    if form == "float32":
        reference = grasp.Part(given_form)
    assert grasp.Part(given_form) == reference
    assert pickle.loads(pickle.dumps(reference)) == reference
    assert grasp.Part.from_json(reference.to_json()) == reference


@settings(max_examples=40, deadline=None)
@given(outlines, st.integers(0, 23), st.sampled_from([np.nan, np.inf, -np.inf]))
def test_property_a_non_finite_coordinate_is_named_by_its_vertex(points, index, bad):
    index %= len(points)
    broken = np.array(points)
    broken[index, index % 2] = bad
    with pytest.raises(grasp.InvalidPart, match=f"vertex {index} "):
        grasp.Part(broken)


# Results -----------------------------------------------------------------------------------


def test_parts_and_results_pickle_copy_and_load(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    for copied in [pickle.loads(pickle.dumps(part)), copy.deepcopy(part), copy.copy(part)]:
        assert copied == part and copied.name == part.name
    result = grasp.plan(part, perturbations=40)
    for copied in [pickle.loads(pickle.dumps(result)), copy.deepcopy(result)]:
        assert copied.to_json() == result.to_json()
        assert np.array_equal(copied.matrix, result.matrix)
        assert copied._repr_svg_() == result._repr_svg_()
    no_matrix = pickle.loads(pickle.dumps(grasp.plan(part, perturbations=10, matrix=False)))
    with pytest.raises(grasp.InvalidParameter, match="matrix=False"):
        no_matrix.matrix
    # Saved and loaded back, by folder or by file; a result.json alone has no diagram.
    result.save(tmp_path / "saved")
    assert sorted(p.name for p in (tmp_path / "saved").iterdir()) == [
        "matrix.bin", "result.json", "whisker.svg"
    ]
    loaded = grasp.load(tmp_path / "saved")
    assert loaded.to_json() == result.to_json() and np.array_equal(loaded.matrix, result.matrix)
    assert grasp.PlanOutcome.load(tmp_path / "saved" / "result.json").best == result.best
    text_only = grasp.PlanOutcome.from_json(result.to_json())
    assert text_only.q.tolist() == result.q.tolist() and text_only._repr_svg_() is None


def test_the_command_lines_output_loads(tmp_path):
    out = tmp_path / "cli"
    subprocess.run(
        [str(GRASP_BIN), "plan", str(L_BRACKET), "-n", "25", "--out", str(out), "--matrix",
         str(out / "matrix.bin"), "-q"],
        check=True,
    )
    loaded = grasp.load(out)
    same = grasp.plan(grasp.Part.from_file(L_BRACKET), perturbations=25)
    assert without_run(loaded.to_dict()) == without_run(same.to_dict())
    assert np.array_equal(loaded.matrix, same.matrix)


def test_broken_result_files_are_invalid_results(tmp_path):
    result = grasp.plan(grasp.Part(L_OUTLINE), perturbations=10)
    result.save(tmp_path / "r")
    matrix = tmp_path / "r" / "matrix.bin"
    matrix.write_bytes(matrix.read_bytes()[:-1])
    with pytest.raises(grasp.InvalidResult, match="matrix.bin: a success matrix of 10 rows"):
        grasp.load(tmp_path / "r")
    matrix.write_bytes(b"not a matrix")
    with pytest.raises(grasp.InvalidResult, match="GRASPMX1"):
        grasp.load(tmp_path / "r")
    matrix.unlink()
    (tmp_path / "r" / "result.json").write_text('{"format": "something else"}')
    with pytest.raises(grasp.InvalidResult, match="not a plan's result.json"):
        grasp.load(tmp_path / "r")
    with pytest.raises(OSError, match="cannot open .*missing"):
        grasp.load(tmp_path / "missing")
    with pytest.raises(grasp.InvalidResult):
        grasp.PlanOutcome.from_json("[]")


def test_the_matrix_is_cached_read_only_and_the_evaluated_mask_gives_q(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    race = grasp.plan(part, strategy="race", max_perturbations=4000, epsilon=0.05)
    assert race.matrix is race.matrix
    with pytest.raises(ValueError, match="read-only"):
        race.matrix[0, 0] = True
    evaluated = race.evaluated
    assert evaluated.shape == race.matrix.shape
    assert (evaluated.sum(0) == race.trials).all()
    assert not (race.matrix & ~evaluated).any(), "a cell never evaluated holds no success"
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.where(race.trials > 0, race.matrix.sum(0) / evaluated.sum(0), 0.0)
    assert q.tolist() == race.q.tolist()
    assert race.evaluated is evaluated
    # Thompson sampling picks each round's grasps: the rows it skipped are not evaluated.
    thompson = grasp.plan(part, strategy="thompson", max_perturbations=600, batch=20, top=3)
    evaluated = thompson.evaluated
    assert (evaluated.sum(0) == thompson.trials).all()
    assert (evaluated.sum(1)[: thompson.to_dict()["search"]["thompson"]["perturbations"]] == 3).all()
    assert not (thompson.matrix & ~evaluated).any()
    assert (thompson.matrix.sum(0) == thompson.successes).all()
    skipped = [g for g in range(len(thompson.q)) if 0 < thompson.trials[g] < 600]
    assert any(not evaluated[: thompson.trials[g], g].all() for g in skipped), (
        "some grasp was evaluated on later batches but not earlier ones"
    )
    # A Thompson result.json from before the rounds recorded their grasps says so.
    thompson.save(tmp_path / "older")
    older = thompson.to_dict()
    for entry in older["rounds"]:
        del entry["grasps"]
    (tmp_path / "older" / "result.json").write_text(json.dumps(older))
    restored = grasp.load(tmp_path / "older")
    assert (restored.matrix == thompson.matrix).all()
    with pytest.raises(grasp.InvalidResult, match="predates the rounds' grasps"):
        restored.evaluated


def test_per_grasp_arrays_are_result_json_and_counts_are_signed():
    result = grasp.plan(grasp.Part.from_file(L_BRACKET), perturbations=30)
    entries = result.to_dict()["grasps"]
    assert result.contact.tolist() == [e["contact"] for e in entries]
    assert result.approach.tolist() == [e["approach"] for e in entries]
    assert result.phi_deg.tolist() == [e["phi_deg"] for e in entries]
    assert result.edge.tolist() == [e["edge"] for e in entries]
    assert result.nominal_success.tolist() == [e["nominal_success"] for e in entries]
    assert result.successes.dtype == np.int64 and result.trials.dtype == np.int64
    failures = result.successes - result.trials
    assert (failures <= 0).all() and failures.min() < 0
    assert result.strategy == "uniform"


def test_to_pandas_is_one_row_per_grasp():
    pandas = pytest.importorskip("pandas")
    result = grasp.plan(grasp.Part.from_file(L_BRACKET), perturbations=30)
    frame = result.to_pandas()
    assert isinstance(frame, pandas.DataFrame)
    assert frame.index.name == "grasp" and len(frame) == len(result.q)
    assert frame["q"].tolist() == result.q.tolist()
    assert frame.loc[result.best, "q"] == result.q_star


# Stopping ----------------------------------------------------------------------------------


def test_a_race_progress_bar_completes():
    seen = []
    grasp.plan(
        grasp.Part.from_file(L_BRACKET),
        strategy="race",
        max_perturbations=50_000,
        progress=lambda done, total: seen.append((done, total)),
    )
    done, total = seen[-1]
    assert done == total < 50_000, seen[-3:]


def test_a_callback_returning_false_or_raising_stops_the_run():
    part = grasp.Part(L_OUTLINE)
    calls = []

    def declines(done, total):
        calls.append(done)
        return False

    started = time.monotonic()
    with pytest.raises(grasp.Stopped, match="returned False"):
        grasp.plan(part, perturbations=20_000_000, matrix=False, progress=declines)
    assert len(calls) == 1, "nothing is reported after the stop"

    def raises(done, total):
        raise KeyError("enough")

    with pytest.raises(KeyError, match="enough"):
        grasp.plan(part, perturbations=20_000_000, matrix=False, progress=raises)
    # Both runs stopped at their first report, not after 20 M perturbations (minutes).
    assert time.monotonic() - started < 60
    # Returning None (no return statement) or True goes on.
    assert grasp.plan(part, perturbations=50, progress=lambda d, t: None).best is not None


INTERRUPTED = textwrap.dedent(
    """
    import signal, sys, time
    # A test runner may start us with SIGINT ignored; Python's own handler, as in a terminal.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    import grasp
    part = grasp.Part({outline})
    print("started", flush=True)
    try:
        grasp.{call}
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        sys.exit(0)
    print("finished", flush=True)
    """
)


def interrupt(call: str) -> float:
    """Run `call` in a Python of its own, SIGINT it once it is under way: the seconds it took
    to stop."""
    script = INTERRUPTED.format(outline=L_OUTLINE, call=call)
    process = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True
    )
    try:
        assert process.stdout.readline().strip() == "started"
        time.sleep(1.5)
        assert process.poll() is None, "the run ended before the signal"
        sent = time.monotonic()
        process.send_signal(signal.SIGINT)
        out, _ = process.communicate(timeout=30)
        stopped = time.monotonic() - sent
    finally:
        process.kill()
    assert out.strip() == "interrupted", out
    assert process.returncode == 0
    return stopped


def test_ctrl_c_stops_a_plan_within_a_second():
    assert interrupt("plan(part, perturbations=50_000_000, matrix=False, threads=1)") < 1.0
    assert interrupt("plan(part, perturbations=50_000_000, matrix=False)") < 1.0


def test_ctrl_c_stops_a_plan_on_workers_within_a_second():
    with grasp.LocalCluster(2) as cluster:
        call = (
            f"plan(part, perturbations=50_000_000, matrix=False, workers={cluster.workers!r}, "
            f"token_file={str(cluster.token_file)!r})"
        )
        assert interrupt(call) < 1.0
        # The workers are free again: the dropped plan's shards were cancelled.
        assert grasp.plan(grasp.Part(L_OUTLINE), perturbations=20, **cluster.keywords).best is not None


def test_ctrl_c_stops_a_simulation_within_a_second():
    assert interrupt("simulate(part, perturbations=100_000, threads=1)") < 1.0


# Simulation --------------------------------------------------------------------------------


def test_a_simulation_is_the_command_lines(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    result = grasp.simulate(part, grasps=[2, 5], perturbations=4, seed=3, threads=1)
    out = tmp_path / "cli"
    subprocess.run(
        [str(GRASP_BIN), "simulate", str(L_BRACKET), "--grasp", "2,5", "-n", "4", "--seed", "3",
         "--out", str(out), "-q"],
        check=True,
    )
    expected = json.loads((out / "simulation.json").read_text())
    assert without_run(result.to_dict()) == without_run(expected)
    assert result.ids.tolist() == [2, 5]
    assert result.rate.tolist() == [g["rate"] for g in expected["grasps"]]
    assert result.interval95.shape == (2, 2)
    assert result.successes.dtype == np.int64
    copied = pickle.loads(pickle.dumps(result))
    assert copied.to_json() == result.to_json()
    # One grasp: its motion pictures, saved all together.
    single = grasp.simulate(part, grasps=[2], perturbations=2)
    assert "<svg" in single._repr_svg_()
    single.save(tmp_path / "single")
    assert sorted(p.name for p in (tmp_path / "single").iterdir()) == [
        "motion-animated.svg", "motion.svg", "simulation.json"
    ]


def test_a_simulation_through_workers_or_a_coordinator_is_the_in_process_one(coordinator):
    url, token_file = coordinator
    part = grasp.Part.from_file(L_BRACKET)
    local = grasp.simulate(part, grasps=[1, 4, 7], perturbations=6, seed=4)
    address = url.removeprefix("http://")
    with grasp.LocalCluster(2) as cluster:
        for mode in ("sync", "backup"):
            seen = []
            workers = grasp.simulate(
                part, grasps=[1, 4, 7], perturbations=6, seed=4, shard_size=2, mode=mode,
                progress=lambda done, total: seen.append((done, total)), **cluster.keywords,
            )
            assert without_run(workers.to_dict()) == without_run(local.to_dict()), mode
            assert workers.to_dict()["run"]["workers"] >= 1
            assert seen[-1] == (6, 6)
        # A stop through workers: the callback declines, the workers are freed.
        with pytest.raises(grasp.Stopped):
            grasp.simulate(
                part, perturbations=100_000, shard_size=2, progress=lambda done, total: False,
                **cluster.keywords,
            )
        again = grasp.simulate(part, grasps=[1], perturbations=2, seed=4, **cluster.keywords)
        assert again.trials.tolist() == [2]
    remote = grasp.simulate(
        part, grasps=[1, 4, 7], perturbations=6, seed=4, coordinator=url, token_file=token_file,
    )
    assert without_run(remote.to_dict()) == without_run(local.to_dict())
    # One grasp through the coordinator comes with its motion pictures.
    single = grasp.simulate(
        part, grasps=[4], perturbations=2, coordinator=url, token_file=token_file,
    )
    assert "<svg" in single._repr_svg_()
    with pytest.raises(grasp.InvalidParameter, match="coordinator and workers exclude"):
        grasp.simulate(part, coordinator=url, workers=[address])
    with pytest.raises(grasp.InvalidParameter, match='invalid mode = "async"'):
        grasp.simulate(part, mode="async", workers=[address])
    with pytest.raises(grasp.InvalidParameter, match="mode"):
        grasp.simulate(part, mode="fast")
    with pytest.raises(grasp.ClusterError):
        grasp.simulate(part, perturbations=2, workers=["127.0.0.1:1"], resolve_timeout=1)


# Studies -----------------------------------------------------------------------------------


def test_the_convergence_study_is_the_command_lines(tmp_path):
    import csv

    result = grasp.plan(grasp.Part.from_file(L_BRACKET), perturbations=150, seed=1)
    study = result.convergence()
    subprocess.run(
        [str(GRASP_BIN), "study", "convergence", "--parts", str(L_BRACKET), "-n", "150",
         "--seed", "1", "--out", str(tmp_path), "-q"],
        check=True,
    )
    with open(tmp_path / "convergence.csv") as rows:
        expected = list(csv.DictReader(rows))
    assert study["n"].tolist() == [int(r["n"]) for r in expected]
    assert study["best"].tolist() == [int(r["best"]) for r in expected]
    assert [f"{q:.6f}" for q in study["q_star"]] == [r["q_star"] for r in expected]
    assert study["q_star"][-1] == result.q_star
    # The summary's "g* settles at" and "rule stops at" columns.
    row = (tmp_path / "summary.md").read_text().splitlines()[2].split("|")
    assert (str(study["settles_at"]), str(study["stops_at"])) == (row[3].strip(), row[4].strip())
    assert result.convergence(min_perturbations=1_000)["stops_at"] is None
    # Q* read at prefix k is a plan of k perturbations.
    shorter = grasp.plan(grasp.Part.from_file(L_BRACKET), perturbations=40, seed=1)
    assert study["q_star"][39] == shorter.q_star


def test_the_adaptive_study_is_the_command_lines(tmp_path):
    import csv

    part = grasp.Part.from_file(L_BRACKET)
    result = grasp.plan(part, perturbations=30, seed=1, dc=0.06, rho=6, angles=5)
    subprocess.run(
        [str(GRASP_BIN), "study", "adaptive", "--parts", str(L_BRACKET), "-n", "30", "--sets", "1",
         "--elimination", "0.5,0.9", "--seed", "1", "--out", str(tmp_path), "-q"],
        check=True, stdout=subprocess.DEVNULL,
    )
    with open(tmp_path / "adaptive.csv") as rows:
        expected = list(csv.DictReader(rows))
    assert len(expected) == 29 * 2
    for row in expected:
        cell = result.elimination(int(row["m1"]), float(row["r"]))
        for key in ("eta_hat", "expected", "worst"):
            assert f"{cell[key]:.6f}" == row[key], (row, cell)
    assert result.elimination(5, 0.0) == {"expected": 1.0, "worst": 1.0, "eta_hat": 1.0}


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda r: r.convergence(change=0.0), grasp.InvalidParameter, "invalid change = 0"),
        (lambda r: r.convergence(window=0), grasp.InvalidParameter, "invalid window = 0"),
        (lambda r: r.elimination(0, 0.5), grasp.InvalidParameter, "invalid m1 = 0: from 1 to 29"),
        (lambda r: r.elimination(30, 0.5), grasp.InvalidParameter, "invalid m1 = 30"),
        (lambda r: r.elimination(3, 1.0), grasp.InvalidParameter, "invalid elimination = 1"),
        (lambda r: r.elimination(3, float("nan")), grasp.InvalidParameter, "invalid elimination"),
        (lambda r: r.elimination(-1, 0.5), grasp.InvalidParameter, "invalid m1 = -1"),
        (lambda r: r.convergence(window=-3), grasp.InvalidParameter, "invalid window = -3"),
        (lambda r: r.convergence(min_perturbations=-1), grasp.InvalidParameter,
         "invalid min_perturbations = -1"),
    ],
)
def test_bad_study_arguments_name_the_problem(call, error, message):
    result = grasp.plan(grasp.Part(L_OUTLINE), perturbations=30)
    with pytest.raises(error, match=message):
        call(result)


def test_the_studies_need_a_uniform_plan_with_its_matrix():
    part = grasp.Part(L_OUTLINE)
    for partial in (
        grasp.plan(part, schedule=[10, 20], elimination=0.5),
        grasp.plan(part, strategy="race", max_perturbations=400, epsilon=0.1),
    ):
        with pytest.raises(grasp.InvalidParameter, match="every grasp on every perturbation"):
            partial.convergence()
        with pytest.raises(grasp.InvalidParameter, match="every grasp on every perturbation"):
            partial.elimination(2, 0.5)
    with pytest.raises(grasp.InvalidParameter, match="matrix=False"):
        grasp.plan(part, perturbations=10, matrix=False).convergence()


@pytest.mark.parametrize(
    "keywords, message",
    [
        ({"grasps": [10_000]}, "invalid grasps: 10000 is not a candidate id"),
        ({"grasps": []}, "invalid grasps: an empty list"),
        ({"perturbations": 0}, "invalid perturbations = 0"),
        ({"perturbations": -2}, "invalid perturbations = -2"),
        ({"time_step": -1.0}, "time_step"),
        ({"sim_config": {"no_such_constant": 1}}, "invalid sim_config: unknown field"),
        ({"vertex_sigma": 3.0}, "vertex_sigma = 3 R_max"),
    ],
)
def test_bad_simulations_name_the_problem(keywords, message):
    with pytest.raises(grasp.InvalidParameter, match=message):
        grasp.simulate(grasp.Part(L_OUTLINE), **keywords)
    with pytest.raises(TypeError, match="unexpected keyword argument 'strategy'"):
        grasp.simulate(grasp.Part(L_OUTLINE), strategy="race")
    # The model's margins and closure rules are plan's: physics has none.
    with pytest.raises(TypeError, match="unexpected keyword argument 'length_margin'"):
        grasp.simulate(grasp.Part(L_OUTLINE), length_margin=0.1)
    with pytest.raises(TypeError, match="unexpected keyword argument 'slip_closure'"):
        grasp.inspect(grasp.Part(L_OUTLINE), slip_closure=True)


def test_ctrl_c_while_following_a_coordinator_cancels_the_job(coordinator):
    url, token_file = coordinator
    call = (
        f"plan(part, perturbations=50_000_000, matrix=False, coordinator={url!r}, "
        f"token_file={str(token_file)!r})"
    )
    assert interrupt(call) < 1.0
    # The job the interrupted call submitted was cancelled, not left running.
    deadline = time.monotonic() + 10
    while True:
        states = [job["state"] for job in grasp.jobs(coordinator=url, token_file=token_file)]
        if states == ["cancelled"] or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert states == ["cancelled"], states


# Local workers -----------------------------------------------------------------------------


def test_a_local_cluster_plans_the_in_process_numbers_and_stops_its_workers():
    import socket

    part = grasp.Part.from_file(L_BRACKET)
    expected = grasp.plan(part, perturbations=120)
    with grasp.LocalCluster(3) as cluster:
        assert len(cluster.workers) == 3
        assert all(w.startswith("127.0.0.1:") for w in cluster.workers)
        result = grasp.plan(part, perturbations=120, shard_size=10, **cluster.keywords)
        # The workers require the cluster's token.
        with pytest.raises(grasp.ClusterError):
            grasp.plan(part, perturbations=10, workers=cluster.workers, resolve_timeout=2)
        addresses = cluster.workers
    assert without_run(result.to_dict())["grasps"] == without_run(expected.to_dict())["grasps"]
    assert cluster.workers == []
    for address in addresses:
        host, port = address.split(":")
        with pytest.raises(OSError):
            socket.create_connection((host, int(port)), timeout=2).close()


def test_a_local_cluster_runs_a_given_worker_binary_or_says_it_is_missing():
    worker = Path(os.environ.get("GRASP_WORKER_BIN", ROOT / "target" / "release" / "grasp-worker"))
    part = grasp.Part(L_OUTLINE)
    with grasp.LocalCluster(2, binary=worker) as cluster:
        assert grasp.plan(part, perturbations=50, **cluster.keywords).q.tolist() == grasp.plan(
            part, perturbations=50
        ).q.tolist()
    with pytest.raises(grasp.ClusterError, match="no grasp-worker executable at no-such-worker"):
        grasp.LocalCluster(1, binary="no-such-worker")
    with pytest.raises(grasp.ClusterError, match="no grasp-worker executable"):
        grasp.LocalCluster(1, binary="/nonexistent/grasp-worker")
    with pytest.raises(grasp.InvalidParameter, match="n_workers = 0"):
        grasp.LocalCluster(0)


def test_the_stub_names_what_the_module_has():
    import ast

    stub = ast.parse((ROOT / "python" / "grasp.pyi").read_text())
    declared = {}
    for node in stub.body:
        if isinstance(node, ast.ClassDef):
            declared[node.name] = {
                item.name for item in node.body if isinstance(item, ast.FunctionDef)
            } - {"__init__", "__eq__", "__enter__", "__exit__"}
        elif isinstance(node, ast.FunctionDef):
            declared[node.name] = set()
    # Public names, but for the extension module itself where the package wraps it.
    public = {
        name
        for name in dir(grasp)
        if not name.startswith("_") and not isinstance(getattr(grasp, name), type(grasp))
    }
    aliases = {"ArrayLike2", "Tolerance"}
    assert public == set(declared), sorted(public ^ set(declared))
    for name, members in declared.items():
        missing = {m for m in members if not hasattr(getattr(grasp, name), m)}
        assert not missing, f"{name} lacks {missing}"
    assert aliases.isdisjoint(public)


def test_the_notebook_example_runs(tmp_path):
    pytest.importorskip("matplotlib")
    example = ROOT / "docs" / "python-example.py"
    done = subprocess.run(
        [sys.executable, str(example), str(tmp_path)], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "python-whisker.png").read_bytes().startswith(b"\x89PNG")
    assert grasp.load(tmp_path / "l-bracket-plan").best is not None


# Inspection --------------------------------------------------------------------------------


def test_inspect_is_the_command_lines_and_its_samples_are_the_plans(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    seen = grasp.inspect(part, samples=100, seed=4)
    done = subprocess.run(
        [str(GRASP_BIN), "inspect", str(L_BRACKET), "--json", "--seed", "4", "--out",
         str(tmp_path / "inspect")],
        check=True, capture_output=True, text=True,
    )
    expected = json.loads(done.stdout)
    for key in ["area", "r_max", "d_max", "jaw_width"]:
        assert seen[key] == expected[key], key
    assert list(seen["com"]) == expected["com"] and list(seen["centroid"]) == expected["centroid"]
    assert seen["sigmas"] == (expected["vertex_sigma"], expected["com_sigma"])
    assert len(seen["candidates"]["contact"]) == expected["candidates"]
    assert int(seen["valid"].sum()) == expected["perturbations"]["valid"]
    assert seen["samples"].shape == (100, 6, 2) and seen["sample_com"].shape == (100, 2)
    # The candidates are the plan's; the samples spread about the nominal outline by sigma.
    result = grasp.plan(part, perturbations=10, seed=4)
    assert seen["candidates"]["contact"].tolist() == result.contact.tolist()
    assert seen["candidates"]["phi_deg"].tolist() == result.phi_deg.tolist()
    spread = (seen["samples"] - part.vertices).std()
    assert 0.5 * part.sigmas[0] < spread < 2 * part.sigmas[0]
    # A different seed, different samples; the same seed, the same.
    assert not np.array_equal(grasp.inspect(part, samples=5, seed=5)["samples"], seen["samples"][:5])
    assert np.array_equal(grasp.inspect(part, samples=5, seed=4)["samples"], seen["samples"][:5])
    with pytest.raises(grasp.InvalidParameter, match="invalid samples = 1000000"):
        grasp.inspect(part, samples=1_000_000)
    with pytest.raises(TypeError, match="unexpected keyword argument 'perturbations'"):
        grasp.inspect(part, perturbations=5)


def test_tolerance_bounds_are_the_command_lines(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    bounds = grasp.tolerance(part, grasp=7, perturbations=200, sweep_steps=4)
    out = tmp_path / "cli"
    subprocess.run(
        [str(GRASP_BIN), "tolerance", str(L_BRACKET), "--grasp", "7", "-n", "200",
         "--sweep-steps", "4", "--out", str(out)],
        check=True, capture_output=True,
    )
    assert bounds == json.loads((out / "tolerance.json").read_text())
    # Without a grasp, the best of a plan of plan_perturbations; a Gaussian COM is bounded too.
    best = grasp.tolerance(part, perturbations=100, plan_perturbations=50, com="gaussian", sweep_steps=2)
    planned = grasp.plan(part, perturbations=50)
    assert json.dumps(best).count('"com"') >= 1
    assert str(planned.best) in json.dumps(best)
    for keywords, message in [
        ({"threshold": 1.5}, "threshold"),
        ({"com": "median"}, 'invalid com = "median"'),
        ({"sweep_steps": 0}, "sweep_steps 0 at least 1"),
        ({"grasp": 10_000}, "10000"),
    ]:
        with pytest.raises(grasp.InvalidParameter, match=message):
            grasp.tolerance(part, **keywords)


def test_optimised_tolerances_are_the_command_lines(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    cost = {
        "default": {"model": {"reciprocal": {"a": 0, "b": 1}},
                    "min_sigma": {"fraction_of_r_max": 0.002}, "max_sigma": {"fraction_of_r_max": 0.2}},
        "vertices": [{"vertex": 2, "model": {"exponential": {"a": 1, "b": 5, "c": 0.5}},
                      "min_sigma": {"absolute": 0.1}, "max_sigma": {"absolute": 4}}],
    }
    small = {"perturbations": 200, "check_perturbations": 500, "rungs": 6}
    found = grasp.optimise_tolerances(part, 0.8, grasp=7, cost=cost, **small)
    cost_file = tmp_path / "cost.json"
    cost_file.write_text(json.dumps(cost))
    out = tmp_path / "cli"
    subprocess.run(
        [str(GRASP_BIN), "tolerance", "optimise", str(L_BRACKET), "--target", "0.8", "--grasp", "7",
         "--cost", str(cost_file), "-n", "200", "--check-perturbations", "500", "--rungs", "6",
         "--out", str(out)],
        check=True, capture_output=True,
    )
    written = json.loads((out / "allocation.json").read_text())
    for f in (found, written):
        f.pop("elapsed_ms")
        f.pop("cost_file")
    assert found == written
    assert found["reachable"] and found["cost"]["found"] <= found["cost"]["base"]
    for keywords, message in [
        ({"target": 1.5}, "invalid target"),
        ({"target": 0.8, "rungs": 0}, "invalid rungs"),
        ({"target": 0.8, "com": "median"}, 'invalid com = "median"'),
        ({"target": 0.8, "cost": {"default": {}}}, "invalid cost: missing field `model`"),
        ({"target": 0.8, "cost": {**cost, "volume": 1}}, "volume"),
        ({"target": 0.8, "grasp": 10_000}, "10000"),
        ({}, "a target or a failure_cost"),
        ({"target": 0.8, "failure_cost": 3}, "a target or a failure_cost"),
        ({"failure_cost": -1}, "invalid failure cost = -1"),
        ({"failure_cost": 3, "volume": 0}, "invalid volume = 0"),
        ({"target": 0.8, "volume": 10}, "volume needs a failure_cost"),
    ]:
        with pytest.raises(grasp.InvalidParameter, match=message):
            grasp.optimise_tolerances(part, **keywords)


def test_optimised_tolerances_through_workers_are_the_in_process_ones():
    part = grasp.Part.from_file(L_BRACKET)
    # With a cost for the COM too: its tolerance is chosen beside the vertices'.
    cost = {
        "default": {"model": {"reciprocal": {"a": 0, "b": 1}},
                    "min_sigma": {"fraction_of_r_max": 0.002}, "max_sigma": {"fraction_of_r_max": 0.2}},
        "com": {"model": {"reciprocal": {"a": 0, "b": 10}},
                "min_sigma": {"fraction_of_r_max": 0.007}, "max_sigma": {"fraction_of_r_max": 0.7}},
    }
    small = {"perturbations": 200, "check_perturbations": 500, "rungs": 6, "grasp": 7, "cost": cost}
    here = grasp.optimise_tolerances(part, 0.8, **small)
    assert here["workers"] == 0 and here["com"]["sigma"] == here["com_sigma"]
    with grasp.LocalCluster(2) as cluster:
        there = grasp.optimise_tolerances(part, 0.8, shard_size=64, **small, **cluster.keywords)
        backup = grasp.optimise_tolerances(part, 0.8, shard_size=64, mode="backup", **small,
                                           **cluster.keywords)
    assert there["workers"] == 2
    for f in (here, there, backup):
        for key in ("elapsed_ms", "evaluations", "workers"):
            f.pop(key)
    assert there == here and backup == here
    for keywords, message in [
        ({"mode": "async"}, 'invalid mode = "async"'),
        ({"mode": "backup"}, "give workers or workers_dns"),
        ({"workers": ["127.0.0.1:1"], "shard_size": 0}, "shard"),
    ]:
        with pytest.raises(grasp.InvalidParameter, match=message):
            grasp.optimise_tolerances(part, 0.8, **small, **keywords)


def test_the_failure_cost_optimum_is_the_command_lines(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    small = {"perturbations": 200, "check_perturbations": 500, "rungs": 6}
    found = grasp.optimise_tolerances(part, failure_cost=20.0, volume=1000, grasp=7, **small)
    out = tmp_path / "cli"
    subprocess.run(
        [str(GRASP_BIN), "tolerance", "optimise", str(L_BRACKET), "--failure-cost", "20",
         "--volume", "1000", "--grasp", "7", "-n", "200", "--check-perturbations", "500",
         "--rungs", "6", "--out", str(out)],
        check=True, capture_output=True,
    )
    written = json.loads((out / "allocation.json").read_text())
    for f in (found, written):
        f.pop("elapsed_ms")
    assert found == written
    assert found["objective"] == "failure_cost" and found["target"] is None
    assert found["certified"] is None
    expected = found["expected"]
    assert expected["volume"] == 1000
    # The result is no dearer per part than either start (on the certificate's perturbations,
    # up to the noise of an estimate the search did not choose on).
    assert expected["found"]["total"] <= 1.05 * min(expected["base"]["total"], expected["tightest"]["total"])
    assert expected["found"]["batch_total"] == pytest.approx(1000 * expected["found"]["total"])
    assert [p["steps"] for p in found["path"]] == sorted(p["steps"] for p in found["path"])


def test_negative_counts_and_ids_are_invalid_parameters_everywhere():
    part = grasp.Part(L_OUTLINE)
    for call, message in [
        (lambda: grasp.inspect(part, samples=-1), "invalid samples = -1"),
        (lambda: grasp.simulate(part, grasps=[-1]), "invalid grasps = \\[-1\\]"),
        (lambda: grasp.tolerance(part, grasp=-2), "invalid grasp = -2"),
        (lambda: grasp.simulate(part, threads=-1), "invalid threads = -1"),
    ]:
        with pytest.raises(grasp.InvalidParameter, match=message):
            call()
