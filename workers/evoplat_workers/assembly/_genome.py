"""The assembly genome: one CTRNN controller (copied onto every robot), and its codecs.

The genome is the controller only. The scaffolding coefficients alpha belong to lineages (the
meta-evolution algorithm owns them, see ``_coefficients``), so that a controller is never
re-simulated because alpha changed (spec: assembly.md "Fitness").

Neurons
-------
* sensors 0..9, in the simulator's order: 0 proximity depth, 1 proximity polar angle,
  2 proximity azimuth, 3 light, 4 adhesion, 5..7 reaction-wheel gauges x, y, z, 8 fuel,
  9 tether tension; 10 is the bias neuron (value 1);
* hidden 0..5;
* motors 0..5: 0 thruster, 1..3 wheels x, y, z, 4 adhesive, 5 tether.

The neuron parameters ``tau``, ``alpha`` and ``initial`` (s0) are 12 values each, hidden 0..5
then motor 0..5. The update is ``v_i = tanh(alpha_i v_i + tau_i sum_j w_ji v_j)``.

JSON form
---------
``to_json`` gives, and ``from_json`` accepts::

    {"controller": {
        "tau":     [12 finite numbers > 0],
        "alpha":   [12 finite numbers],
        "initial": [12 finite numbers],
        "sensor_hidden": [[source 0..10 (10 = bias), target hidden 0..5, weight], ...],
        "hidden_hidden": [[source hidden 0..5, target hidden 0..5, weight], ...],
        "hidden_motor":  [[source hidden 0..5 or 6 (bias), target motor 0..5, weight], ...]
    }}

Weights are finite numbers; indices are integers; a (source, target) pair appears at most once
per list (self-loops are allowed in ``hidden_hidden``). ``from_json`` also accepts the bare
controller object, and the spec's form for people ``{"coefficients": [a0..a4], "controller":
{...}}``, whose coefficients are checked (5 finite numbers >= 0) but not part of the genome
(read them with ``coefficients_from_json``). Connection lists are kept sorted by (source,
target): ``from_json`` sorts them, so one controller has one JSON form and one byte form.

Bytes
-----
Version byte 1; three uint8 counts (sensor_hidden, hidden_hidden, hidden_motor); 36
little-endian float64 (tau, alpha, initial); then for each list in that order, its (source,
target) uint8 pairs followed by its little-endian float64 weights. A controller with c
connections takes 292 + 10 c bytes. Floats round-trip bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from evoplat.families import GenomeFormatError
from evoplat_workers.assembly._coefficients import coefficients_from_json
from evoplat_workers.assembly._ctrnn import Controller

__all__ = [
    "CONNECTION_KINDS",
    "HIDDEN",
    "MOTORS",
    "NEURONS",
    "SENSORS",
    "Controller",
    "connection_count",
    "decode",
    "encode",
    "from_json",
    "to_json",
]

SENSORS = 10
"""Sensor neurons per robot (the bias is source index ``SENSORS``)."""
HIDDEN = 6
MOTORS = 6
NEURONS = HIDDEN + MOTORS
"""Neurons with parameters (hidden then motor)."""

CONNECTION_KINDS: tuple[tuple[str, int, int], ...] = (
    ("sensor_hidden", SENSORS + 1, HIDDEN),
    ("hidden_hidden", HIDDEN, HIDDEN),
    ("hidden_motor", HIDDEN + 1, MOTORS),
)
"""(field, number of sources, number of targets) of each connection list, in stored order."""

PARAMETERS = ("tau", "alpha", "initial")
"""The neuron parameter fields, in stored order."""

_VERSION = 1
_HEADER = 4 + 8 * 3 * NEURONS


def connection_count(controller: Controller) -> int:
    """The number of connections (all three lists)."""
    return (
        len(controller.sensor_hidden) + len(controller.hidden_hidden) + len(controller.hidden_motor)
    )


def connections_of(controller: Controller, field: str) -> tuple[tuple[int, int, float], ...]:
    """One connection list of ``controller`` by field name."""
    value: tuple[tuple[int, int, float], ...] = getattr(controller, field)
    return value


# -- bytes ---------------------------------------------------------------------------------


def encode(controller: Controller) -> bytes:
    """The compact stored form (see the module docstring)."""
    lists = [connections_of(controller, field) for field, _, _ in CONNECTION_KINDS]
    parts = [bytes((_VERSION, *(len(c) for c in lists)))]
    params = controller.tau + controller.alpha + controller.initial
    parts.append(np.asarray(params, dtype="<f8").tobytes())
    for conns in lists:
        parts.append(bytes(x for s, t, _ in conns for x in (s, t)))
        parts.append(np.asarray([w for _, _, w in conns], dtype="<f8").tobytes())
    return b"".join(parts)


def decode(data: bytes) -> Controller:
    """The inverse of :func:`encode`; refuses truncated, trailing or invalid bytes."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise GenomeFormatError(f"assembly genome bytes: expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) < _HEADER:
        raise GenomeFormatError(
            f"assembly genome bytes: truncated ({len(data)} bytes, at least {_HEADER} expected)"
        )
    if data[0] != _VERSION:
        raise GenomeFormatError(
            f"assembly genome bytes: unknown format version {data[0]} (expected {_VERSION})"
        )
    counts = data[1:4]
    for (field, sources, targets), n in zip(CONNECTION_KINDS, counts, strict=True):
        if n > sources * targets:
            raise GenomeFormatError(
                f"assembly genome bytes: {n} {field} connections, at most {sources * targets}"
            )
    length = _HEADER + 10 * sum(counts)
    if len(data) != length:
        problem = "truncated" if len(data) < length else "trailing bytes"
        raise GenomeFormatError(
            f"assembly genome bytes: {problem} ({len(data)} bytes, {length} expected for "
            f"{sum(counts)} connections)"
        )
    values = np.frombuffer(data, dtype="<f8", count=3 * NEURONS, offset=4).tolist()
    fields: dict[str, Any] = {
        name: tuple(values[k * NEURONS : (k + 1) * NEURONS]) for k, name in enumerate(PARAMETERS)
    }
    pos = _HEADER
    for (field, _, _), n in zip(CONNECTION_KINDS, counts, strict=True):
        pairs = data[pos : pos + 2 * n]
        weights = np.frombuffer(data, dtype="<f8", count=n, offset=pos + 2 * n).tolist()
        pos += 10 * n
        fields[field] = tuple((pairs[2 * i], pairs[2 * i + 1], weights[i]) for i in range(n))
    try:
        _check(fields)
    except GenomeFormatError as exc:
        raise GenomeFormatError(f"assembly genome bytes: {exc}") from None
    return Controller(**fields)


# -- JSON ----------------------------------------------------------------------------------


def to_json(controller: Controller) -> dict[str, Any]:
    """``{"controller": {...}}`` (see the module docstring)."""
    body: dict[str, Any] = {name: list(getattr(controller, name)) for name in PARAMETERS}
    for field, _, _ in CONNECTION_KINDS:
        body[field] = [[s, t, w] for s, t, w in connections_of(controller, field)]
    return {"controller": body}


def from_json(obj: Any) -> Controller:
    """Parse the JSON form (see the module docstring); raises :class:`GenomeFormatError`
    naming what is wrong."""
    if not isinstance(obj, dict):
        raise GenomeFormatError(f"assembly genome: expected an object, got {type(obj).__name__}")
    if "controller" in obj:
        extra = set(obj) - {"controller", "coefficients"}
        if extra:
            raise GenomeFormatError(
                f"assembly genome: unknown key(s) {', '.join(sorted(map(str, extra)))} "
                '(expected "controller" and optionally "coefficients")'
            )
        coefficients_from_json(obj)  # checks them; they are not part of the genome
        body = obj["controller"]
        if not isinstance(body, dict):
            raise GenomeFormatError(
                f"assembly genome: controller must be an object, got {type(body).__name__}"
            )
    else:
        body = obj
    expected = {*PARAMETERS, *(field for field, _, _ in CONNECTION_KINDS)}
    missing = expected - set(body)
    extra = set(body) - expected
    if missing or extra:
        words = []
        if missing:
            words.append(f"missing {', '.join(sorted(missing))}")
        if extra:
            words.append(f"unknown {', '.join(sorted(map(str, extra)))}")
        raise GenomeFormatError(
            f"assembly genome: controller keys: {'; '.join(words)} (expected exactly "
            f"{', '.join(sorted(expected))})"
        )
    fields: dict[str, Any] = {}
    for name in PARAMETERS:
        values = body[name]
        if not isinstance(values, list) or len(values) != NEURONS:
            raise GenomeFormatError(
                f"assembly genome: {name} must be a list of {NEURONS} numbers (hidden 0..5, "
                f"motor 0..5), got {_describe(values)}"
            )
        fields[name] = tuple(_number(v, f"{name}[{i}]") for i, v in enumerate(values))
    for field, sources, targets in CONNECTION_KINDS:
        conns = body[field]
        if not isinstance(conns, list):
            raise GenomeFormatError(
                f"assembly genome: {field} must be a list of [source, target, weight], got "
                f"{_describe(conns)}"
            )
        parsed = []
        for i, c in enumerate(conns):
            where = f"{field}[{i}]"
            if not isinstance(c, list) or len(c) != 3:
                raise GenomeFormatError(
                    f"assembly genome: {where} must be [source, target, weight], got {_describe(c)}"
                )
            parsed.append(
                (
                    _index(c[0], sources, f"{where} source"),
                    _index(c[1], targets, f"{where} target"),
                    _number(c[2], f"{where} weight"),
                )
            )
        parsed.sort(key=lambda x: (x[0], x[1]))
        fields[field] = tuple(parsed)
    try:
        _check(fields)
    except GenomeFormatError as exc:
        raise GenomeFormatError(f"assembly genome: {exc}") from None
    return Controller(**fields)


# -- validation ----------------------------------------------------------------------------


def check(controller: Controller) -> None:
    """Raise :class:`GenomeFormatError` unless ``controller`` is a valid genome (sorted,
    duplicate-free connection lists, indices in range, finite numbers, tau > 0)."""
    _check({name: getattr(controller, name) for name in _FIELDS})


_FIELDS = (*PARAMETERS, *(field for field, _, _ in CONNECTION_KINDS))


def _check(fields: Mapping[str, Any]) -> None:
    for name in PARAMETERS:
        values: Sequence[float] = fields[name]
        if len(values) != NEURONS:
            raise GenomeFormatError(f"{name} has {len(values)} values, {NEURONS} expected")
        for i, v in enumerate(values):
            if not math.isfinite(v):
                raise GenomeFormatError(f"{name}[{i}] is not finite ({v!r})")
    for i, v in enumerate(fields["tau"]):
        if not v > 0:
            raise GenomeFormatError(f"tau[{i}] = {v!r} is not positive")
    for field, sources, targets in CONNECTION_KINDS:
        previous: tuple[int, int] | None = None
        for i, (s, t, w) in enumerate(fields[field]):
            if not 0 <= s < sources:
                raise GenomeFormatError(f"{field}[{i}] source {s} out of range 0..{sources - 1}")
            if not 0 <= t < targets:
                raise GenomeFormatError(f"{field}[{i}] target {t} out of range 0..{targets - 1}")
            if not math.isfinite(w):
                raise GenomeFormatError(f"{field}[{i}] weight is not finite ({w!r})")
            if previous is not None:
                if (s, t) == previous:
                    raise GenomeFormatError(f"{field}: duplicate connection from {s} to {t}")
                if (s, t) < previous:
                    raise GenomeFormatError(
                        f"{field}: connections not sorted by (source, target) at index {i}"
                    )
            previous = (s, t)


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GenomeFormatError(
            f"assembly genome: {where} must be a number, got {_describe(value)}"
        )
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise GenomeFormatError(f"assembly genome: {where} is not finite ({value!r})")
    return number


def _index(value: Any, count: int, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise GenomeFormatError(
            f"assembly genome: {where} must be an integer, got {_describe(value)}"
        )
    if not 0 <= value < count:
        raise GenomeFormatError(f"assembly genome: {where} {value} out of range 0..{count - 1}")
    return value


def _describe(value: Any) -> str:
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{type(value).__name__} {text}"
