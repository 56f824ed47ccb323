"""The numbers behind the report's figures, against hand computations on small frames.

The t quantiles are from a printed table (Student's t, two-sided 95%: 12.7062 for 1 degree of
freedom, 4.3027 for 2, 3.1824 for 3), not from scipy, which the code uses.
"""

from __future__ import annotations

import math

import pandas as pd
import pytest

import evoplat.analysis as ea
from evoplat.errors import InputError

T95 = {1: 12.7062, 2: 4.3027, 3: 3.1824}


def frames() -> tuple[pd.DataFrame, pd.DataFrame]:
    """Eight runs: two swept keys (a in {0, 1}, b in {x, y}), two replicates each, three
    generations; value = a + (0.5 if b == y) + replicate + generation / 10."""
    runs, gens = [], []
    run_id = 0
    for a in (0, 1):
        for b in ("x", "y"):
            for replicate in (0, 1):
                run_id += 1
                runs.append(
                    {
                        "run_id": run_id,
                        "status": "finished" if run_id != 8 else "interrupted",
                        "family.a": a,
                        "algorithm.b": b,
                        "family.fixed": 3,
                    }
                )
                for generation in range(3):
                    value = a + (0.5 if b == "y" else 0.0) + replicate + generation / 10
                    gens.append(
                        {
                            "run_id": run_id,
                            "generation": generation,
                            "best_genome_id": 0,
                            "best_error": value,
                            "size": float(replicate),
                        }
                    )
    return pd.DataFrame(gens), pd.DataFrame(runs)


def test_mean_interval_is_a_t_interval_clipped_to_the_bounds() -> None:
    iv = ea.mean_interval([1.0, 2.0, 3.0, 4.0])
    sd = math.sqrt(((1.5**2) * 2 + (0.5**2) * 2) / 3)
    assert iv.mean == 2.5 and iv.median == 2.5 and iv.n == 4
    assert iv.low == pytest.approx(2.5 - T95[3] * sd / 2, abs=1e-3)
    assert iv.high == pytest.approx(2.5 + T95[3] * sd / 2, abs=1e-3)
    clipped = ea.mean_interval([0.0, 1.0], bounds=(0.0, 1.0))
    assert (clipped.low, clipped.high) == (0.0, 1.0)  # 0.5 +- 12.7 * 0.354 leaves [0, 1]
    assert ea.mean_interval([7.0]).low == ea.mean_interval([7.0]).high == 7.0
    assert math.isnan(ea.mean_interval([]).mean)


def test_holm_by_hand() -> None:
    # sorted 0.01, 0.03, 0.04 -> 3 x 0.01, 2 x 0.03, max(0.06, 1 x 0.04)
    assert ea.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert ea.holm([0.5, 0.9]) == [1.0, 1.0]


def test_curves_keep_every_grid_point_apart() -> None:
    gens, runs = frames()
    data = ea.curves(gens, runs, metric="best_error")
    assert set(data.group) == {
        f"family.a = {a}, algorithm.b = {b}" for a in (0, 1) for b in ("x", "y")
    }
    point = data[(data.group == "family.a = 1, algorithm.b = y") & (data.generation == 2)].iloc[0]
    # replicates 1.7 and 2.7: mean 2.2, sd 0.7071, t(1) = 12.706 -> clipped to the range 0..2.7
    assert point["mean"] == pytest.approx(2.2) and point.runs == 2
    assert point.low == pytest.approx(0.0) and point.high == pytest.approx(2.7)
    one = ea.curves(gens, runs, metric="best_error", by="family.a")
    cell = one[(one.group == "family.a = 0") & (one.generation == 0)].iloc[0]
    values = [0.0, 1.0, 0.5, 1.5]
    sd = pd.Series(values).std()
    assert cell["mean"] == pytest.approx(0.75) and cell.runs == 4
    assert cell.high == pytest.approx(0.75 + T95[3] * sd / 2, abs=1e-3)
    both = ea.curves(gens, runs, metric="best_error", by=["algorithm.b", "family.a"])
    assert "algorithm.b = x, family.a = 0" in set(both.group)


def test_unknown_metric_or_key_is_one_line() -> None:
    gens, runs = frames()
    with pytest.raises(InputError, match=r"unknown metric 'nope' \(the generations have: "):
        ea.curves(gens, runs, metric="nope")
    with pytest.raises(InputError, match=r"unknown parameter 'family.x' to group by"):
        ea.curves(gens, runs, metric="best_error", by="family.x")
    with pytest.raises(InputError):
        ea.curves(gens, runs, metric="run_id")


def test_band_and_line_share_colour_and_legend_group() -> None:
    gens, runs = frames()
    fig = ea.plot_curves(ea.curves(gens, runs, metric="best_error"))
    assert len(fig.data) == 8
    for band, line in zip(fig.data[::2], fig.data[1::2], strict=True):
        assert band.legendgroup == line.legendgroup == line.name
        assert band.showlegend is False
        r, g, b = (int(line.line.color[i : i + 2], 16) for i in (1, 3, 5))
        assert band.fillcolor == f"rgba({r},{g},{b},0.2)"
    assert len({line.line.color for line in fig.data[1::2]}) == 4


def test_grid_summary_and_reached_generation() -> None:
    gens, runs = frames()
    # Run 3 (a = 0, b = y, replicate 0) gets its final value already at generation 1.
    gens.loc[(gens.run_id == 3) & (gens.generation == 2), "best_error"] = 0.6
    summary = ea.grid_summary(gens, runs, metrics=["best_error"]).set_index("group")
    row = summary.loc["family.a = 0, algorithm.b = y"]
    assert (row.finished, row.runs) == (2, 2)
    assert row["best_error mean"] == pytest.approx((0.6 + 1.7) / 2)
    assert row["best_error median"] == pytest.approx((0.6 + 1.7) / 2)
    assert row["best_error reached"] == pytest.approx((1 + 2) / 2)
    assert summary.loc["family.a = 1, algorithm.b = y"].finished == 1  # run 8 interrupted


def test_comparisons_by_hand() -> None:
    gens, runs = frames()
    table = ea.comparisons(gens, runs, metric="best_error", at=[2], by="family.a")
    (row,) = table.itertuples()
    # a = 0: 0.2, 1.2, 0.7, 1.7; a = 1: 1.2, 2.2, 1.7, 2.7. U counts the pairs where a = 0 is
    # larger (ties half): 1.7 > 1.2 and two ties (1.2 = 1.2, 1.7 = 1.7) -> U = 1 + 1 = 2.
    assert (row.a, row.b, row.n_a, row.n_b) == ("family.a = 0", "family.a = 1", 4, 4)
    assert row.u == pytest.approx(2.0) and row.a12 == pytest.approx(2 / 16)
    assert 0.05 < row.p < 0.2 and row.p_holm == row.p  # one pair: Holm changes nothing
    table = ea.comparisons(gens, runs, metric="best_error", at=[0, 2])
    assert len(table) == 2 * 6  # four conditions: six pairs per generation
    for _, part in table.groupby("generation"):
        assert part.p_holm.tolist() == pytest.approx(ea.holm(part.p.tolist()))


def test_separated_samples_give_the_exact_p() -> None:
    result = ea.comparisons(*_separated(), metric="best_error", at=[0], by="family.a")
    (row,) = result.itertuples()
    # x = 1, 2, 3 against y = 4, 5, 6: U = 0; exact two-sided p = 2 / C(6, 3) = 0.1.
    assert row.u == 0.0 and row.a12 == 0.0 and row.p == pytest.approx(0.1)


def _separated() -> tuple[pd.DataFrame, pd.DataFrame]:
    runs = pd.DataFrame(
        {"run_id": range(1, 7), "status": "finished", "family.a": [0] * 3 + [1] * 3}
    )
    gens = pd.DataFrame(
        {
            "run_id": range(1, 7),
            "generation": 0,
            "best_genome_id": 0,
            "best_error": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        }
    )
    return gens, runs


def test_sweep_values_hold_the_other_keys_apart() -> None:
    gens, runs = frames()
    panel = ea.sweep_values(gens, runs, metric="best_error", parameter="family.a", at=[2])
    assert set(panel.others) == {"algorithm.b = x", "algorithm.b = y"}
    cell = panel[(panel.others == "algorithm.b = x") & (panel.value == 1)].iloc[0]
    assert cell["mean"] == pytest.approx((1.2 + 2.2) / 2) and cell.runs == 2
    with pytest.raises(InputError):
        ea.sweep_values(gens, runs, metric="best_error", parameter="family.nope", at=[2])


def test_default_generations_end_where_every_run_has_got() -> None:
    gens, _ = frames()
    assert ea.default_generations(gens) == [1, 2]  # round(2/3), round(4/3), 2
    shorter = gens[~((gens.run_id == 1) & (gens.generation == 2))]
    assert ea.default_generations(shorter, count=2) == [0, 1]


def test_many_conditions_compare_neighbours_only() -> None:
    """Ten values of a and two of b: 20 conditions, 190 pairs in all; neighbours are the 9
    steps of a for each b and the 10 pairs across b: 28."""
    runs = pd.DataFrame(
        [
            {"run_id": i * 2 + j + 1, "status": "finished", "family.a": i, "algorithm.b": b}
            for i in range(10)
            for j, b in enumerate(("x", "y"))
        ]
    )
    pairs = ea.neighbour_pairs(runs)
    assert len(pairs) == 28 and len(set(pairs)) == 28
    assert ("family.a = 3, algorithm.b = x", "family.a = 4, algorithm.b = x") in pairs
    assert ("family.a = 3, algorithm.b = x", "family.a = 3, algorithm.b = y") in pairs
    assert ("family.a = 3, algorithm.b = x", "family.a = 5, algorithm.b = x") not in pairs
    gens = pd.DataFrame(
        {"run_id": runs.run_id, "generation": 0, "best_genome_id": 0, "best_error": runs.run_id}
    )
    table = ea.comparisons(gens, runs, metric="best_error", at=[0])
    assert len(table) == 28  # auto: more than ALL_PAIRS_UP_TO conditions
    assert len(ea.comparisons(gens, runs, metric="best_error", at=[0], pairs="all")) == 190
    with pytest.raises(InputError):
        ea.comparisons(gens, runs, metric="best_error", at=[0], pairs="some")
