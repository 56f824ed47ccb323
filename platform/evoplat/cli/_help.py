"""One style for every command's help and usage errors.

typer shows Python types as metavars (``--set <list[str]>``, ``--workers <int range>``), puts
arguments in braces under their Python names (``{job}``, ``{run_id}``), and passes on its
validation messages as they are (``Value error, 'xlsx' is not one of ...``, ``Input should be a
valid integer``). :func:`tidy` gives every parameter of the built click commands a metavar in
capitals that says what to give; :func:`plain_message` rewords the validation messages; and
:data:`EXAMPLES` ends every command's help with one or two examples.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

from typer.core import TyperArgument, TyperOption

_OPTION_METAVARS = {
    "--db": "URL",
    "--set": "KEY=VALUE",
    "--ray-address": "ADDRESS",
    "--name": "NAME",
    "--experiment": "EXPERIMENT",
    "--workers": "N",
    "--lease-seconds": "SECONDS",
    "--max-held": "N",
    "--run": "RUN_ID",
    "--seed": "SEED",
    "--fronts": "FILE",
    "--populations": "FILE",
    "--tables": "TABLES",
    "--every": "N",
    "--port": "PORT",
}
"""Metavars by option name; an option that names its own metavar keeps it."""

_ARGUMENT_METAVARS = {
    "family_name": "FAMILY",
    "log_file": "BEST_LOG",
    "ini_file": "EVS_INI",
}
"""Metavars of arguments whose Python name does not say what they are."""

_BY_TYPE = {"int": "N", "float": "NUMBER", "path": "PATH", "str": "TEXT"}


class _Argument(TyperArgument):
    """An argument shown as ``JOB`` (``[JOB]`` if optional) in the usage line, and by its
    metavar alone in the list of arguments."""

    def _usage_display_name(self) -> str:
        name = self.display_name_raw
        if not self.required:
            name = f"[{name}]"
        return name + ("..." if self.nargs != 1 else "")

    def display_type_rich(self, ctx: Any) -> str | None:
        return None


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


class _Option(TyperOption):
    """An option whose allowed range reads ``at least 1`` or ``1 to 86400``, not
    ``1.0<=x<=86400.0``."""

    def _get_number_range_help_str(self) -> str | None:
        low, high = getattr(self, "min", None), getattr(self, "max", None)
        if getattr(self, "count", False) or (low is None and high is None):
            return None
        if high is None:
            return f"at least {_number(low)}" if low is not None else None
        if low is None:
            return f"at most {_number(high)}"
        return f"{_number(low)} to {_number(high)}"


def tidy(command: Any) -> None:
    """Give every parameter of ``command`` (a click command or group, recursively) a metavar
    in capitals, and every command its examples (see the module docstring)."""
    for sub in getattr(command, "commands", {}).values():
        tidy(sub)
    for param in getattr(command, "params", ()):
        if isinstance(param, TyperArgument):
            param.__class__ = _Argument
            metavar = _ARGUMENT_METAVARS.get(param.name or "") or param.metavar or param.name
            param.metavar = (metavar or "VALUE").upper()
        elif not getattr(param, "is_flag", False) and not getattr(param, "count", False):
            if type(param) is TyperOption:
                param.__class__ = _Option
            if param.metavar is None:
                param.metavar = _option_metavar(param)


def _option_metavar(param: Any) -> str:
    for opt in param.opts:
        if opt in _OPTION_METAVARS:
            return _OPTION_METAVARS[opt]
    descriptor = getattr(param, "type_descriptor", None)
    choices = getattr(descriptor, "choices", None)
    if choices:
        return "|".join(str(getattr(c, "value", c)) for c in choices)
    try:
        name = str(param.bare_type()).lower()
    except Exception:  # a typer without bare_type: the generic metavar
        return "VALUE"
    for key, metavar in _BY_TYPE.items():
        if key in name:
            return metavar
    return "VALUE"


_REWORDINGS: Sequence[tuple[re.Pattern[str], str]] = [
    (re.compile(r"Value error, "), ""),
    (re.compile(r"Input should be a valid integer.*"), "expected a whole number"),
    (re.compile(r"Input should be a valid number.*"), "expected a number"),
    (re.compile(r"Input should be a valid boolean.*"), "expected true or false"),
    (re.compile(r"Input should be greater than or equal to (\S+)"), r"must be at least \1"),
    (re.compile(r"Input should be less than or equal to (\S+)"), r"must be at most \1"),
    (re.compile(r"Input should be greater than (\S+)"), r"must be more than \1"),
    (re.compile(r"Input should be less than (\S+)"), r"must be less than \1"),
    (re.compile(r"Input should be (.*)"), r"expected \1"),
    (re.compile(r"^Invalid value for '([^']+)': "), r"\1: "),
    (re.compile(r"^Missing argument '([^']+)'"), r"missing \1"),
    (re.compile(r"^Missing option '([^']+)'"), r"missing \1"),
    (re.compile(r"^No such option: "), "no such option: "),
    (re.compile(r"^No such command '([^']+)'"), r"no such command '\1'"),
    (re.compile(r"^Option '([^']+)' requires an argument"), r"\1 needs a value"),
    (re.compile(r"^Option '([^']+)' does not take a value"), r"\1 takes no value"),
    (re.compile(r"^Got unexpected extra argument(?:\(s\)|s)? \((.*)\)"), r"extra argument: \1"),
]


_OUT_OF_RANGE = re.compile(r"(?:^|: )must be (?:at least|at most|more than|less than) \S+$")


def plain_message(message: str, value: str | None = None) -> str:
    """click's and typer's usage error in evoplat's words (see the module docstring); with
    the ``value`` that was given, if known, after the parameter's name.

    A bounded number given as ``nan``, ``inf`` or ``-inf`` (which typer reads as floats, and
    then finds out of range, as it does ``nan`` whatever the bounds) must be a finite number.
    """
    text = message.rstrip(".")
    for pattern, replacement in _REWORDINGS:
        text = pattern.sub(replacement, text)
    if value is not None and _OUT_OF_RANGE.search(text) and not _finite(value):
        name, sep, _ = text.partition(": ")
        text = f"{name}: must be a finite number" if sep else "must be a finite number"
    if value is not None:
        name, sep, rest = text.partition(": ")
        if sep and name.startswith("-") and " " not in name and repr(value) not in rest:
            text = f"{name} {value!r}: {rest}"
    return text


def _finite(value: str) -> bool:
    """Whether ``value`` is a finite number, or no number at all."""
    try:
        return math.isfinite(float(value))
    except ValueError:
        return True


def given_value(args: Sequence[str], opts: Sequence[str]) -> str | None:
    """The value given on the command line to the option called one of ``opts``."""
    for i, arg in enumerate(args):
        for opt in opts:
            if arg == opt and i + 1 < len(args):
                return args[i + 1]
            if opt.startswith("--") and arg.startswith(opt + "="):
                return arg[len(opt) + 1 :]
    return None


def command_path(group: Any, args: Sequence[str]) -> str:
    """``evoplat run`` for ``evoplat run --set`` (whose error click reports at the top)."""
    path = ["evoplat"]
    command = group
    for arg in args:
        commands = getattr(command, "commands", None)
        if not commands:
            break
        if arg in commands:
            path.append(arg)
            command = commands[arg]
        elif not arg.startswith("-"):
            break
    return " ".join(path)


EXAMPLES: dict[str, list[str]] = {
    "run": [
        "evoplat run jobs/quickstart.toml",
        "evoplat run jobs/fig3_5.toml --set experiment.generations=100 --db results.db",
    ],
    "submit": ["evoplat submit jobs/fig3_5.toml --db postgresql://USER@HOST/DB"],
    "work": ["evoplat work --db postgresql://USER@HOST/DB --ray-address HEAD:6379"],
    "resume": ["evoplat resume", "evoplat resume --experiment quickstart --db results.db"],
    "status": ["evoplat status", "evoplat status --experiment quickstart --runs"],
    "show": ["evoplat show 1", "evoplat show 1 --json"],
    "export": [
        "evoplat export quickstart --out results/quickstart",
        "evoplat export quickstart --out results/q --format csv --tables runs,generations",
    ],
    "evaluate": [
        'echo \'{"morphology": [1, 2, 3], "controller": [0.5, 0, 0, 0, 0.5, 0, 0, 0, 0.5, '
        "0, 0, 0, 0, 0, 0, 0, 0, 0]}' | evoplat evaluate arrowbot --set segments=3"
    ],
    "replay": ["evoplat replay --best --run 1 --out best.html"],
    "report": ["evoplat report quickstart --out report.html"],
    "dashboard": ["evoplat dashboard", "evoplat dashboard --port 8050 --db results.db"],
    "reproduce": [
        "evoplat reproduce LOGS/BestIndividual.log LOGS/evs.ini",
    ],
    "delete": ["evoplat delete quickstart --yes"],
    "rename": ["evoplat rename quickstart quickstart-old"],
    "requeue": ["evoplat requeue quickstart", "evoplat requeue quickstart --interrupted"],
    "db upgrade": ["evoplat db upgrade --db postgresql://USER@HOST/DB"],
    "db check": ["evoplat db check --db results.db"],
}
"""Every command's examples, shown at the end of its ``--help`` (tests/cli/test_help.py
runs each one that does not need a cluster or an original log)."""


def epilog(name: str) -> str:
    """The examples of command ``name`` as a help epilog (``\\b`` keeps click from rewrapping)."""
    lines = EXAMPLES.get(name, [])
    if not lines:
        return ""
    return "\b\nExamples:\n" + "\n".join(f"  {line}" for line in lines)
