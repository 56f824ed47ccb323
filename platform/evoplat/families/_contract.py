"""The contract a genome family implements.

A family is everything evoplat needs to know about one kind of genome: how to store it, how to
make and vary one, and how to evaluate many at once. Families live in ``evoplat_workers`` and
reach the platform only through this module; the platform finds them only by the name of an
installed entry point (``evoplat.families``), never by importing what a job file names.

Rules every family follows:

* ``evaluate_batch`` is deterministic: a genome's metrics do not depend on the process, on the
  batch it is in or on its position in that batch, and no randomness is used.
* ``initial`` and ``mutate`` draw randomness only from the stream they are given (it is owned by
  the run's algorithm, so a run is a pure function of its seed).
* Genomes are immutable values; ``mutate`` returns a new one.
* ``encode`` gives compact bytes that ``decode`` turns back into an equal genome; the bytes are
  data, never code (no pickle).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, Literal, Protocol, TypeVar

import numpy as np

from evoplat.errors import EvaluationError, ParamError
from evoplat.families._params import ParamSpec, resolve_params

G = TypeVar("G")

Params = Mapping[str, Any]
"""A family's resolved parameters: every declared key present, defaults filled in."""

Metrics = dict[str, float]
"""One genome's metrics, by name."""


class RandomStream(Protocol):
    """The only source of randomness a family may use (owned by the run's algorithm)."""

    def random(self) -> float:
        """One uniform draw in [0, 1)."""
        ...

    def below(self, n: int) -> int:
        """One uniform integer in [0, n); ``below(1)`` is 0 and consumes nothing."""
        ...

    def uniforms(self, count: int) -> np.ndarray:
        """``count`` uniform draws in [0, 1), in draw order."""
        ...


@dataclass(frozen=True)
class MetricSpec:
    """One number that ``evaluate_batch`` returns for every genome.

    Attributes:
        name: the metric's name (a column in exports).
        goal: ``"min"`` or ``"max"`` when the metric can be an objective, else ``None``.
        help: one line for the documentation.
        selection_format: if set, objectives compare ``float(selection_format % value)``
            instead of the full-precision value (the original servers selected on printed
            values); the full value is what is stored.
        worst: the value a genome gets for this metric when its evaluation failed.
    """

    name: str
    goal: Literal["min", "max"] | None
    help: str
    selection_format: str | None = None

    @property
    def worst(self) -> float:
        if self.goal == "max":
            return -math.inf
        if self.goal == "min":
            return math.inf
        return math.nan

    def for_selection(self, value: float) -> float:
        """The value as selection compares it."""
        if self.selection_format is None or not math.isfinite(value):
            return value
        return float(self.selection_format % value)


class Scaffolding(ABC):
    """A family whose fitness an algorithm combines per lineage (scaffolding meta-evolution).

    Evaluation returns the fitness components as metrics; the algorithm keeps one coefficient
    vector per lineage and asks this object to combine them into the scaffolded fitness F_S,
    so that a genome is never evaluated again because coefficients changed.
    """

    primary: str
    """The metric that is the real goal (maximised), e.g. the assembly family's ``f_p``."""
    size: str | None = None
    """A metric to minimise beside F_S in the sparsity-biased variant (e.g. ``connections``)."""

    @abstractmethod
    def random_coefficients(self, rng: RandomStream) -> tuple[float, ...]:
        """A fresh coefficient vector, drawn from ``rng``."""

    @abstractmethod
    def mutate_coefficients(
        self, coefficients: tuple[float, ...], rng: RandomStream, bounded: bool
    ) -> tuple[float, ...]:
        """A mutated copy of ``coefficients`` (``bounded``: kept within the family's range)."""

    @abstractmethod
    def fixed_coefficients(self) -> tuple[float, ...]:
        """The coefficients of the fixed-by-hand control (e.g. all ones)."""

    @abstractmethod
    def scaffolded(self, metrics: Metrics, coefficients: tuple[float, ...]) -> float:
        """F_S of a genome with ``metrics`` in a lineage with ``coefficients``."""


class Family(ABC, Generic[G]):
    """A genome family: codec, variation and batched evaluation.

    Subclasses set the class attributes and implement the abstract methods. Parameters are
    always the resolved mapping returned by :meth:`resolve`.
    """

    name: ClassVar[str]
    """The family's registered name (the job file's ``[family] name``)."""

    params: ClassVar[tuple[ParamSpec, ...]]
    """The keys of the job file's ``[family]`` table."""

    metrics: ClassVar[tuple[MetricSpec, ...]]
    """What ``evaluate_batch`` returns, in column order."""

    objectives: ClassVar[tuple[str, ...]]
    """Default objectives for algorithms, most important first (names from ``metrics``)."""

    legacy_rng: ClassVar[bool] = False
    """Whether ``initial`` and ``mutate`` make the original evolution server's draws, so that
    ``[experiment] rng = "evs-legacy"`` replays original runs (see ``legacy_ids``)."""

    population_order: ClassVar[str] = "children-first"
    """How the original server put a generation together before sorting it: children then the
    old front ("children-first", the 2018 Arrowbot server) or the front then the children
    ("front-first", the 2015 server). It decides the order of genomes with equal scores."""

    cacheable: ClassVar[bool] = True
    """Whether a genome's metrics may be remembered and reused (evaluation is deterministic and
    depends only on the genome and the evaluation parameters)."""

    replayable: ClassVar[bool] = False
    """Whether :meth:`replay_page` gives a page (``evoplat replay`` and the report link to
    it)."""

    scaffolded: ClassVar[bool] = False
    """Whether the fitness is scaffolded: :meth:`scaffolding` gives a :class:`Scaffolding`
    (the ``scaffolding-lineages`` algorithm accepts only such a family)."""

    evaluation_params: ClassVar[tuple[str, ...] | None] = None
    """The parameters that change evaluation results (``None``: all of them). Runs whose
    evaluation parameters agree may share one evaluation batch."""

    # -- parameters ------------------------------------------------------------------------

    def resolve(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        """Validate a ``[family]`` table (without ``name``) and fill in defaults.

        Raises:
            ParamError: naming the key and what was expected.
        """
        params = resolve_params(self.params, raw)
        self.check(params)
        return params

    def check(self, params: Params) -> None:
        """Cross-parameter checks; raise :class:`ParamError` for a bad combination."""

    def metric(self, name: str) -> MetricSpec:
        """The spec of the metric called ``name``."""
        for spec in self.metrics:
            if spec.name == name:
                return spec
        known = ", ".join(m.name for m in self.metrics)
        raise ParamError(name, f"a metric of family {self.name} ({known})", has_got=False)

    def evaluation_key(self, params: Params) -> tuple[tuple[str, Any], ...]:
        """A hashable key: runs with equal keys evaluate identically and may share batches."""
        names = self.evaluation_params if self.evaluation_params is not None else sorted(params)
        return tuple((n, _hashable(params[n])) for n in names)

    # -- codec -----------------------------------------------------------------------------

    @abstractmethod
    def encode(self, genome: G, params: Params) -> bytes:
        """Compact bytes for the store."""

    @abstractmethod
    def decode(self, data: bytes, params: Params) -> G:
        """The genome ``encode`` wrote; raises :class:`GenomeFormatError` for bad bytes."""

    @abstractmethod
    def to_json(self, genome: G, params: Params) -> dict[str, Any]:
        """The genome's documented JSON form (for people, exports and ``evoplat evaluate``)."""

    @abstractmethod
    def from_json(self, obj: Any, params: Params) -> G:
        """Parse the JSON form; raises :class:`GenomeFormatError` naming what is wrong."""

    # -- variation -------------------------------------------------------------------------

    @abstractmethod
    def initial(self, rng: RandomStream, params: Params) -> tuple[G, str]:
        """A genome of the initial population and the name of how it was made."""

    @abstractmethod
    def mutate(self, genome: G, rng: RandomStream, params: Params) -> tuple[G, str]:
        """A mutated copy of ``genome`` and the name of the operator that made it."""

    # -- evaluation ------------------------------------------------------------------------

    @abstractmethod
    def evaluate_batch(self, genomes: Sequence[G], params: Params) -> dict[str, np.ndarray]:
        """Evaluate many genomes at once: one array of ``len(genomes)`` values per metric."""

    def summarize(
        self, front: Sequence[G], params: Params, best: G | None = None
    ) -> dict[str, float]:
        """Family-specific numbers about a generation: its front (e.g. Arrowbot's μ) and its
        best genome."""
        return {}

    def selection_format(self, metric: str, params: Params) -> str | None:
        """The format selection rounds ``metric`` through (default: the MetricSpec's)."""
        return self.metric(metric).selection_format

    def scaffolding(self, params: Params) -> Scaffolding | None:
        """How this family's fitness is scaffolded, for the ``scaffolding-lineages``
        algorithm; ``None`` (the default): it is not. A family that gives one sets
        :attr:`scaffolded`."""
        return None

    def replay_page(
        self,
        genome: G,
        params: Params,
        title: str,
        *,
        recorded: Mapping[str, float] | None = None,
        lineage: Mapping[str, Any] | None = None,
    ) -> str | None:
        """A self-contained HTML page that replays one evaluation of ``genome`` (what
        ``evoplat replay`` writes), or ``None`` if the family has no replay (the default).

        Args:
            genome: the genome to simulate again.
            params: the run's resolved family parameters.
            title: the page's heading (the CLI names the run and the genome).
            recorded: the genome's metrics as the run recorded them, to show beside the
                replayed ones (evaluation is deterministic, so they must be equal); ``None``:
                nothing to compare with.
            lineage: the genome's lineage, if the run's algorithm keeps lineages: the
                ``lineages`` table's columns (``lineage_id``, ``born_generation``,
                ``ended_generation``, ``parent_lineage_id``, ``origin``) and the keys of its
                JSON ``data`` (e.g. ``coefficients``: the scaffolding coefficients alpha);
                ``None``: the run keeps no lineages.
        """
        return None

    def legacy_ids(self, operator: str) -> tuple[int, int]:
        """How the original server numbered a genome made by ``operator``: ``(ids it used,
        index of the genome's own id among them)``. Used in ``evs-legacy`` mode only."""
        return (1, 0)


def evaluate(family: Family[Any], genomes: Sequence[Any], params: Params) -> list[Metrics]:
    """Evaluate ``genomes`` and return one metrics dict per genome, in order.

    Checks that the family returned every declared metric with one value per genome.
    """
    if not genomes:
        return []
    columns = family.evaluate_batch(genomes, params)
    n = len(genomes)
    out: list[Metrics] = [{} for _ in range(n)]
    for spec in family.metrics:
        if spec.name not in columns:
            raise EvaluationError(f"family {family.name} did not return metric {spec.name!r}")
        values = np.asarray(columns[spec.name], dtype=np.float64)
        if values.shape != (n,):
            raise EvaluationError(
                f"family {family.name} returned {values.shape} values of {spec.name!r} "
                f"for {n} genomes"
            )
        for i, v in enumerate(values.tolist()):
            out[i][spec.name] = v
    return out


def _hashable(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_hashable(v) for v in value)
    if isinstance(value, dict):
        return tuple(sorted((k, _hashable(v)) for k, v in value.items()))
    return value
