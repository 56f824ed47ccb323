"""Assembly genome codecs: JSON and bytes round trips, and every refusal (spec: assembly.md
"Genome"; the forms are documented in evoplat_workers.assembly._genome)."""

from __future__ import annotations

import copy
import json
import math
import struct
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evoplat.errors import GenomeFormatError
from evoplat_workers.assembly import Controller, coefficients_from_json
from evoplat_workers.assembly._genome import (
    CONNECTION_KINDS,
    check,
    connection_count,
    decode,
    encode,
    from_json,
    to_json,
)

ANY_FLOAT = st.floats(allow_nan=False, allow_infinity=False)
POSITIVE = st.floats(min_value=0.0, exclude_min=True, allow_infinity=False)


@st.composite
def controllers(draw: st.DrawFn) -> Controller:
    lists = {}
    for field, sources, targets in CONNECTION_KINDS:
        pairs = draw(st.sets(st.tuples(st.integers(0, sources - 1), st.integers(0, targets - 1))))
        lists[field] = tuple((s, t, draw(ANY_FLOAT)) for s, t in sorted(pairs))
    return Controller(
        tau=tuple(draw(st.lists(POSITIVE, min_size=12, max_size=12))),
        alpha=tuple(draw(st.lists(ANY_FLOAT, min_size=12, max_size=12))),
        initial=tuple(draw(st.lists(ANY_FLOAT, min_size=12, max_size=12))),
        **lists,
    )


def bits(c: Controller) -> tuple[Any, ...]:
    """Every float as its bit pattern (so -0.0 and 0.0 differ)."""

    def b(x: float) -> bytes:
        return struct.pack("<d", x)

    return (
        tuple(b(x) for x in c.tau + c.alpha + c.initial),
        tuple((s, t, b(w)) for field, _, _ in CONNECTION_KINDS for s, t, w in getattr(c, field)),
    )


def example() -> Controller:
    return Controller(
        tau=(1.0,) * 11 + (0.5,),
        alpha=(1.0,) * 12,
        initial=(-1.0,) * 6 + (0.25,) * 6,
        sensor_hidden=((0, 1, 1.0), (10, 5, -1.0)),
        hidden_hidden=((3, 3, 2.0),),
        hidden_motor=((0, 5, 0.1), (6, 0, -0.5)),
    )


def example_json() -> dict[str, Any]:
    return {
        "controller": {
            "tau": [1.0] * 11 + [0.5],
            "alpha": [1] * 12,
            "initial": [-1.0] * 6 + [0.25] * 6,
            "sensor_hidden": [[0, 1, 1.0], [10, 5, -1.0]],
            "hidden_hidden": [[3, 3, 2.0]],
            "hidden_motor": [[6, 0, -0.5], [0, 5, 0.1]],  # sorted by from_json
        }
    }


# -- round trips ---------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(controllers())
def test_bytes_round_trip_is_bit_exact(c: Controller) -> None:
    data = encode(c)
    assert len(data) == 292 + 10 * connection_count(c)
    back = decode(data)
    assert bits(back) == bits(c)
    assert encode(back) == data


@settings(max_examples=200, deadline=None)
@given(controllers())
def test_json_round_trip_is_bit_exact(c: Controller) -> None:
    text = json.dumps(to_json(c), allow_nan=False)
    back = from_json(json.loads(text))
    assert bits(back) == bits(c)
    assert to_json(back) == to_json(c)


def test_documented_json_form() -> None:
    c = example()
    # connection lists are sorted by (source, target)
    assert from_json(example_json()) == c
    assert to_json(from_json(example_json()))["controller"]["hidden_motor"] == [
        [0, 5, 0.1],
        [6, 0, -0.5],
    ]
    assert set(to_json(c)) == {"controller"}
    assert set(to_json(c)["controller"]) == {
        "tau",
        "alpha",
        "initial",
        "sensor_hidden",
        "hidden_hidden",
        "hidden_motor",
    }


def test_three_accepted_forms() -> None:
    obj = example_json()
    bare = obj["controller"]
    with_coefficients = {"coefficients": [1, 0.5, 2, 0.0625, 16], "controller": bare}
    assert from_json(obj) == from_json(bare) == from_json(with_coefficients)
    assert coefficients_from_json(with_coefficients) == (1.0, 0.5, 2.0, 0.0625, 16.0)
    assert coefficients_from_json(obj) is None
    assert coefficients_from_json(bare) is None


def test_from_json_does_not_change_its_input() -> None:
    obj = example_json()
    before = copy.deepcopy(obj)
    from_json(obj)
    assert obj == before


# -- JSON refusals -------------------------------------------------------------------------


def bad(path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    obj = example_json()
    target: Any = obj
    for key in path[:-1]:
        target = target[key]
    if value is _DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return obj


_DELETE = object()
C = "controller"


@pytest.mark.parametrize(
    ("obj", "message"),
    [
        ([], "expected an object, got list"),
        ("x", "expected an object"),
        ({"controller": {}, "extra": 1}, "unknown key.*extra"),
        ({"controller": []}, "controller must be an object"),
        (bad((C, "tau"), _DELETE), "missing tau"),
        (bad((C, "wheels"), 1), "unknown wheels"),
        (bad((C, "tau"), [1.0] * 11), r"tau must be a list of 12 numbers"),
        (bad((C, "alpha"), "1"), r"alpha must be a list of 12"),
        (bad((C, "tau", 3), 0.0), r"tau\[3\] = 0.0 is not positive"),
        (bad((C, "tau", 0), -1.0), r"tau\[0\] = -1.0 is not positive"),
        (bad((C, "alpha", 2), "1"), r"alpha\[2\] must be a number, got str"),
        (bad((C, "alpha", 2), True), r"alpha\[2\] must be a number, got bool"),
        (bad((C, "initial", 2), None), r"initial\[2\] must be a number"),
        (bad((C, "initial", 11), math.nan), r"initial\[11\] is not finite"),
        (bad((C, "alpha", 0), math.inf), r"alpha\[0\] is not finite"),
        (bad((C, "alpha", 0), 10**400), r"alpha\[0\] is not finite"),
        (bad((C, "sensor_hidden"), {}), "sensor_hidden must be a list"),
        (bad((C, "sensor_hidden", 0), [0, 1]), r"sensor_hidden\[0\] must be \[source"),
        (bad((C, "sensor_hidden", 0), (0, 1, 1.0)), r"sensor_hidden\[0\] must be \[source"),
        (bad((C, "sensor_hidden", 0, 0), 11), r"sensor_hidden\[0\] source 11 out of range 0..10"),
        (bad((C, "sensor_hidden", 0, 0), -1), r"source -1 out of range"),
        (bad((C, "sensor_hidden", 0, 1), 6), r"sensor_hidden\[0\] target 6 out of range 0..5"),
        (bad((C, "hidden_hidden", 0, 0), 6), r"hidden_hidden\[0\] source 6 out of range 0..5"),
        (bad((C, "hidden_motor", 0, 0), 7), r"hidden_motor\[0\] source 7 out of range 0..6"),
        (bad((C, "hidden_motor", 0, 1), 6), r"hidden_motor\[0\] target 6 out of range 0..5"),
        (bad((C, "hidden_motor", 0, 0), 1.0), r"source must be an integer, got float"),
        (bad((C, "hidden_motor", 0, 1), False), r"target must be an integer, got bool"),
        (bad((C, "hidden_motor", 0, 2), "w"), r"hidden_motor\[0\] weight must be a number"),
        (bad((C, "hidden_motor", 0, 2), math.nan), r"hidden_motor\[0\] weight is not finite"),
        (
            bad((C, "hidden_hidden"), [[3, 3, 1.0], [3, 3, 2.0]]),
            "hidden_hidden: duplicate connection from 3 to 3",
        ),
        (bad(("coefficients",), [1, 1, 1, 1]), "coefficients must be a list of 5"),
        (bad(("coefficients",), [1, 1, 1, 1, -1]), r"coefficients\[4\] must be finite and >= 0"),
        (bad(("coefficients",), [1, 1, "1", 1, 1]), r"coefficients\[2\] must be a number"),
        (bad(("coefficients",), [1, 1, math.inf, 1, 1]), r"coefficients\[2\] must be finite"),
    ],
)
def test_from_json_refuses(obj: Any, message: str) -> None:
    with pytest.raises(GenomeFormatError, match=message):
        from_json(obj)


def test_bare_controller_with_unknown_key_is_refused() -> None:
    body = example_json()["controller"]
    body["coefficients"] = [1, 1, 1, 1, 1]
    with pytest.raises(GenomeFormatError, match="unknown coefficients"):
        from_json(body)


# -- byte refusals -------------------------------------------------------------------------


def test_every_truncation_and_trailing_bytes_are_refused() -> None:
    data = encode(example())
    for n in range(len(data)):
        with pytest.raises(GenomeFormatError, match="truncated"):
            decode(data[:n])
    with pytest.raises(GenomeFormatError, match="trailing bytes"):
        decode(data + b"\x00")
    with pytest.raises(GenomeFormatError, match="expected bytes"):
        decode("text")  # type: ignore[arg-type]


def patched(offset: int, new: bytes) -> bytes:
    data = bytearray(encode(example()))
    data[offset : offset + len(new)] = new
    return bytes(data)


# Layout of example(): header 4, params 288 (tau at 4, alpha at 100, initial at 196), then
# sensor_hidden pairs at 292 (2 x 2 bytes) and weights at 296, hidden_hidden pair at 312 ...
@pytest.mark.parametrize(
    ("data", "message"),
    [
        (patched(0, b"\x02"), "unknown format version 2"),
        (patched(1, b"\x43"), "67 sensor_hidden connections, at most 66"),
        (patched(2, b"\x25"), "37 hidden_hidden connections, at most 36"),
        (patched(1, b"\x03"), "truncated"),
        (patched(4 + 8 * 11, struct.pack("<d", 0.0)), r"tau\[11\] = 0.0 is not positive"),
        (patched(4, struct.pack("<d", -2.0)), r"tau\[0\] = -2.0 is not positive"),
        (patched(100, struct.pack("<d", math.nan)), r"alpha\[0\] is not finite"),
        (patched(196 + 8, struct.pack("<d", math.inf)), r"initial\[1\] is not finite"),
        (patched(292, b"\x0b"), r"sensor_hidden\[0\] source 11 out of range"),
        (patched(293, b"\x06"), r"sensor_hidden\[0\] target 6 out of range"),
        (patched(292, b"\x0a\x05"), "sensor_hidden: duplicate connection from 10 to 5"),
        (patched(292, b"\x0a\x05\x00\x01"), "sensor_hidden: connections not sorted"),
        (patched(296, struct.pack("<d", -math.inf)), r"sensor_hidden\[0\] weight is not finite"),
        (patched(312, b"\x06"), r"hidden_hidden\[0\] source 6 out of range"),
    ],
)
def test_decode_refuses(data: bytes, message: str) -> None:
    with pytest.raises(GenomeFormatError, match=message):
        decode(data)


def test_check_accepts_valid_and_refuses_unsorted() -> None:
    check(example())
    unsorted = Controller(**{**example().__dict__, "sensor_hidden": ((10, 5, -1.0), (0, 1, 1.0))})
    with pytest.raises(GenomeFormatError, match="not sorted"):
        check(unsorted)
