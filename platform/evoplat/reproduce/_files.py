"""Reading the original evolution server's files: its configuration and its logs."""

from __future__ import annotations

import configparser
import re
from dataclasses import dataclass, field
from pathlib import Path

from evoplat.errors import InputError


def read_ini(path: str | Path) -> dict[str, dict[str, str]]:
    """The sections of an ``evs.ini`` (keys keep their case; ``;`` and ``#`` start comments)."""
    parser = configparser.ConfigParser(inline_comment_prefixes=(";", "#"), interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    try:
        with open(path, encoding="utf-8") as handle:
            parser.read_file(handle)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (configparser.Error, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise InputError(f"{path}: not an evolution server configuration: {first}") from None
    return {name: dict(parser[name]) for name in parser.sections()}


@dataclass(frozen=True)
class LoggedGenome:
    """One line of a best-individual log: ``generation score id values...``."""

    generation: int
    score: str
    local_id: int
    values: tuple[int, ...]


@dataclass(frozen=True)
class BestLog:
    """A ``bestIndividual<seed>.log``: its header parameters and one line per generation."""

    path: str
    evolver_params: dict[str, str] = field(default_factory=dict)
    individual_params: dict[str, str] = field(default_factory=dict)
    lines: tuple[LoggedGenome, ...] = ()

    @property
    def seed(self) -> int | None:
        """The run seed, from the header or else from the file name."""
        if "randomSeed" in self.evolver_params:
            return int(float(self.evolver_params["randomSeed"]))
        found = re.search(r"(\d+)\.log$", self.path)
        return int(found.group(1)) if found else None


_PAIR = re.compile(r"'([^']+)': ")


def _header_dict(text: str) -> dict[str, str]:
    """``{'a': 1,'b': random}`` as the original wrote it (values unquoted) -> strings."""
    body = text.strip()
    if body.startswith("{") and body.endswith("}"):
        body = body[1:-1]
    keys = list(_PAIR.finditer(body))
    out: dict[str, str] = {}
    for i, match in enumerate(keys):
        end = keys[i + 1].start() if i + 1 < len(keys) else len(body)
        out[match.group(1)] = body[match.end() : end].rstrip(",").strip()
    return out


def read_best_log(path: str | Path) -> BestLog:
    """Parse a best-individual log.

    Raises:
        InputError: naming the file and line that cannot be read.
    """
    evolver: dict[str, str] = {}
    individual: dict[str, str] = {}
    lines: list[LoggedGenome] = []
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            if line.startswith("# Evolver parameters:"):
                evolver = _header_dict(line.split(":", 1)[1])
            elif line.startswith("# Individual parameters:"):
                individual = _header_dict(line.split(":", 1)[1])
            continue
        parts = line.split()
        try:
            generation, score, local_id = int(parts[0]), parts[1], int(parts[2])
            float(score)
            values = tuple(_integers(parts[3:]))
        except (IndexError, ValueError):
            raise InputError(
                f"{path}: line {number}: expected 'generation score id values...', "
                f"got {line[:60]!r}"
            ) from None
        lines.append(LoggedGenome(generation, score, local_id, values))
    if not lines:
        raise InputError(f"{path}: no logged generations")
    return BestLog(str(path), evolver, individual, tuple(lines))


_FRONT_FILE = re.compile(r"paretoFront_gen(\d+)\.log$")
_POPULATION_FILE = re.compile(r"population\d*_gen(\d+)\.log$")


def read_front_logs(folder: str | Path) -> dict[int, tuple[LoggedGenome, ...]]:
    """The server's ``paretoFront_gen<G>.log`` files in ``folder`` (written with
    ``logParetoFrontKeepAllGenerations``): generation -> front members in order."""
    return _read_member_logs(folder, "paretoFront_gen*.log", _FRONT_FILE)


def read_population_logs(folder: str | Path) -> dict[int, tuple[LoggedGenome, ...]]:
    """The server's ``population[<seed>]_gen<G>.log`` files: generation -> the whole sorted
    population."""
    return _read_member_logs(folder, "population*_gen*.log", _POPULATION_FILE)


def _read_member_logs(
    folder: str | Path, pattern: str, name: re.Pattern[str]
) -> dict[int, tuple[LoggedGenome, ...]]:
    fronts: dict[int, tuple[LoggedGenome, ...]] = {}
    for path in sorted(Path(folder).glob(pattern)):
        found = name.search(path.name)
        if found is None:
            continue
        generation = int(found.group(1))
        members = []
        for number, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            parts = line.split()
            try:
                float(parts[0])
                members.append(
                    LoggedGenome(generation, parts[0], int(parts[1]), tuple(_integers(parts[2:])))
                )
            except (IndexError, ValueError):
                raise InputError(
                    f"{path}: line {number}: expected 'score id values...', got {line[:60]!r}"
                ) from None
        fronts[generation] = tuple(members)
    return fronts


def _integers(texts: list[str]) -> list[int]:
    """Logged weights: integers, or floats with nothing after the point (numpy floats)."""
    out = []
    for text in texts:
        value = float(text)
        if not value.is_integer():
            raise ValueError(text)
        out.append(int(value))
    return out


def py2_str(number: float) -> str:
    """Python 2's ``str(float)``: 12 significant digits, ``.0`` added to a whole number."""
    text = "%.12g" % number
    if text.lstrip("-").isdigit():
        text += ".0"
    return text


def afpr(number: float, precision: int = 10) -> str:
    """The original's "alignable floating point representation" of a score."""
    if number < 0:
        return f"%0.{precision}f" % number
    return f"%0.{precision + 1}f" % number
