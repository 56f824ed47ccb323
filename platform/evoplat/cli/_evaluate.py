"""``evaluate FAMILY``: genomes as JSON lines on stdin, metrics as JSON lines on stdout."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer

from evoplat.cli._common import cli_errors, fail, strict_json
from evoplat.errors import GenomeFormatError, InputError, ParamError

_BATCH = 4096


@cli_errors
def evaluate(
    family_name: Annotated[str, typer.Argument(metavar="FAMILY", help="e.g. arrowbot")],
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="A family parameter, e.g. --set segments=5 (repeatable).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Evaluate genomes read as JSON lines on stdin; write one JSON object of metrics per line.

    Each input line is a genome in the family's JSON form (see docs/user-guide.md); output
    lines come in the same order. Blank lines are skipped. All input is checked before anything
    is evaluated.
    """
    from evoplat.families import evaluate as evaluate_genomes
    from evoplat.families import load_family
    from evoplat.jobs import TOO_DEEP, parse_value, too_deep

    family = load_family(family_name)
    raw: dict[str, object] = {}
    for item in set_ or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise fail(f"--set {_shown(item)}: expected KEY=VALUE, e.g. segments=5")
        try:
            raw[key.strip().removeprefix("family.")] = parse_value(value.strip())
        except InputError as exc:
            raise fail(f"--set {_shown(item)}: {exc}") from None
    try:
        params = family.resolve(raw)
    except ParamError as exc:
        raise fail(f"--set {exc}") from None
    genomes = []
    for number, line in enumerate(sys.stdin, start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise fail(f"stdin line {number}: not JSON ({exc.msg})") from None
        except ValueError:  # an integer of more digits than Python converts (4300)
            raise fail(f"stdin line {number}: a number with too many digits") from None
        except RecursionError:  # the decoder recurses once per level of arrays and objects
            raise fail(f"stdin line {number}: {TOO_DEEP}") from None
        if too_deep(obj):  # a family's decoding would recurse (or numpy refuse) on it
            raise fail(f"stdin line {number}: {TOO_DEEP}")
        try:
            genomes.append(family.from_json(obj, params))
        except GenomeFormatError as exc:
            raise fail(f"stdin line {number}: {exc}") from None
    for start in range(0, len(genomes), _BATCH):
        for metrics in evaluate_genomes(family, genomes[start : start + _BATCH], params):
            sys.stdout.write(json.dumps(strict_json(metrics)) + "\n")
    sys.stdout.flush()


def _shown(item: str) -> str:
    """An option's value as typed, cut short if long (a message is one short line)."""
    return item if len(item) <= 100 else item[:97] + "..."
