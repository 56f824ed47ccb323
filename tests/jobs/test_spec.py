"""Job files: the documented shape works; every mistake names the file, the key, the fix."""

from __future__ import annotations

import contextlib
import datetime
import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evoplat.algorithms import load_algorithm
from evoplat.errors import JobFileError
from evoplat.families import load_family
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
    (replace("[0.0, 0.2]", "[0.2, 0.2]"), "sweep.family.p_morphology", "0.2: the same value twice"),
    (replace("[0.0, 0.2]", "[0, 0.2, 0.0]"), "sweep.family.p_morphology", "0 and 0.0: the same"),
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


# -- fuzzing whole documents and --set overrides: only JobFileError, always one line ---------


def refused_in_one_line(exc: JobFileError, source: str) -> None:
    text = str(exc)
    assert text.startswith(source), text
    assert "\n" not in text and "\r" not in text, text


def toml_string(text: str) -> str:
    """A TOML basic string (JSON's escapes, but no surrogate pairs and DEL escaped)."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_value(value: object) -> str:
    """``value`` in TOML (inline arrays and tables)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, (datetime.datetime, datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return (
            "{" + ", ".join(f"{toml_string(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
        )
    raise TypeError(value)


def toml_document(document: dict[str, object]) -> str:
    lines = []
    for table, body in document.items():
        if isinstance(body, dict):
            lines.append(f"[{toml_string(table)}]")
            lines += [f"{toml_string(k)} = {toml_value(v)}" for k, v in body.items()]
        else:
            lines.insert(0, f"{toml_string(table)} = {toml_value(body)}")
    return "\n".join(lines) + "\n"


KEY_TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=6)
"""Text TOML can hold (no lone surrogates)."""
WORDS = st.sampled_from(
    [
        "arrowbot",
        "grn",
        "stochastic-pareto",
        "age-pareto",
        "move",
        "jump",
        "dense",
        "sparse",
        "identity",
        "base",
        "auto",
        "segment",
        "generation",
        "default",
        "evs-legacy",
        "error",
        "fitness",
        "connections",
        "q",
        "best",
        "random",
        "os:system",
        "nosuchmodule:x",
        "",
        "123",
        "a\nb",
    ]
)
SCALARS = st.one_of(
    st.integers(-(2**70), 2**70),
    st.integers(-3, 60),
    st.floats(),
    st.booleans(),
    KEY_TEXT,
    WORDS,
    st.datetimes(),
    st.dates(),
    st.times(),
)
TOML_VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(KEY_TEXT, inner, max_size=3)
    ),
    max_leaves=8,
)
FAMILY_KEYS = sorted(
    {p.name for f in ("arrowbot", "grn") for p in load_family(f).params} | {"name", "nope"}
)
ALGORITHM_KEYS = sorted(
    {p.name for a in ("stochastic-pareto", "age-pareto") for p in load_algorithm(a).params}
    | {"name", "nope"}
)
TABLE_KEYS = {
    "experiment": [
        "name",
        "description",
        "seed",
        "seeds",
        "replicates",
        "generations",
        "rng",
        "nope",
    ],
    "family": FAMILY_KEYS,
    "algorithm": ALGORITHM_KEYS,
    "execution": ["unit", "task_seconds", "max_attempts", "cache", "nope"],
}
SWEEP_KEYS = [
    *(f"family.{k}" for k in FAMILY_KEYS),
    *(f"algorithm.{k}" for k in ALGORITHM_KEYS),
    "experiment.generations",
    "experiment.seed",
    "execution.unit",
    "nope",
]
BASE = {
    "experiment": {"name": "fuzz", "generations": 1},
    "family": {"name": "arrowbot"},
    "algorithm": {"name": "stochastic-pareto"},
}


def _table(name: str) -> st.SearchStrategy[object]:
    keyed = st.dictionaries(st.sampled_from(TABLE_KEYS[name]), TOML_VALUES, max_size=2)
    base = BASE.get(name, {})
    return st.one_of(
        st.just(base),  # valid
        keyed.map(lambda d: {**base, **d}),  # a valid base, changed
        keyed.map(lambda d: {**base, **d}),
        keyed,
        TOML_VALUES,  # not even a table
    )


DOCUMENTS = st.fixed_dictionaries(
    {name: _table(name) for name in ("experiment", "family", "algorithm")},
    optional={
        "execution": _table("execution"),
        "sweep": st.one_of(
            st.dictionaries(
                st.sampled_from(SWEEP_KEYS),
                st.one_of(st.lists(TOML_VALUES, max_size=3), TOML_VALUES),
                max_size=3,
            ),
            TOML_VALUES,
        ),
    },
)
_STRUCTURED_OVERRIDE = st.tuples(
    st.sampled_from(
        [
            "experiment.",
            "family.",
            "algorithm.",
            "execution.",
            "sweep.",
            "sweep.family.",
            "sweep.algorithm.",
            "sweep.experiment.",
            "family.segments.",
            "nope.",
            "",
        ]
    ),
    st.one_of(st.sampled_from([*FAMILY_KEYS, *ALGORITHM_KEYS, "generations"]), KEY_TEXT),
    st.one_of(
        st.text(max_size=12),
        st.sampled_from(["[]", "[1, 2]", "[[1, 2, 3]]", "inf", "nan", "1e400", "true", "{a = 1}"]),
        TOML_VALUES.map(toml_value),
    ),
).map(lambda t: f"{t[0]}{t[1]}={t[2]}")
OVERRIDES = st.lists(
    st.one_of(_STRUCTURED_OVERRIDE, _STRUCTURED_OVERRIDE, st.text(max_size=30)), max_size=3
)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(DOCUMENTS, OVERRIDES)
def test_no_document_or_override_makes_the_parser_raise_anything_but_one_line(
    document: dict[str, object], overrides: list[str]
) -> None:
    """Whole job files (every table, known and unknown keys, every TOML type, nested tables,
    sweeps of every shape) with --set overrides: valid, or one JobFileError line."""
    text = toml_document(document)
    try:
        spec = parse_job(text, "fuzz.toml", overrides)
        runs = expand(spec)
    except JobFileError as exc:
        refused_in_one_line(exc, "fuzz.toml")
    else:
        assert runs and json.dumps(spec.document, default=str)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(OVERRIDES)
def test_no_override_of_a_valid_job_raises_anything_but_one_line(overrides: list[str]) -> None:
    try:
        expand(parse_job(ISSUE_EXAMPLE, "q.toml", overrides))
    except JobFileError as exc:
        refused_in_one_line(exc, "q.toml")


@pytest.mark.parametrize(
    "override",
    ["fam\nily.segments=3", "family.seg\nments=3", "family.morphology_mutation=mo\nve"],
)
def test_an_override_with_a_newline_is_refused_in_one_line(override: str) -> None:
    with pytest.raises(JobFileError) as info:
        parse_job(ISSUE_EXAMPLE, "q.toml", [override])
    refused_in_one_line(info.value, "q.toml")
    assert "\\n" in str(info.value)  # shown escaped, as TOML would write it
