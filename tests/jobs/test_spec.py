"""Job files: the documented shape works; every mistake names the file, the key, the fix."""

from __future__ import annotations

import contextlib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evoplat.errors import JobFileError
from evoplat.jobs import derive_seed, expand, grid_points, load_job, parse_job

from conftest import ROOT, SMALL_JOB, write_job

ISSUE_EXAMPLE = """
[experiment]
name = "quickstart"
seed = 1            # run seeds are derived from it, the grid point and the replicate index
replicates = 4      # runs per grid point
generations = 200

[family]
name = "arrowbot"
segments = 3
p_morphology = 0.2             # P_mm
morphology_mutation = "move"   # or "jump"
initial_controllers = "dense"  # or "sparse"
# fixed_morphology = [1, 2, 3] # optional: no morphology evolution (J = I here)

[algorithm]
name = "stochastic-pareto"
population = 50
p_cc = 1.0

[sweep]              # cartesian product; keys are dotted paths into the tables above
"family.p_morphology" = [0.0, 0.2]
"""


def test_the_documented_shape_works() -> None:
    spec = parse_job(ISSUE_EXAMPLE, "quickstart.toml")
    runs = expand(spec)
    assert len(runs) == 8
    assert [r.point for r in runs[::4]] == [
        {"family.p_morphology": 0.0},
        {"family.p_morphology": 0.2},
    ]
    assert {r.params["family"]["p_morphology"] for r in runs} == {0.0, 0.2}
    assert runs[0].params["algorithm"] == {
        "name": "stochastic-pareto",
        "population": 50,
        "p_cc": 1.0,
        "objectives": ["error", "connections"],
        "tie_break": "id",
        "population_order": "children-first",
    }
    assert len({r.seed for r in runs}) == 8


def test_every_job_file_in_the_repository_is_valid() -> None:
    files = sorted((ROOT / "jobs").glob("*.toml"))
    assert files
    for path in files:
        spec = load_job(path)
        assert expand(spec), path


def test_overrides() -> None:
    spec = parse_job(
        ISSUE_EXAMPLE,
        "q.toml",
        ["family.segments=5", "experiment.replicates=1", "family.morphology_mutation=jump"],
    )
    runs = expand(spec)
    assert len(runs) == 2
    assert runs[0].params["family"]["segments"] == 5
    assert runs[0].params["family"]["morphology_mutation"] == "jump"
    # Setting a swept key removes it from the sweep.
    fixed = parse_job(ISSUE_EXAMPLE, "q.toml", ["family.p_morphology=0.5"])
    assert fixed.sweep == {} and len(expand(fixed)) == 4
    swept = parse_job(ISSUE_EXAMPLE, "q.toml", ["sweep.algorithm.p_cc=[0.5, 1.0]"])
    assert len(grid_points(swept)) == 4


def test_seeds_depend_on_point_and_replicate_only() -> None:
    a = derive_seed(1, {"family.p_morphology": 0.2}, 3, "default")
    assert a == derive_seed(1, {"family.p_morphology": 0.2}, 3, "default")
    assert a != derive_seed(1, {"family.p_morphology": 0.0}, 3, "default")
    assert a != derive_seed(2, {"family.p_morphology": 0.2}, 3, "default")
    assert 0 <= a < 2**63
    assert 0 <= derive_seed(1, {}, 0, "evs-legacy") < 2**32
    # Adding a sweep value keeps the other points' seeds.
    small = expand(parse_job(ISSUE_EXAMPLE, "q.toml"))
    big = expand(parse_job(ISSUE_EXAMPLE, "q.toml", ["sweep.family.p_morphology=[0.0, 0.1, 0.2]"]))
    assert {r.seed for r in small} <= {r.seed for r in big}


def test_explicit_seeds() -> None:
    spec = parse_job(
        ISSUE_EXAMPLE,
        "q.toml",
        ["experiment.seeds=[46900213, 13575928]", "experiment.replicates=2"],
    )
    assert [r.seed for r in expand(spec)] == [46900213, 13575928] * 2


BAD = [
    ("experiment = 3", "experiment: must be a table"),
    ("[experiment]\nname = 'x'", "[family]"),
    ("[oops]", "oops: unknown table"),
    ("[experiment\nname=1", "not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_structural_errors(text: str, message: str) -> None:
    with pytest.raises(JobFileError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_job(text, "bad.toml")


def replace(old: str, new: str) -> str:
    assert old in ISSUE_EXAMPLE
    return ISSUE_EXAMPLE.replace(old, new)


KEY_ERRORS = [
    (replace("segments = 3", 'segments = "three"'), "family.segments", "integer"),
    (replace("segments = 3", "segments = 0"), "family.segments", ">= 1"),
    (replace("p_cc = 1.0", "p_cc = 1.5"), "algorithm.p_cc", "<= 1"),
    (replace('"move"', '"teleport"'), "family.morphology_mutation", 'one of "move", "jump"'),
    (replace('name = "arrowbot"', 'name = "nope"'), "family.name", 'unknown family "nope"'),
    (replace('name = "stochastic-pareto"', 'name = "nope"'), "algorithm.name", "unknown algorithm"),
    (replace("population = 50", "populaton = 50"), "algorithm.populaton", "unknown key"),
    (replace("generations = 200", ""), "experiment.generations", "required"),
    (replace("replicates = 4", "replicates = 0"), "experiment.replicates", ">= 1"),
    (replace("replicates = 4", "replicates = true"), "experiment.replicates", "integer"),
    (replace("[0.0, 0.2]", "[]"), "sweep.family.p_morphology", "empty sweep"),
    (replace("[0.0, 0.2]", "0.2"), "sweep.family.p_morphology", "list"),
    (replace("[0.0, 0.2]", "[0.0, 7.0]"), "sweep.family.p_morphology", "sweep value 7.0"),
    (replace('"family.p_morphology"', '"family.nope"'), "sweep.family.nope", "unknown key"),
    (replace('"family.p_morphology"', '"experiment.seed"'), "sweep.experiment.seed", "cannot"),
    (replace('"family.p_morphology"', '"family.name"'), "sweep.family.name", "cannot sweep"),
    (replace('name = "quickstart"', 'name = "123"'), "experiment.name", "digits"),
    (
        replace("# fixed_morphology = [1, 2, 3]", "fixed_morphology = [1, 2]"),
        "family.fixed_morphology",
        "3 integers",
    ),
]


@pytest.mark.parametrize("text, key, message", KEY_ERRORS)
def test_key_errors_name_file_key_and_expectation(text: str, key: str, message: str) -> None:
    with pytest.raises(JobFileError) as info:
        parse_job(text, "jobs/bad.toml")
    text_of = str(info.value)
    assert text_of.startswith(f"jobs/bad.toml: {key}: "), text_of
    assert message in text_of, text_of
    assert "\n" not in text_of


def test_override_errors() -> None:
    with pytest.raises(JobFileError, match="KEY=VALUE"):
        parse_job(ISSUE_EXAMPLE, "q.toml", ["family.segments"])
    with pytest.raises(JobFileError, match="must start with a table"):
        parse_job(ISSUE_EXAMPLE, "q.toml", ["segments=5"])
    with pytest.raises(JobFileError, match=r"family\.segments: expected an integer"):
        parse_job(ISSUE_EXAMPLE, "q.toml", ["family.segments=five"])


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(JobFileError, match="no such file"):
        load_job(tmp_path / "nope.toml")
    with pytest.raises(JobFileError, match="directory"):
        load_job(tmp_path)


def test_small_job_fixture_is_valid(tmp_path: Path) -> None:
    assert len(expand(load_job(write_job(tmp_path, SMALL_JOB)))) == 4


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(st.text(max_size=400))
def test_no_text_makes_the_parser_raise_anything_but_a_job_file_error(text: str) -> None:
    with contextlib.suppress(JobFileError):
        parse_job(text, "fuzz.toml")


VALUES = st.one_of(
    st.integers(-10, 10**6),
    st.floats(allow_nan=True),
    st.booleans(),
    st.text(max_size=5),
    st.lists(st.integers(-3, 5), max_size=4),
)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(
    table=st.sampled_from(["experiment", "family", "algorithm", "sweep", "execution"]),
    key=st.sampled_from(
        [
            "name",
            "seed",
            "segments",
            "p_cc",
            "population",
            "replicates",
            "generations",
            "p_morphology",
            "fixed_morphology",
            "unit",
            "family.dt",
            "x",
        ]
    ),
    value=VALUES,
)
def test_no_override_makes_the_validator_raise_anything_but_a_job_file_error(
    table: str, key: str, value: object
) -> None:
    import json

    try:
        spec = parse_job(ISSUE_EXAMPLE, "fuzz.toml", [f"{table}.{key}={json.dumps(value)}"])
        expand(spec)
    except JobFileError:
        pass


def test_seeds_do_not_depend_on_how_a_number_is_written() -> None:
    as_int = expand(parse_job(ISSUE_EXAMPLE.replace("[0.0, 0.2]", "[0, 0.2]"), "q.toml"))
    as_float = expand(parse_job(ISSUE_EXAMPLE, "q.toml"))
    assert [r.seed for r in as_int] == [r.seed for r in as_float]


def test_explicit_seeds_decide_the_number_of_runs() -> None:
    spec = parse_job(ISSUE_EXAMPLE, "q.toml", ["experiment.seeds=[5, 6, 7]"])
    assert [r.seed for r in expand(spec)] == [5, 6, 7] * 2
