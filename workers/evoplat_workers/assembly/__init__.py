"""The assembly family: six tethered robots with one CTRNN controller bring two parts together
in zero gravity (dissertation chapter 4; spec: assembly.md).

The genome is the controller only (``Controller``; its JSON and byte forms are documented in
``_genome``). The scaffolding coefficients alpha belong to lineages and are owned by the
meta-evolution algorithm, which uses :func:`random_coefficients`, :func:`mutate_coefficients`
and :func:`scaffolded_fitness`; evaluation returns the fitness components and never F_S, so a
controller is never simulated again because alpha changed.

[code] (the original program, default) and [text] (the dissertation) options:

* genome and variation (not evaluation parameters): ``weights`` - a new weight is +-1 [code]
  or U[-1, 1] [text]; ``mutation`` - a change halves, doubles or flips the sign [code] or adds
  N(0, |v|) [text]; ``initial`` - random (each connection with probability 2 / sources) or
  sparse (one connection). See ``_variation`` for the exact draws.
* alpha (the algorithm's): mutation unbounded [code] or kept in [2**-4, 2**4] [text]
  (``mutate_coefficients(..., bounded=True)``).
* evaluation: ``sensor_input`` raw [code] or tanh [text], and every simulator option of
  ``SimOptions`` (positioning error, thruster direction, light output, adhesion test, tether
  sensor, and the F_P / F_L / F_X / F_F variants), each with its [code] value as default.

Importing this package does not import pybullet; ``evaluate_batch`` and ``replay_page`` (the
page ``evoplat replay`` writes, built in ``_replay``) do.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, get_type_hints

import numpy as np

from evoplat.families import (
    Family,
    MetricSpec,
    ParamKind,
    Params,
    ParamSpec,
    RandomStream,
    Scaffolding,
)
from evoplat_workers.assembly import _genome, _options, _variation
from evoplat_workers.assembly._coefficients import (
    coefficients_from_json,
    mutate_coefficients,
    random_coefficients,
    scaffolded_fitness,
)
from evoplat_workers.assembly._ctrnn import Controller
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._scaffolding import AssemblyScaffolding as _AssemblyScaffolding

__all__ = [
    "MAX_STEPS",
    "MAX_SUBSTEPS",
    "AssemblyFamily",
    "Controller",
    "SimOptions",
    "coefficients_from_json",
    "family",
    "mutate_coefficients",
    "random_coefficients",
    "scaffolded_fitness",
]

_SIM_HELP: dict[str, str] = {
    "steps": "control steps per simulation (1040 = 52 s)",
    "dt": "control time step",
    "substeps": "physics steps per control step",
    "ccd": "continuous collision detection for the robots (stops fast impacts tunnelling)",
    "sensor_spheres": "robots see each other's sensor spheres, within centre distance 2 [code]",
    "positioning_error": "E_p: squared [code] or plain distance [text] light distances",
    "thruster_direction": "start-position [code] (the original's accident) or body-axis [text]",
    "light_output": "light sensor: code ln(l/l0) + 1, or text ln(l/l0) saturated at 1/R^2",
    "adhesion_test": "weld on aabb bounding-box overlap [code] or contact [text]",
    "tether_sensor_holds": "tension sensor keeps its last value while the tether is off [code]",
    "f_p_form": "F_P: final max(0, 375 - E_p(final)) [code] or best E_p(0) - min E_p [text]",
    "f_l_form": "F_L: code sum of mean max(L + 2, 0), text sum of mean L",
    "f_x_form": "F_X: code sum of mean (1 - depth), text sum of mean depth",
    "f_f_form": "F_F: code sum of (2 - 2 used/10), text sum of (1 - used/10)",
}

# Options exposed under another name: tanh_sensors is the ``sensor_input`` choice.
_RENAMED = {"tanh_sensors"}

# Limits (docs/job-files.md#limits). The fleet (six robots) and the controller network are
# fixed; what a job can grow is the simulation's length, and a batch keeps every step's E_p.
MAX_STEPS = 100_000
"""The most control steps (``steps``; 1040 = 52 s in the dissertation) of one simulation."""
MAX_SUBSTEPS = 100
"""The most physics steps per control step (``substeps``; 2 in the dissertation)."""


_KINDS: dict[type, ParamKind] = {int: "int", float: "float", bool: "bool", str: "str"}


def _simulator_params() -> tuple[ParamSpec, ...]:
    """One parameter per ``SimOptions`` field, with the [code] value as default."""
    hints = get_type_hints(SimOptions)
    specs = []
    for f in dataclasses.fields(SimOptions):
        if f.name in _RENAMED:
            continue
        kind = _KINDS[hints[f.name]]
        choices = _options._CHOICES.get(f.name)
        minimum: float | None = None
        maximum: float | None = None
        if f.name in ("steps", "substeps"):
            minimum = 1
            maximum = MAX_STEPS if f.name == "steps" else MAX_SUBSTEPS
        elif f.name == "dt":
            minimum = 1e-6
        specs.append(
            ParamSpec(
                f.name,
                kind,
                f.default,
                _SIM_HELP.get(f.name, "simulator option (see SimOptions)"),
                choices=choices,
                minimum=minimum,
                maximum=maximum,
            )
        )
    return tuple(specs)


_SIMULATOR_PARAMS = _simulator_params()


class AssemblyFamily(Family[Controller]):
    """One CTRNN controller, copied onto the six robots of a zero-gravity assembly task."""

    name: ClassVar[str] = "assembly"
    params: ClassVar[tuple[ParamSpec, ...]] = (
        ParamSpec(
            "initial",
            "str",
            "random",
            "random: each connection with probability 2 / (its list's sources); sparse: one",
            choices=("random", "sparse"),
        ),
        ParamSpec(
            "weights",
            "str",
            "code",
            "new weights: code +-1, text U[-1, 1]",
            choices=("code", "text"),
        ),
        ParamSpec(
            "mutation",
            "str",
            "code",
            "a change: code halves, doubles or flips the sign (tau: halves or doubles); text "
            "adds N(0, |v|)",
            choices=("code", "text"),
        ),
        ParamSpec(
            "sensor_input",
            "str",
            "code",
            "sensor neurons take the raw sensors [code] or their tanh [text]",
            choices=("code", "text"),
        ),
        *_SIMULATOR_PARAMS,
    )
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("f_p", "max", "F_P: positioning fitness, 0 if v_max >= 10"),
        MetricSpec("f_p_ungated", "max", "F_P before the collision gate (F_P' of F_S)"),
        MetricSpec("f_l", "max", "F_L: light seeking"),
        MetricSpec("f_x", "max", "F_X: proximity"),
        MetricSpec("f_a", "max", "F_A: robots that were ever welded to a part"),
        MetricSpec("f_f", "max", "F_F: fuel left"),
        MetricSpec("f_c", "max", "F_C: (10 - v_max) / 10, 0 if v_max >= 10"),
        MetricSpec("v_max", "min", "the fastest collision speed of the run"),
        MetricSpec("ep_final", "min", "positioning error E_p at the last step"),
        MetricSpec("ep_min", "min", "the smallest positioning error E_p of the run"),
        MetricSpec("connections", "min", "connections of the controller (sparsity)"),
    )
    objectives: ClassVar[tuple[str, ...]] = ("f_p",)
    cacheable: ClassVar[bool] = True
    scaffolded: ClassVar[bool] = True
    replayable: ClassVar[bool] = True
    evaluation_params: ClassVar[tuple[str, ...] | None] = (
        "sensor_input",
        *(spec.name for spec in _SIMULATOR_PARAMS),
    )

    def sim_options(self, params: Params) -> SimOptions:
        """The simulator options of resolved ``params``."""
        values = {spec.name: params[spec.name] for spec in _SIMULATOR_PARAMS}
        return SimOptions(**values, tanh_sensors=params["sensor_input"] == "text")

    def encode(self, genome: Controller, params: Params) -> bytes:
        return _genome.encode(genome)

    def decode(self, data: bytes, params: Params) -> Controller:
        return _genome.decode(data)

    def to_json(self, genome: Controller, params: Params) -> dict[str, Any]:
        return _genome.to_json(genome)

    def from_json(self, obj: Any, params: Params) -> Controller:
        return _genome.from_json(obj)

    def initial(self, rng: RandomStream, params: Params) -> tuple[Controller, str]:
        return _variation.initial(rng, params)

    def mutate(
        self, genome: Controller, rng: RandomStream, params: Params
    ) -> tuple[Controller, str]:
        return _variation.mutate(genome, rng, params)

    def evaluate_batch(
        self, genomes: Sequence[Controller], params: Params
    ) -> dict[str, np.ndarray]:
        connections = np.array([_genome.connection_count(g) for g in genomes], dtype=np.float64)
        if not genomes:
            return {m.name: np.zeros(0) for m in self.metrics}
        # Imported here so that importing the family does not import pybullet.
        from evoplat_workers.assembly._simulate import simulate_batch

        columns = simulate_batch(list(genomes), self.sim_options(params))
        out = {
            m.name: np.asarray(columns[m.name], dtype=np.float64)
            for m in self.metrics
            if m.name != "connections"
        }
        out["connections"] = connections
        return out

    def scaffolding(self, params: Params) -> Scaffolding:
        """F_P is the goal; F_S combines the components with a lineage's coefficients."""
        return _AssemblyScaffolding()

    def replay_page(
        self,
        genome: Controller,
        params: Params,
        title: str,
        *,
        recorded: Mapping[str, float] | None = None,
        lineage: Mapping[str, Any] | None = None,
    ) -> str:
        """The simulation of ``genome`` as one offline HTML page (``_replay``): the recorded
        metrics beside the replayed ones, the lineage's scaffolding coefficients alpha, the
        controller's JSON form, a 3-D animation of the parts, robots, tethers and welds, and
        E_p and the fitness components over time."""
        # Imported here: plotly and pybullet are needed only for a replay.
        from evoplat_workers.assembly._replay import replay_page

        return replay_page(
            genome,
            self.sim_options(params),
            title,
            recorded=recorded,
            lineage=lineage,
            genome_json=self.to_json(genome, params),
        )

    def summarize(
        self, front: Sequence[Controller], params: Params, best: Controller | None = None
    ) -> dict[str, float]:
        out = {"front_size": float(len(front))}
        if best is not None:
            out["best_connections"] = float(_genome.connection_count(best))
        return out


family = AssemblyFamily()
"""The registered instance (entry point ``evoplat.families: assembly``)."""
