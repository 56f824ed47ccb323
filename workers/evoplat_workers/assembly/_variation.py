"""Initial controllers and their mutation (spec: assembly.md "Controller" and "Genome").

Every draw comes from the stream passed in, in the order documented here, so a run is a pure
function of its seed.

Connections are numbered in one canonical order: the three lists (sensor_hidden, hidden_hidden,
hidden_motor), each by (source, target). There are 66 + 36 + 42 = 144 possible connections.

Initialisation (``initial``), every neuron with tau = 1, alpha = 1, s0 = -1:

* ``random``: for each possible connection in canonical order, one ``random()`` draw; it is
  added if the draw is below 2 / (number of sources of its list: 11, 6 or 7), so that a target
  gets two inputs of each kind on average (about 36 connections in all).
* ``sparse``: exactly one connection, ``below(144)`` in canonical order.

A new weight (initialisation and ``add-connection``) is, by ``weights``:

* [code] +-1: one ``random()`` draw, -1 if below 0.5 else +1;
* [text] U[-1, 1): ``2 u - 1`` of one ``random()`` draw.

Mutation: one ``random()`` draw picks the operator: ``change-parameter`` (0.3), ``change-weight``
(0.4), ``add-connection`` (0.15), ``remove-connection`` (0.15). An impossible operator (change or
remove a weight when there are none, add when all 144 are present) is drawn again, and so is
one whose result would not be a valid genome (a value overflowing to infinity, or tau
underflowing to 0 after very many halvings). Then:

* ``change-parameter``: ``below(36)``: parameter (tau, alpha, s0) = k // 12, neuron = k % 12
  (hidden 0..5 then motor 0..5), and the value is changed;
* ``change-weight``: ``below(connections)`` in canonical order, and the weight is changed;
* ``add-connection``: ``below(144 - connections)`` among the absent ones in canonical order,
  then a new weight;
* ``remove-connection``: ``below(connections)`` in canonical order.

A change is, by ``mutation``:

* [code] ``below(3)``: halve, double or flip the sign (1/3 each). tau is kept positive by
  drawing ``below(3)`` again while it picks the sign flip, so tau is halved or doubled (1/2
  each);
* [text] v <- v + |v| z with z ~ N(0, 1) by Box-Muller from two ``random()`` draws u1, u2:
  ``z = sqrt(-2 ln(1 - u1)) cos(2 pi u2)``. For tau, z is drawn again while the result is not
  positive. A value of 0 stays 0 (N(0, 0)).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Callable, Mapping

from evoplat.families import Params, RandomStream
from evoplat_workers.assembly._genome import (
    CONNECTION_KINDS,
    NEURONS,
    PARAMETERS,
    Controller,
    connection_count,
    connections_of,
)

__all__ = [
    "OPERATORS",
    "POSSIBLE_CONNECTIONS",
    "empty_controller",
    "initial",
    "mutate",
    "normal",
]

OPERATORS = ("change-parameter", "change-weight", "add-connection", "remove-connection")
"""The mutation operators, in the order of their probability thresholds."""

_THRESHOLDS = (0.3, 0.7, 0.85)  # cumulative 0.3, 0.4, 0.15; the rest (0.15) removes

POSSIBLE_CONNECTIONS = sum(sources * targets for _, sources, targets in CONNECTION_KINDS)
"""144: every (list, source, target) a controller may have."""

_SLOTS: tuple[tuple[int, int, int], ...] = tuple(
    (kind, s, t)
    for kind, (_, sources, targets) in enumerate(CONNECTION_KINDS)
    for s in range(sources)
    for t in range(targets)
)

Connections = list[list[tuple[int, int, float]]]


def empty_controller() -> Controller:
    """No connections; tau = 1, alpha = 1, s0 = -1 for all 12 neurons."""
    return Controller(
        tau=(1.0,) * NEURONS,
        alpha=(1.0,) * NEURONS,
        initial=(-1.0,) * NEURONS,
        sensor_hidden=(),
        hidden_hidden=(),
        hidden_motor=(),
    )


def initial(rng: RandomStream, params: Params) -> tuple[Controller, str]:
    """A controller of the initial population (``params["initial"]``: random or sparse)."""
    new_weight = _weight_maker(params)
    lists: Connections = [[] for _ in CONNECTION_KINDS]
    if params["initial"] == "sparse":
        kind, s, t = _SLOTS[rng.below(POSSIBLE_CONNECTIONS)]
        lists[kind].append((s, t, new_weight(rng)))
        return _with(empty_controller(), lists), "sparse"
    for kind, s, t in _SLOTS:
        if rng.random() < 2.0 / CONNECTION_KINDS[kind][1]:
            lists[kind].append((s, t, new_weight(rng)))
    return _with(empty_controller(), lists), "random"


def mutate(controller: Controller, rng: RandomStream, params: Params) -> tuple[Controller, str]:
    """A mutated copy of ``controller`` and the operator's name (see the module docstring)."""
    text = params["mutation"] == "text"
    new_weight = _weight_maker(params)
    while True:
        u = rng.random()
        if u < _THRESHOLDS[0]:
            child = _change_parameter(controller, rng, text)
            op = OPERATORS[0]
        elif u < _THRESHOLDS[1]:
            child = _change_weight(controller, rng, text)
            op = OPERATORS[1]
        elif u < _THRESHOLDS[2]:
            child = _add(controller, rng, new_weight)
            op = OPERATORS[2]
        else:
            child = _remove(controller, rng)
            op = OPERATORS[3]
        if child is not None:
            return child, op


def normal(rng: RandomStream) -> float:
    """One N(0, 1) draw by Box-Muller from two ``random()`` draws (the cosine branch)."""
    u1 = rng.random()
    u2 = rng.random()
    return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)


# -- operators -----------------------------------------------------------------------------


def _change_parameter(controller: Controller, rng: RandomStream, text: bool) -> Controller | None:
    k = rng.below(len(PARAMETERS) * NEURONS)
    name = PARAMETERS[k // NEURONS]
    neuron = k % NEURONS
    values: tuple[float, ...] = getattr(controller, name)
    changed = _change(values[neuron], rng, text, positive=name == "tau")
    if not math.isfinite(changed) or (name == "tau" and not changed > 0):
        return None
    fields = {name: (*values[:neuron], changed, *values[neuron + 1 :])}
    return _replace(controller, fields)


def _change_weight(controller: Controller, rng: RandomStream, text: bool) -> Controller | None:
    n = connection_count(controller)
    if n == 0:
        return None
    kind, i = _locate(controller, rng.below(n))
    lists = _lists(controller)
    s, t, w = lists[kind][i]
    changed = _change(w, rng, text, positive=False)
    if not math.isfinite(changed):
        return None
    lists[kind][i] = (s, t, changed)
    return _with(controller, lists)


def _add(
    controller: Controller, rng: RandomStream, new_weight: Callable[[RandomStream], float]
) -> Controller | None:
    n = connection_count(controller)
    if n == POSSIBLE_CONNECTIONS:
        return None
    lists = _lists(controller)
    present = {(kind, s, t) for kind, conns in enumerate(lists) for s, t, _ in conns}
    absent = [slot for slot in _SLOTS if slot not in present]
    kind, s, t = absent[rng.below(len(absent))]
    bisect.insort(lists[kind], (s, t, new_weight(rng)), key=lambda c: (c[0], c[1]))
    return _with(controller, lists)


def _remove(controller: Controller, rng: RandomStream) -> Controller | None:
    n = connection_count(controller)
    if n == 0:
        return None
    kind, i = _locate(controller, rng.below(n))
    lists = _lists(controller)
    del lists[kind][i]
    return _with(controller, lists)


def _change(value: float, rng: RandomStream, text: bool, *, positive: bool) -> float:
    if text:
        while True:
            changed = value + abs(value) * normal(rng)
            if not positive or changed > 0 or not math.isfinite(changed):
                return changed
    while True:
        how = rng.below(3)
        if how == 0:
            return value / 2.0
        if how == 1:
            return value * 2.0
        if not positive:
            return -value


# -- helpers -------------------------------------------------------------------------------


def _weight_maker(params: Params) -> Callable[[RandomStream], float]:
    if params["weights"] == "text":
        return lambda rng: 2.0 * rng.random() - 1.0
    return lambda rng: -1.0 if rng.random() < 0.5 else 1.0


def _lists(controller: Controller) -> Connections:
    return [list(connections_of(controller, field)) for field, _, _ in CONNECTION_KINDS]


def _locate(controller: Controller, index: int) -> tuple[int, int]:
    """(list, position in it) of the connection numbered ``index`` in canonical order."""
    for kind, (field, _, _) in enumerate(CONNECTION_KINDS):
        size = len(connections_of(controller, field))
        if index < size:
            return kind, index
        index -= size
    raise IndexError(index)


def _with(controller: Controller, lists: Connections) -> Controller:
    return _replace(
        controller,
        {field: tuple(conns) for (field, _, _), conns in zip(CONNECTION_KINDS, lists, strict=True)},
    )


def _replace(controller: Controller, fields: Mapping[str, tuple[object, ...]]) -> Controller:
    # The connection fields by name: mypy checks dataclasses.replace's keywords against the
    # fields' own types, which a mapping of field names cannot state.
    return dataclasses.replace(controller, **fields)  # type: ignore[arg-type]
