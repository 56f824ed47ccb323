"""The fitness components are computed in one place: the replay page's running values end at
the very numbers the evaluation records, for both forms of F_P and F_F."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from evoplat_workers.assembly._fitness import EP_START, V_LIMIT, coherence, positioning
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._replay import replay_data
from evoplat_workers.assembly._simulate import simulate_batch, simulate_trace

from assembly_controllers import random_controller


@pytest.mark.parametrize("forms", [("final", "code"), ("best", "text")])
def test_the_replay_ends_at_the_recorded_components(forms: tuple[str, str]) -> None:
    options = replace(SimOptions(steps=150), f_p_form=forms[0], f_f_form=forms[1])
    controller = random_controller(4)
    recorded = simulate_batch([controller], options)
    components = replay_data(simulate_trace(controller, options), options).components
    for name in ("f_p", "f_p_ungated", "f_c", "f_a", "f_f", "f_l", "f_x", "v_max"):
        assert components[name][-1] == pytest.approx(recorded[name][0], rel=1e-12, abs=1e-12), name


def test_the_formulas_by_hand() -> None:
    ep = np.array([375.0, 300.0, 320.0])
    assert positioning(ep[0], ep[-1], ep.min(), "final") == pytest.approx(55.0)
    assert positioning(ep[0], ep[-1], ep.min(), "best") == pytest.approx(75.0)
    assert EP_START == 375.0 and V_LIMIT == 10.0
    assert list(coherence(np.array([0.0, 5.0, 10.0, 12.0]))) == [1.0, 0.5, 0.0, 0.0]
