"""Reading the original evolution server's files: its configuration and its logs."""

from __future__ import annotations

import configparser
import re
import tarfile
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from evoplat.errors import InputError


def read_ini(path: str | Path) -> dict[str, dict[str, str]]:
    """The sections of an ``evs.ini`` (keys keep their case; ``;`` and ``#`` start comments)."""
    parser = configparser.ConfigParser(inline_comment_prefixes=(";", "#"), interpolation=None)
    # typeshed declares optionxform a method; assigning str is configparser's documented way
    # to keep the keys' case.
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    try:
        with open(path, encoding="utf-8") as handle:
            parser.read_file(handle)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as exc:  # a folder, no permission
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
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
            text = self.evolver_params["randomSeed"]
            try:
                return int(float(text))
            except (ValueError, OverflowError):
                raise InputError(
                    f"{self.path}: header randomSeed = {text}: expected an integer"
                ) from None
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


_FRONT_FILE = re.compile(r"paretoFront_gen(\d+)\.log")
_POPULATION_FILE = re.compile(r"population\d*_gen(\d+)\.log")

MemberLogs = dict[int, tuple[LoggedGenome, ...]]
"""generation -> the members a server logged for it, in order."""


def read_front_logs(source: str | Path) -> MemberLogs:
    """The server's ``paretoFront_gen<G>.log`` files (written with
    ``logParetoFrontKeepAllGenerations``), from a folder or from a tar archive such as the
    ``paretoFronts.tgz`` the runs were shipped in: generation -> front members in order.

    Raises:
        InputError: ``source`` is neither, or a log cannot be read (names file and line).
    """
    return _read_member_logs(source, _FRONT_FILE)


def read_population_logs(source: str | Path) -> MemberLogs:
    """The server's ``population[<seed>]_gen<G>.log`` files, from a folder or a tar archive:
    generation -> the whole sorted population."""
    return _read_member_logs(source, _POPULATION_FILE)


FRONT_ARCHIVE = "paretoFronts.tgz"
"""The archive a run's front logs were shipped in; looked for beside the best-individual log."""


def logs_for_replay(
    log_path: str | Path, fronts: str | Path | None, populations: str | Path | None
) -> tuple[MemberLogs, MemberLogs]:
    """The front and population logs to compare a replay with.

    ``fronts`` and ``populations`` (a folder or an archive) must hold logs of their kind when
    given. When not, the best-individual log's folder is searched, and for fronts a
    ``paretoFronts.tgz`` beside it; finding none there means there is nothing to compare.

    Raises:
        InputError: a given source holds no logs of its kind, or a log cannot be read.
    """
    beside = Path(log_path).parent
    front_logs = _given(fronts, read_front_logs, "paretoFront_gen<G>.log")
    if front_logs is None:
        front_logs = read_front_logs(beside)
        if not front_logs and (beside / FRONT_ARCHIVE).is_file():
            front_logs = read_front_logs(beside / FRONT_ARCHIVE)
    population_logs = _given(populations, read_population_logs, "population[<seed>]_gen<G>.log")
    if population_logs is None:
        population_logs = read_population_logs(beside)
    return front_logs, population_logs


def _given(
    source: str | Path | None, read: Callable[[str | Path], MemberLogs], what: str
) -> MemberLogs | None:
    if source is None:
        return None
    logs = read(source)
    if not logs:
        raise InputError(f"{source}: no {what} files in it")
    return logs


def _read_member_logs(source: str | Path, name: re.Pattern[str]) -> MemberLogs:
    logs: MemberLogs = {}
    for generation, where, text in _log_files(Path(source), name):
        if generation in logs:
            raise InputError(f"{where}: a second log of generation {generation}")
        logs[generation] = _members(generation, where, text)
    return logs


def _log_files(path: Path, name: re.Pattern[str]) -> Iterator[tuple[int, str, str]]:
    """(generation, where, text) of every file in a folder or tar archive whose name is
    ``name``. An archive is read in memory, never unpacked, so its member paths do not
    matter."""
    if path.is_dir():
        for file in sorted(path.iterdir()):
            found = name.fullmatch(file.name)
            if found and file.is_file():
                yield int(found.group(1)), str(file), _text(file.read_bytes(), str(file))
        return
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    try:
        with tarfile.open(path) as archive:
            for member in sorted(archive.getmembers(), key=lambda m: m.name):
                found = name.fullmatch(PurePosixPath(member.name).name)
                handle = archive.extractfile(member) if found and member.isfile() else None
                if found and handle is not None:
                    where = f"{path}:{member.name}"
                    yield int(found.group(1)), where, _text(handle.read(), where)
    except (tarfile.TarError, EOFError, zlib.error, OSError) as exc:
        raise InputError(f"{path}: not a folder or a readable tar archive: {exc}") from None


def _text(data: bytes, where: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{where}: not a text log") from None


def _members(generation: int, where: str, text: str) -> tuple[LoggedGenome, ...]:
    """The ``score id values...`` lines of one front or population log."""
    members = []
    for number, raw in enumerate(text.splitlines(), start=1):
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
                f"{where}: line {number}: expected 'score id values...', got {line[:60]!r}"
            ) from None
    return tuple(members)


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
