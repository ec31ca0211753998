"""The Python package against the command line it wraps: the same numbers, arrays of the
documented shapes and dtypes, and an exception naming the problem for every bad input."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import grasp
from conftest import announced, coordinator_command

ROOT = Path(__file__).resolve().parents[2]
L_BRACKET = ROOT / "examples" / "parts" / "l-bracket.json"
GRASP_BIN = Path(os.environ.get("GRASP_BIN", ROOT / "target" / "release" / "grasp"))


def without_run(result: dict) -> dict:
    """result.json without its run section (timings, threads, host)."""
    return {key: value for key, value in result.items() if key != "run"}


def cli_plan(tmp_path: Path, *flags: str) -> dict:
    out = tmp_path / "cli"
    subprocess.run(
        [str(GRASP_BIN), "plan", str(L_BRACKET), "--out", str(out), "-q", *flags],
        check=True,
        capture_output=True,
    )
    return json.loads((out / "result.json").read_text())


def test_results_are_the_command_lines_for_the_same_seed(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    result = grasp.plan(part, perturbations=60, seed=7, rho=2.0, mu=0.6)
    expected = cli_plan(tmp_path, "-n", "60", "--seed", "7", "--rho", "2", "--mu", "0.6")
    assert without_run(result.to_dict()) == without_run(expected)
    best = expected["best"]
    assert result.best == best["id"]
    assert result.q_star == pytest.approx(best["q"], abs=0.0)
    # The default plan is the CLI's default plan (N = 100, seed 1).
    assert without_run(grasp.plan(part).to_dict()) == without_run(cli_plan(tmp_path))


def test_the_gripper_is_the_command_lines_and_its_stroke_reaches_the_model(tmp_path):
    part = grasp.Part.from_file(L_BRACKET)
    short = grasp.plan(part, perturbations=30, stroke=0.3, jaw_depth_abs=3.0)
    expected = cli_plan(tmp_path, "-n", "30", "--stroke", "0.3", "--jaw-depth-abs", "3")
    assert without_run(short.to_dict()) == without_run(expected)
    recorded = short.to_dict()["parameters"]["gripper"]
    assert recorded["stroke"] == {"fraction_of_r_max": 0.3}
    assert recorded["jaw_depth"] == {"absolute": 3.0}
    # A shorter stroke fails pushes the default one makes (docs/model.md, "The gripper").
    default = grasp.plan(part, perturbations=30)
    assert short.successes.sum() < default.successes.sum()
    # A gripper dict, a part file's gripper and the keywords, field by field.
    spec = json.loads(L_BRACKET.read_text())
    spec["gripper"] = {"stroke": {"fraction_of_r_max": 0.3}, "mu": 0.5}
    gripped = tmp_path / "gripped.json"
    gripped.write_text(json.dumps(spec))
    from_part = grasp.plan(grasp.Part.from_file(gripped), perturbations=30, mu=0.7,
                           gripper={"jaw_depth": {"absolute": 3.0}})
    assert np.array_equal(from_part.successes, short.successes)
    assert from_part.to_dict()["parameters"]["gripper"] == recorded
    # A part built in Python carries its gripper as a part file would, through pickling too.
    import pickle
    built = grasp.Part(np.array(spec["vertices"]), com=spec.get("com"), name="l-bracket",
                       gripper={"stroke": {"fraction_of_r_max": 0.3}, "mu": 0.5})
    assert built.gripper == {"stroke": {"fraction_of_r_max": 0.3}, "mu": 0.5}
    assert pickle.loads(pickle.dumps(built)).gripper == built.gripper
    assert grasp.Part.from_file(L_BRACKET).gripper is None
    with pytest.raises(grasp.InvalidParameter, match="invalid gripper: invalid stroke = 0"):
        grasp.Part(np.array(spec["vertices"]), gripper={"stroke": {"fraction_of_r_max": 0.0}})


def test_a_physics_plan_is_the_command_lines_here_and_through_a_worker(tmp_path, worker):
    part = grasp.Part.from_file(L_BRACKET)
    flags = dict(strategy="race", max_perturbations=12, batch=4, rho=0.4)
    physics = grasp.plan(part, judge="physics", **flags)
    expected = cli_plan(tmp_path, "--judge", "physics", "--strategy", "race",
                        "--max-perturbations", "12", "--batch", "4", "--rho", "0.4")
    def reproducible(result: dict) -> dict:
        result = without_run(result)
        result["physics"] = {k: v for k, v in result["physics"].items() if k != "simulation_ms"}
        return result
    assert reproducible(physics.to_dict()) == reproducible(expected)
    assert physics.physics_best == expected["physics"]["best"]["id"]
    assert physics.p.shape == physics.q.shape and physics.p.dtype == np.float64
    assert physics.p_interval95.shape == (len(physics.q), 2)
    simulated = ~np.isnan(physics.p)
    assert np.array_equal(physics.model_error,
                          simulated & (physics.q > physics.p_interval95[:, 1]))
    address, token_file = worker
    remote = grasp.plan(part, judge="physics", workers=[address], token_file=token_file,
                        shard_size=5, **flags)
    assert reproducible(remote.to_dict()) == reproducible(physics.to_dict())
    model_only = grasp.plan(part, perturbations=10, rho=0.4)
    assert model_only.p is None and model_only.physics_best is None
    with pytest.raises(grasp.InvalidParameter, match="invalid judge"):
        grasp.plan(part, judge="oracle")
    with pytest.raises(grasp.InvalidParameter, match="go with judge"):
        grasp.plan(part, time_step=0.001)
    with pytest.raises(grasp.InvalidParameter, match="time_step"):
        grasp.plan(part, judge="physics", time_step=-1.0)
    with pytest.raises(grasp.InvalidParameter, match="at most 20,000,000 simulations"):
        grasp.plan(part, judge="physics", perturbations=1_000_000)


def test_results_do_not_depend_on_threads():
    part = grasp.Part.from_file(L_BRACKET)
    one = grasp.plan(part, perturbations=40, threads=1)
    two = grasp.plan(part, perturbations=40, threads=2)
    assert without_run(one.to_dict()) == without_run(two.to_dict())
    assert np.array_equal(one.matrix, two.matrix)


def test_arrays_have_the_documented_shapes_and_dtypes():
    part = grasp.Part.from_file(L_BRACKET)
    result = grasp.plan(part, perturbations=30)
    grasps = len(result.to_dict()["grasps"])
    for name, dtype in [
        ("q", np.float64),
        ("q_lower95", np.float64),
        ("successes", np.int64),
        ("trials", np.int64),
    ]:
        values = getattr(result, name)
        assert values.shape == (grasps,), name
        assert values.dtype == dtype, name
    matrix = result.matrix
    assert matrix.shape == (30, grasps)
    assert matrix.dtype == np.bool_
    assert np.array_equal(matrix.sum(axis=0), result.successes)
    assert np.all(result.trials == 30)
    assert np.allclose(result.q, result.successes / result.trials)
    assert result.q_star == result.q.max()
    assert result.q[result.best] == result.q_star
    assert part.vertices.shape == (6, 2) and part.vertices.dtype == np.float64


def test_a_part_from_python_is_the_part_from_its_file():
    spec = json.loads(L_BRACKET.read_text())
    part = grasp.Part(
        [tuple(v) for v in spec["vertices"]],
        com=tuple(spec["com"]) if "com" in spec else None,
        tolerance=spec.get("tolerance"),
        name=spec["name"],
        description=spec.get("description"),
    )
    from_file = grasp.Part.from_file(L_BRACKET)
    assert np.array_equal(part.vertices, from_file.vertices)
    assert part.com == from_file.com
    assert without_run(grasp.plan(part, perturbations=20).to_dict()) == without_run(
        grasp.plan(from_file, perturbations=20).to_dict()
    )
    # The tolerance keywords replace the part's, as the CLI's flags do.
    tight = grasp.plan(part, perturbations=20, vertex_sigma=0.0, com_sigma=0.0)
    assert tight.to_dict()["part"]["tolerance"]["vertex_sigma"] == {"fraction_of_r_max": 0.0}


def test_save_writes_the_command_lines_files(tmp_path):
    result = grasp.plan(grasp.Part.from_file(L_BRACKET), perturbations=20)
    out = tmp_path / "out"
    result.save(out)
    saved = json.loads((out / "result.json").read_text())
    assert without_run(saved) == without_run(json.loads(result.to_json()))
    svg = (out / "whisker.svg").read_text()
    assert "<svg" in svg and svg == result._repr_svg_()
    # A folder that is a file: an error, and nothing written.
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    with pytest.raises(OSError):
        result.save(blocker)
    assert blocker.read_text() == ""


def test_bad_parts_raise_invalid_part(tmp_path):
    with pytest.raises(grasp.InvalidPart, match="vertices"):
        grasp.Part([(0, 0), (1, 0)])
    with pytest.raises(grasp.InvalidPart, match="self-intersect|simple|intersect"):
        grasp.Part([(0, 0), (1, 1), (1, 0), (0, 1)])
    with pytest.raises(grasp.InvalidParameter, match="vertex_sigma"):
        grasp.Part(
            [(0, 0), (1, 0), (0, 1)],
            tolerance={"vertex_sigma": {"fraction_of_r_max": -1}, "com_sigma": {"absolute": 0}},
        )
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(grasp.InvalidPart, match="bad.json is not a valid part"):
        grasp.Part.from_file(bad)
    with pytest.raises(OSError, match="no such file"):
        grasp.Part.from_file(tmp_path / "missing.json")


@pytest.mark.parametrize(
    "keywords, message",
    [
        ({"perturbations": 0}, "at least one perturbation"),
        ({"rho": -1.0}, "rho"),
        ({"mu": -0.5}, "mu|friction"),
        ({"perturbations": 10, "schedule": [4, 4]}, "N must equal the sum of the schedule"),
        ({"jaw_width": 0.2, "jaw_width_abs": 5.0}, "jaw-width .*not both"),
        ({"angle_list": [0.0], "angles": 3}, "angle-list"),
        ({"angles": 10**12}, "at most 1000 approach angles"),
        ({"length_tolerance": 0.5}, "length-tolerance"),
        ({"max_attempts": 0}, "max-attempts"),
        ({"mode": "fastest"}, "fastest"),
        ({"mode": "backup"}, "need workers or a coordinator"),
        ({"mode": "async"}, "first"),
        ({"coordinator": "http://127.0.0.1:1", "workers": ["a:1"]}, "exclude each other"),
        ({"strategy": "race", "perturbations": 100}, "goes with strategy uniform"),
        ({"strategy": "race", "epsilon": -0.1}, "epsilon"),
        ({"epsilon": 0.1}, "goes with strategy race"),
        ({"strategy": "bandit"}, "one of uniform, elimination, race, thompson"),
        ({"strategy": "race", "top": 3}, "goes with strategy thompson"),
        ({"strategy": "thompson", "top": 0}, "top"),
        ({"elimination": 1.5}, "elimination"),
        ({"length_margin": -1.0}, "length-margin"),
        ({"vertex_sigma": -0.1}, "vertex_sigma"),
        ({"stroke": 0.0}, "invalid stroke = 0"),
        ({"stroke_abs": -1.0}, "invalid stroke-abs = -1"),
        ({"stroke": 1.0, "stroke_abs": 2.0}, "stroke.*not both"),
        ({"closing_force": float("nan")}, "closing-force"),
        ({"jaw_depth": 0.0}, "jaw-depth"),
        ({"gripper": {"strok": {"absolute": 1.0}}}, "unknown field `strok`"),
        ({"gripper": {"mu": -1.0}}, "invalid gripper: invalid mu = -1"),
    ],
)
def test_bad_parameters_raise_with_the_problem_named(keywords, message):
    part = grasp.Part.from_file(L_BRACKET)
    with pytest.raises((grasp.InvalidParameter, grasp.InvalidPart), match=message):
        grasp.plan(part, **keywords)


def test_keywords_are_checked_by_name_and_type():
    part = grasp.Part.from_file(L_BRACKET)
    # A misspelt keyword is refused, as Python refuses one for any function.
    with pytest.raises(TypeError, match="unexpected keyword argument 'perturbation'"):
        grasp.plan(part, perturbation=10)
    # A value of the wrong type names its keyword.
    with pytest.raises(TypeError, match="perturbations"):
        grasp.plan(part, perturbations="ten")
    # A value out of its type's range is a bad parameter, named.
    with pytest.raises(grasp.InvalidParameter, match="perturbations = -1"):
        grasp.plan(part, perturbations=-1)
    with pytest.raises(TypeError, match="workers"):
        grasp.plan(part, perturbations=5, workers="127.0.0.1:1")
    # None is the default, as for the command line's flags left out.
    assert grasp.plan(part, perturbations=5, seed=None, mode=None).best is not None


def test_a_plan_without_its_matrix_says_how_to_keep_it():
    result = grasp.plan(grasp.Part.from_file(L_BRACKET), perturbations=5, matrix=False)
    with pytest.raises(grasp.InvalidParameter, match="matrix=True"):
        result.matrix
    assert result.q.shape[0] > 0


def test_a_race_is_the_command_lines_race(tmp_path, coordinator):
    part = grasp.Part.from_file(L_BRACKET)
    flags = {"strategy": "race", "epsilon": 0.1, "batch": 25, "max_perturbations": 1500}
    result = grasp.plan(part, **flags)
    expected = cli_plan(
        tmp_path, "--strategy", "race", "--epsilon", "0.1", "--batch", "25",
        "--max-perturbations", "1500",
    )
    assert without_run(result.to_dict()) == without_run(expected)
    race = result.to_dict()["search"]["race"]
    assert race["leader"] == result.best
    assert int(result.trials.max()) <= race["perturbations"]
    assert int(result.trials.sum()) == race["evaluations"]
    assert race["certificate"] in ("best", "within-epsilon")
    url, token_file = coordinator
    remote = grasp.plan(part, coordinator=url, token_file=token_file, **flags)
    assert without_run(remote.to_dict()) == without_run(expected)


def test_thompson_sampling_is_the_command_lines(tmp_path, coordinator):
    part = grasp.Part.from_file(L_BRACKET)
    flags = {"strategy": "thompson", "top": 3, "batch": 10, "max_perturbations": 200}
    result = grasp.plan(part, **flags)
    expected = cli_plan(
        tmp_path, "--strategy", "thompson", "--top", "3", "--batch", "10",
        "--max-perturbations", "200",
    )
    assert without_run(result.to_dict()) == without_run(expected)
    thompson = result.to_dict()["search"]["thompson"]
    assert thompson["leader"] == result.best
    assert int(result.trials.sum()) == 3 * 200
    url, token_file = coordinator
    remote = grasp.plan(part, coordinator=url, token_file=token_file, **flags)
    assert without_run(remote.to_dict()) == without_run(expected)


def test_progress_is_reported_and_a_raising_callback_surfaces():
    part = grasp.Part.from_file(L_BRACKET)
    seen = []
    grasp.plan(part, perturbations=200, progress=lambda done, total: seen.append((done, total)))
    assert seen, "progress was reported"
    assert all(total == 200 for _, total in seen)
    assert [done for done, _ in seen] == sorted(done for done, _ in seen)
    assert seen[-1] == (200, 200)

    def broken(done, total):
        raise KeyError("from the callback")

    with pytest.raises(KeyError, match="from the callback"):
        grasp.plan(part, perturbations=50, progress=broken)


def test_a_job_through_a_real_worker_gives_the_in_process_numbers(worker):
    address, token_file = worker
    part = grasp.Part.from_file(L_BRACKET)
    local = grasp.plan(part, perturbations=50, seed=3)
    remote = grasp.plan(
        part, perturbations=50, seed=3, workers=[address], token_file=token_file, shard_size=7
    )
    assert without_run(remote.to_dict()) == without_run(local.to_dict())
    assert np.array_equal(remote.matrix, local.matrix)
    reports = remote.to_dict()["run"]["distributed"]["workers"]
    assert [r["address"] for r in reports] == [address]


def test_cluster_failures_raise_cluster_error(worker, tmp_path):
    address, _ = worker
    part = grasp.Part.from_file(L_BRACKET)
    wrong = tmp_path / "wrong"
    wrong.write_text("not-the-token")
    with pytest.raises(grasp.ClusterError, match="token"):
        grasp.plan(part, perturbations=5, workers=[address], token_file=wrong, resolve_timeout=2)
    with pytest.raises(grasp.ClusterError):
        grasp.plan(part, perturbations=5, workers=["127.0.0.1:1"], resolve_timeout=0.5)


@pytest.mark.parametrize(
    "keywords, message",
    [
        ({"workers": []}, "at least one host:port"),
        ({"workers": ["127.0.0.1:1"], "shard_size": 0}, "shard-size"),
        ({"workers": ["127.0.0.1:1"], "resolve_timeout": -1.0}, "resolve-timeout"),
        ({"workers": ["a:1"], "workers_dns": "b:1"}, "workers_dns"),
    ],
)
def test_bad_cluster_keywords_raise_with_the_flag_named(keywords, message):
    part = grasp.Part.from_file(L_BRACKET)
    with pytest.raises(grasp.InvalidParameter, match=message):
        grasp.plan(part, perturbations=5, **keywords)


def test_async_and_backup_modes_through_a_worker(worker):
    address, token_file = worker
    part = grasp.Part.from_file(L_BRACKET)
    local = grasp.plan(part, perturbations=40, seed=5)
    backup = grasp.plan(
        part, perturbations=40, seed=5, workers=[address], token_file=token_file,
        shard_size=10, mode="backup",
    )
    assert without_run(backup.to_dict()) == without_run(local.to_dict())
    first_two = grasp.plan(
        part, perturbations=40, seed=5, workers=[address], token_file=token_file,
        shard_size=10, mode="async", first=2,
    )
    used = first_two.to_dict()["run"]["distributed"]["async"]["used"]
    assert len(used) == 2, used
    assert int(first_two.trials.max()) == 20
    # The evaluated cells are the rows of the shards it used, on every grasp.
    evaluated = first_two.evaluated
    rows = np.zeros(40, dtype=bool)
    for first, end in used:
        rows[first:end] = True
    assert (evaluated == rows[:, None]).all()
    assert not (first_two.matrix & ~evaluated).any()


def test_a_job_through_a_coordinator_gives_the_in_process_numbers(coordinator, tmp_path):
    url, token_file = coordinator
    part = grasp.Part.from_file(L_BRACKET)
    local = grasp.plan(part, perturbations=60, seed=2, mu=0.6)
    seen = []
    remote = grasp.plan(
        part, perturbations=60, seed=2, mu=0.6, coordinator=url, token_file=token_file,
        shard_size=9, progress=lambda done, total: seen.append(done),
    )
    assert without_run(remote.to_dict()) == without_run(local.to_dict())
    assert remote.best == local.best and remote.q_star == local.q_star
    assert np.array_equal(remote.q, local.q) and np.array_equal(remote.trials, local.trials)
    # The matrix came by its own streamed call.
    assert remote.matrix.dtype == np.bool_
    assert np.array_equal(remote.matrix, local.matrix)
    assert seen and seen[-1] == 60
    remote.save(tmp_path / "remote")
    assert (tmp_path / "remote" / "whisker.svg").read_text() == remote._repr_svg_()
    with pytest.raises(grasp.ClusterError, match="token"):
        grasp.plan(part, perturbations=5, coordinator=url)
    with pytest.raises(grasp.ClusterError, match="cannot reach|coordinator"):
        grasp.plan(part, perturbations=5, coordinator="http://127.0.0.1:1")


DRAWINGS = ROOT / "examples" / "drawings"


def test_a_drawing_is_the_command_lines_import(tmp_path):
    drawing = DRAWINGS / "voron0-mid-panel.dxf"
    out = tmp_path / "mid.json"
    subprocess.run([str(GRASP_BIN), "import", str(drawing), "-o", str(out)], check=True, capture_output=True)
    from_cli = grasp.Part.from_file(out)
    part = grasp.Part.from_file(drawing)
    np.testing.assert_array_equal(part.vertices, from_cli.vertices)
    record = part.drawing
    assert record == json.loads(out.read_text())["drawing"]
    assert record["format"] == "dxf" and len(record["holes"]) == 10
    assert grasp.Part.from_file(L_BRACKET).drawing is None
    coarse = grasp.Part.from_file(drawing, arc_tolerance=1.0, tolerance={"vertex_sigma": {"absolute": 0.1}, "com_sigma": {"absolute": 1.0}})
    assert coarse.drawing["arc_tolerance"] == 1.0


def test_bad_drawings_and_drawing_keywords_raise_naming_the_problem(tmp_path):
    with pytest.raises(grasp.InvalidParameter, match="layer applies to drawings"):
        grasp.Part.from_file(L_BRACKET, layer="0")
    with pytest.raises(grasp.InvalidParameter, match="unknown units"):
        grasp.Part.from_file(DRAWINGS / "voron0-mid-panel.dxf", units="cm")
    with pytest.raises(grasp.InvalidPart, match="SOLID"):
        grasp.Part.from_file(DRAWINGS / "voron2-250-build-plate-sheet.dxf")
    svg = tmp_path / "two.svg"
    svg.write_text('<svg xmlns="http://www.w3.org/2000/svg" width="50mm" height="20mm" viewBox="0 0 50 20">'
                   '<rect id="a" width="10" height="10"/><rect id="b" x="20" width="10" height="10"/></svg>')
    with pytest.raises(grasp.InvalidPart, match="2 separate outlines"):
        grasp.Part.from_file(svg)
    assert grasp.Part.from_file(svg, outline="b").vertices.shape == (4, 2)
    with pytest.warns(UserWarning, match="does not state its length unit"):
        unitless = tmp_path / "u.svg"
        unitless.write_text('<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 10 10"><rect width="5" height="4"/></svg>')
        grasp.Part.from_file(unitless)


def test_the_grasp_database_lists_and_shows_jobs_from_a_store_and_a_coordinator(tmp_path, worker):
    address, token_file = worker
    store = tmp_path / "jobs.sqlite"
    with announced(*coordinator_command(address, token_file, str(store))) as listening:
        url = "http://" + listening
        part = grasp.Part.from_file(L_BRACKET)
        local = grasp.plan(part, perturbations=40, seed=5)
        remote = grasp.plan(part, perturbations=40, seed=5, coordinator=url, token_file=token_file)
        assert without_run(remote.to_dict()) == without_run(local.to_dict())
        listed = grasp.jobs(coordinator=url, token_file=token_file)
        assert [job["state"] for job in listed] == ["done"]
        assert listed == grasp.jobs(store=store)
        job_id = listed[0]["job_id"]
        assert listed[0]["evaluated"] == listed[0]["total"] == 40
        for shown in (grasp.job(job_id, store=store), grasp.job(job_id, coordinator=url, token_file=token_file)):
            assert shown["state"] == "done" and shown["error"] is None
            assert without_run(json.loads(shown["result_json"])) == without_run(local.to_dict())
        followed = grasp.follow(job_id, coordinator=url, token_file=token_file)
        assert followed["state"] == "done"
        assert json.loads(followed["result_json"]) == json.loads(grasp.job(job_id, store=store)["result_json"])
        assert grasp.jobs(store=store, state="failed") == []
        assert grasp.jobs(store=store, part_hash=listed[0]["part_hash"][:8]) == listed
        # The same job again is answered from the store; no_cache computes it anew.
        grasp.plan(part, perturbations=40, seed=5, coordinator=url, token_file=token_file)
        assert len(grasp.jobs(store=store)) == 1
        grasp.plan(part, perturbations=40, seed=5, coordinator=url, token_file=token_file, no_cache=True)
        assert len(grasp.jobs(store=store)) == 2
        with pytest.raises(grasp.InvalidParameter, match="state"):
            grasp.jobs(store=store, state="sleeping")
        with pytest.raises(grasp.InvalidParameter, match="one of store"):
            grasp.jobs()
        with pytest.raises(grasp.InvalidParameter, match="no job"):
            grasp.job("job-nope", store=store)
        with pytest.raises(grasp.InvalidParameter, match="not a grasp job store|no job store"):
            grasp.jobs(store=tmp_path / "absent.sqlite")
        with pytest.raises(grasp.InvalidParameter, match="reconnect_for"):
            grasp.plan(part, perturbations=5, coordinator=url, reconnect_for=-1)
