"""The analysis API: frames from a run database, ancestry by recursive SQL, figures."""

from __future__ import annotations

from pathlib import Path

import pytest

import evoplat.analysis as ea
from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.store import open_store


@pytest.fixture
def database(db_url: str, small_job: Path) -> str:
    store = open_store(db_url)
    exp, _ = submit(store, load_job(small_job))
    Driver(store, InlineExecutor()).work(experiment_id=exp.id)
    store.close()
    return db_url


def test_frames(database: str) -> None:
    runs = ea.runs_frame(database, "small")
    assert len(runs) == 4 and set(runs["family.p_morphology"]) == {0.0, 0.2}
    assert set(runs["status"]) == {"finished"}
    gens = ea.generations_frame(database, "small")
    assert len(gens) == 4 * 13
    assert {"best_error", "best_connections", "mu_l1", "mu_hamming", "front_size"} <= set(
        gens.columns
    )
    one = ea.generations_frame(database, "small", runs=[int(runs.run_id[0])])
    assert len(one) == 13
    genomes = ea.genomes_frame(database, "small")
    assert genomes.groupby("run_id").genome_id.apply(lambda s: list(s) == list(range(len(s)))).all()
    assert {"error", "connections", "genome", "operator"} <= set(genomes.columns)
    assert (
        ea.population_frame(database, "small").groupby(["run_id", "generation"]).size().eq(12).all()
    )
    fronts = ea.fronts_frame(database, "small")
    merged = fronts.merge(gens, on=["run_id", "generation"])
    assert (
        merged.groupby(["run_id", "generation"]).size()
        == merged.groupby(["run_id", "generation"]).front_size.first()
    ).all()
    assert ea.failures_frame(database, "small").empty


def test_ancestry_goes_back_to_an_initial_genome(database: str) -> None:
    gens = ea.generations_frame(database, "small")
    last = gens[gens.generation == 12].iloc[0]
    chain = ea.ancestry_frame(database, int(last.run_id), int(last.best_genome_id))
    assert chain.depth.tolist() == list(range(len(chain)))
    assert chain.genome_id.iloc[0] == last.best_genome_id
    assert chain.parent_id.iloc[-1] != chain.parent_id.iloc[-1]  # NaN: an initial genome
    assert chain.parent_id.iloc[:-1].astype(int).tolist() == chain.genome_id.iloc[1:].tolist()
    assert chain.birth_generation.is_monotonic_decreasing
    assert (chain.lineage_id == chain.genome_id.iloc[-1]).all()


def test_curves_and_figure(database: str) -> None:
    runs = ea.runs_frame(database, "small")
    gens = ea.generations_frame(database, "small")
    data = ea.curves(gens, runs, metric="best_error")
    assert set(data.group) == {"family.p_morphology = 0.0", "family.p_morphology = 0.2"}
    assert (data.runs == 2).all() and (data.low <= data["mean"]).all()
    figure = ea.plot_curves(data, title="best error", y_label="log10 E")
    assert len(figure.data) == 4
    html = figure.to_html(include_plotlyjs=False)
    assert "best error" in html
