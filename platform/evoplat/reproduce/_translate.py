"""From an original server configuration to an evoplat job (``rng = "evs-legacy"``).

Two servers are understood: the 2018 Arrowbot server
(``cluneSimplifiedMorphologyControlIndividuals`` with ``compositeFixedProbabilities``) and the
2015 GRN server (``triVecAdvMutESWLike`` with ``cluneSimplifiedStochastic``, ``cluneSimplified``
or ``afpo2``). A :class:`Dialect` says how each printed its logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from evoplat.errors import InputError
from evoplat.reproduce._files import BestLog, afpr, py2_str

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


def _int(section: dict[str, str], key: str, where: str, default: str | None = None) -> int:
    """``section[key]`` as an integer (``default`` if absent and given)."""
    text = _get(section, key, where) if default is None else section.get(key, default)
    try:
        return int(text)
    except ValueError:
        raise InputError(f"{where} {key} = {text}: expected an integer") from None


def _float(section: dict[str, str], key: str, where: str, default: str | None = None) -> float:
    """``section[key]`` as a finite number (``default`` if absent and given)."""
    text = _get(section, key, where) if default is None else section.get(key, default)
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise InputError(f"{where} {key} = {text}: expected a finite number")
    return value


GRN_EVOLVERS = {
    "cluneSimplifiedStochastic": "stochastic-pareto",
    "cluneSimplified": "stochastic-pareto",
    "afpo2": "age-pareto",
}


@dataclass(frozen=True)
class Dialect:
    """How a server printed a genome's score and values."""

    family: str

    def score_text(self, metrics: dict[str, float], params: dict[str, Any]) -> str:
        if self.family == "arrowbot":
            # The evaluator printed -error as %.10e; the server printed the parsed score.
            return afpr(float("%.10e" % -metrics["error"]))
        # Python 2's str(float): 12 significant digits, of the score the server held.
        fitness = metrics["fitness"]
        if params.get("score_format") == "12g":
            fitness = float("%.12g" % fitness)
        return py2_str(fitness)

    def values(self, genome_json: dict[str, Any]) -> tuple[int, ...]:
        if self.family == "arrowbot":
            return logged_values(genome_json)
        return tuple(v for row in genome_json["matrix"] for v in row)


def dialect_of(family: str) -> Dialect:
    return Dialect(family)


def job_document(
    ini: dict[str, dict[str, str]], log: BestLog, ini_path: str, seed: int | None
) -> dict[str, Any]:
    """The evoplat job that replays the original run configured by ``ini``.

    Raises:
        InputError: the configuration is not one evoplat can replay (says which key).
    """
    classes = ini.get("classes", {})
    evolver = classes.get("evolver", "")
    individual = classes.get("individual", "")
    if evolver in GRN_EVOLVERS and individual == "triVecAdvMutESWLike":
        return _grn_job(ini, log, ini_path, seed)
    indiv = ini.get("indivParams", {})
    evol = ini.get("evolParams", {})
    if evolver not in ARROWBOT_EVOLVERS or individual != "compositeFixedProbabilities":
        raise InputError(
            f"{ini_path}: [classes] evolver = {evolver or '?'}, individual = "
            f"{individual or '?'}: evoplat replays the Arrowbot server "
            f"({', '.join(ARROWBOT_EVOLVERS)} with compositeFixedProbabilities) and the 2015 "
            f"GRN server ({', '.join(GRN_EVOLVERS)} with triVecAdvMutESWLike)"
        )
    where = f"{ini_path}: [indivParams]"
    morph_class = _get(indiv, "compositeClass0", where)
    if morph_class not in MORPHOLOGY_MUTATIONS:
        known = ", ".join(MORPHOLOGY_MUTATIONS)
        raise InputError(f"{where} compositeClass0 = {morph_class}: expected one of {known}")
    if (
        morph_class == "integerVectorSymmetricRangeMutations"
        and _float(indiv, "mutationAmplitudeClass0", where, "1") != 1
    ):
        raise InputError(f"{where} mutationAmplitudeClass0: only 1 (move by one) is replayed")
    if _get(indiv, "compositeClass1", where) != "trinaryWeights":
        raise InputError(f"{where} compositeClass1: expected trinaryWeights")
    n = _int(indiv, "lengthClass0", where)
    if _int(indiv, "lengthClass1", where) != 2 * n * n:
        raise InputError(f"{where} lengthClass1: expected 2 N^2 = {2 * n * n} for N = {n}")
    for key, value in (("initLowerLimitClass0", 0), ("initUpperLimitClass0", n)):
        if key in indiv and _int(indiv, key, where) != value:
            raise InputError(f"{where} {key}: expected {value} (sensors on segments 0..N)")
    ewhere = f"{ini_path}: [evolParams]"
    initial = _initial(evol, ini_path)
    return {
        "experiment": _experiment(log, evol, seed, ini_path),
        "family": {
            "name": "arrowbot",
            "segments": n,
            "p_morphology": _float(indiv, "probabilityOfMutatingClass0", where),
            "morphology_mutation": MORPHOLOGY_MUTATIONS[morph_class],
            "initial_controllers": INITIAL[initial],
            "p_modify": _float(indiv, "mutExplorationClass1", where),
            "insert_delete_ratio": _float(indiv, "mutInsDelRatioClass1", where, "1"),
        },
        "algorithm": {
            "name": "stochastic-pareto",
            "population": _int(evol, "populationSize", ewhere),
            "p_cc": _float(evol, "secondObjectiveProbability", ewhere, "1.0"),
        },
        "execution": {"unit": "segment"},
    }


def _experiment(
    log: BestLog, evol: dict[str, str], seed: int | None, ini_path: str
) -> dict[str, Any]:
    """The replay's [experiment]: one legacy run, as far as the log goes."""
    run_seed = seed if seed is not None else log.seed
    if run_seed is None and "randomSeed" in evol:
        run_seed = _int(evol, "randomSeed", f"{ini_path}: [evolParams]")
    if run_seed is None:
        raise InputError(f"{ini_path}: no randomSeed (give it with --seed)")
    generations = _int(evol, "genStopAfter", f"{ini_path}: [evolParams]")
    return {
        "name": f"reproduce-{run_seed}",
        "description": f"Replay of {log.path} with {ini_path}",
        "rng": "evs-legacy",
        "seeds": [run_seed],
        "generations": min(generations, max(line.generation for line in log.lines)),
    }


def _initial(evol: dict[str, str], ini_path: str) -> str:
    """initialPopulationType, checked, after refusing noisy runs."""
    ewhere = f"{ini_path}: [evolParams]"
    if "noiseAmplitude" in evol:
        raise InputError(f"{ewhere} noiseAmplitude: noisy evaluations are not replayed")
    initial = _get(evol, "initialPopulationType", ewhere)
    if initial not in ("random", "sparse"):
        raise InputError(f"{ewhere} initialPopulationType = {initial}: expected random or sparse")
    return initial


def _grn_job(
    ini: dict[str, dict[str, str]], log: BestLog, ini_path: str, seed: int | None
) -> dict[str, Any]:
    indiv = ini.get("indivParams", {})
    evol = ini.get("evolParams", {})
    evolver = ini["classes"]["evolver"]
    where = f"{ini_path}: [indivParams]"
    length = _int(indiv, "length", where)
    n = math.isqrt(length)
    if n * n != length:
        raise InputError(f"{where} length = {length}: expected N^2 weights")
    ewhere = f"{ini_path}: [evolParams]"
    initial = _initial(evol, ini_path)
    algorithm: dict[str, Any] = {
        "name": GRN_EVOLVERS[evolver],
        "population": _int(evol, "populationSize", ewhere),
    }
    if evolver == "cluneSimplifiedStochastic":
        algorithm.update(p_cc=_float(evol, "secondObjectiveProbability", ewhere), tie_break="none")
    elif evolver == "cluneSimplified":
        algorithm.update(p_cc=1.0, tie_break="none")
    return {
        "experiment": _experiment(log, evol, seed, ini_path),
        "family": {
            "name": "grn",
            "size": n,
            "initial": initial,
            "node_probability": _float(indiv, "mutProbability", where),
            "p_density_preserving": _float(indiv, "mutExploration", where),
            "insert_delete_ratio": _float(indiv, "mutInsDelRatio", where, "1"),
            "modularity": "best",
        },
        "algorithm": algorithm,
        "execution": {"unit": "segment"},
    }


def logged_values(genome_json: dict[str, Any]) -> tuple[int, ...]:
    """A genome's values in the order the original logged them (morphology, then controller)."""
    return tuple(genome_json["morphology"]) + tuple(genome_json["controller"])
