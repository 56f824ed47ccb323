"""The assembly family's scaffolding, for the ``scaffolding-lineages`` algorithm: the goal is
F_P (``f_p``), the sparsity-biased variant minimises ``connections``, and F_S combines the
components with a lineage's coefficients (see :mod:`._coefficients`)."""

from __future__ import annotations

from evoplat.families import Metrics, RandomStream, Scaffolding
from evoplat_workers.assembly._coefficients import (
    COEFFICIENTS,
    mutate_coefficients,
    random_coefficients,
    scaffolded_fitness,
)


class AssemblyScaffolding(Scaffolding):
    """F_S = f_p_ungated + a0 f_l + a1 f_x + a2 f_a + a3 f_f + a4 f_c."""

    primary = "f_p"
    size = "connections"

    def random_coefficients(self, rng: RandomStream) -> tuple[float, ...]:
        return random_coefficients(rng)

    def mutate_coefficients(
        self, coefficients: tuple[float, ...], rng: RandomStream, bounded: bool
    ) -> tuple[float, ...]:
        return mutate_coefficients(coefficients, rng, bounded=bounded)

    def fixed_coefficients(self) -> tuple[float, ...]:
        return (1.0,) * COEFFICIENTS

    def scaffolded(self, metrics: Metrics, coefficients: tuple[float, ...]) -> float:
        return scaffolded_fitness(metrics, coefficients)
