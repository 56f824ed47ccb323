"""From an original server configuration to an evoplat job (``rng = "evs-legacy"``)."""

from __future__ import annotations

from typing import Any

from evoplat.errors import InputError
from evoplat.reproduce._files import BestLog

ARROWBOT_EVOLVERS = ("cluneSimplifiedMorphologyControlIndividuals",)
MORPHOLOGY_MUTATIONS = {
    "integerVectorSymmetricRangeMutations": "move",
    "integerVectorRandomJumps": "jump",
}
INITIAL = {"random": "dense", "sparse": "sparse"}


def _get(section: dict[str, str], key: str, where: str) -> str:
    if key not in section:
        raise InputError(f"{where}: missing {key}")
    return section[key]


def job_document(
    ini: dict[str, dict[str, str]], log: BestLog, ini_path: str, seed: int | None
) -> dict[str, Any]:
    """The evoplat job that replays the original run configured by ``ini``.

    Raises:
        InputError: the configuration is not one evoplat can replay (says which key).
    """
    classes = ini.get("classes", {})
    indiv = ini.get("indivParams", {})
    evol = ini.get("evolParams", {})
    evolver = classes.get("evolver", "")
    individual = classes.get("individual", "")
    if evolver not in ARROWBOT_EVOLVERS or individual != "compositeFixedProbabilities":
        raise InputError(
            f"{ini_path}: [classes] evolver = {evolver or '?'}, individual = "
            f"{individual or '?'}: evoplat replays the Arrowbot server "
            f"({', '.join(ARROWBOT_EVOLVERS)} with compositeFixedProbabilities)"
        )
    where = f"{ini_path}: [indivParams]"
    morph_class = _get(indiv, "compositeClass0", where)
    if morph_class not in MORPHOLOGY_MUTATIONS:
        known = ", ".join(MORPHOLOGY_MUTATIONS)
        raise InputError(f"{where} compositeClass0 = {morph_class}: expected one of {known}")
    if (
        morph_class == "integerVectorSymmetricRangeMutations"
        and float(indiv.get("mutationAmplitudeClass0", "1")) != 1
    ):
        raise InputError(f"{where} mutationAmplitudeClass0: only 1 (move by one) is replayed")
    if _get(indiv, "compositeClass1", where) != "trinaryWeights":
        raise InputError(f"{where} compositeClass1: expected trinaryWeights")
    n = int(_get(indiv, "lengthClass0", where))
    if int(_get(indiv, "lengthClass1", where)) != 2 * n * n:
        raise InputError(f"{where} lengthClass1: expected 2 N^2 = {2 * n * n} for N = {n}")
    for key, value in (("initLowerLimitClass0", 0), ("initUpperLimitClass0", n)):
        if key in indiv and int(indiv[key]) != value:
            raise InputError(f"{where} {key}: expected {value} (sensors on segments 0..N)")
    ewhere = f"{ini_path}: [evolParams]"
    initial = _get(evol, "initialPopulationType", ewhere)
    if initial not in INITIAL:
        raise InputError(f"{ewhere} initialPopulationType = {initial}: expected random or sparse")
    if "noiseAmplitude" in evol:
        raise InputError(f"{ewhere} noiseAmplitude: noisy evaluations are not replayed")
    run_seed = seed if seed is not None else log.seed
    if run_seed is None and "randomSeed" in evol:
        run_seed = int(evol["randomSeed"])
    if run_seed is None:
        raise InputError(f"{ini_path}: no randomSeed (give it with --seed)")
    generations = int(_get(evol, "genStopAfter", ewhere))
    last_logged = max(line.generation for line in log.lines)
    return {
        "experiment": {
            "name": f"reproduce-{run_seed}",
            "description": f"Replay of {log.path} with {ini_path}",
            "rng": "evs-legacy",
            "seeds": [run_seed],
            "generations": min(generations, last_logged),
        },
        "family": {
            "name": "arrowbot",
            "segments": n,
            "p_morphology": float(_get(indiv, "probabilityOfMutatingClass0", where)),
            "morphology_mutation": MORPHOLOGY_MUTATIONS[morph_class],
            "initial_controllers": INITIAL[initial],
            "p_modify": float(_get(indiv, "mutExplorationClass1", where)),
            "insert_delete_ratio": float(indiv.get("mutInsDelRatioClass1", "1")),
        },
        "algorithm": {
            "name": "stochastic-pareto",
            "population": int(_get(evol, "populationSize", ewhere)),
            "p_cc": float(evol.get("secondObjectiveProbability", "1.0")),
        },
        "execution": {"unit": "segment"},
    }


def logged_values(genome_json: dict[str, Any]) -> tuple[int, ...]:
    """A genome's values in the order the original logged them (morphology, then controller)."""
    return tuple(genome_json["morphology"]) + tuple(genome_json["controller"])
