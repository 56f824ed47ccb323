"""Every command the docs show runs: README.md's and the user guide's console examples.

Each command is run with the installed console script in a scratch folder (with ``jobs/``
linked in), so a renamed option, a job file that no longer exists or a command that now fails
makes this test fail. A command whose shown output begins with ``error:`` must fail, with that
error. What is run differs from what is printed in these ways only, to keep the suite short:
``evoplat run``/``submit`` of a job file get ``--set experiment.generations=2`` (or keep a
smaller number they give), one replicate, and for the assembly family 40 simulation steps;
``run``/``work``/``resume`` get ``--inline`` unless they name a Ray cluster; and a prompt the
docs show answered with ``y`` is answered with ``--yes``.

README.md's ``sh`` blocks run in order in one folder. Each ``console`` block of the user guide
runs in a folder of its own, after the commands of an HTML comment before it that says what
state the example assumes (``<!-- docs-test: setup CMD && CMD -->``), or in the previous
block's folder (``<!-- docs-test: continue -->``); ``<!-- docs-test: skip REASON -->`` leaves a
block out, saying why (the reasons are listed by ``pytest -rs``).
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tomllib
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
LONG = 2  # generations of a shortened job


@dataclass
class Example:
    """One command of the docs, with what it should say if it is shown to fail."""

    command: str
    error: str | None = None


@dataclass
class Block:
    where: str
    examples: list[Example]
    setup: list[str] = field(default_factory=list)
    cont: bool = False
    skip: str | None = None


def _shortened(command: str) -> str:
    """``command`` as it is run (see the module docstring)."""
    words = shlex.split(command)
    if len(words) < 2 or words[0] != "evoplat":
        return command
    verb = words[1]
    if verb not in ("run", "submit", "work", "resume"):
        return command
    if verb in ("run", "submit"):
        sets = [w for w in words if w.startswith("experiment.generations=")]
        if sets:
            for w in sets:
                value = min(int(w.split("=", 1)[1]), 30)
                words[words.index(w)] = f"experiment.generations={value}"
        else:
            words += ["--set", f"experiment.generations={LONG}"]
        words += _cheaper(words[2], words) if len(words) > 2 else []
    if verb in ("run", "work", "resume") and "--ray-address" not in words:
        words = [w for w in words if w not in ("&",)]
        if "--inline" not in words:
            words.append("--inline")
    return shlex.join(words)


def _cheaper(job: str, words: list[str]) -> list[str]:
    """One replicate (unless the job lists its seeds), and a short assembly simulation."""
    try:
        document = tomllib.loads((ROOT / job).read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return []  # the command's own error is what the test should see
    extra = []
    if "seeds" not in document.get("experiment", {}) and not any(
        w.startswith("experiment.replicates=") for w in words
    ):
        extra += ["--set", "experiment.replicates=1"]
    if document.get("family", {}).get("name") == "assembly":
        extra += ["--set", "family.steps=40"]
    return extra


def readme_blocks() -> list[Block]:
    text = (ROOT / "README.md").read_text()
    examples = []
    for body in re.findall(r"```sh\n(.*?)```", text, re.S):
        for line in body.splitlines():
            command = re.split(r"\s{2,}#", line)[0].strip()
            if command.startswith("make "):
                continue  # make demo and make test are what CI and a fresh clone run
            examples += [Example(part.strip()) for part in command.split("; ") if part.strip()]
    return [Block("README.md", examples)]


_DIRECTIVE = re.compile(r"<!-- docs-test: (?P<what>\w+)\s*(?P<rest>.*?)\s*-->")


def guide_blocks() -> list[Block]:
    text = (ROOT / "docs" / "user-guide.md").read_text()
    blocks = []
    for match in re.finditer(r"```console\n(.*?)```", text, re.S):
        line_no = text[: match.start()].count("\n") + 1
        before = text[: match.start()].rstrip().splitlines()[-1]
        block = Block(f"docs/user-guide.md:{line_no}", [])
        directive = _DIRECTIVE.search(before)
        if directive:
            what, rest = directive["what"], directive["rest"]
            if what == "skip":
                block.skip = rest
            elif what == "continue":
                block.cont = True
            elif what == "setup":
                block.setup = [c.strip() for c in rest.split(" && ") if c.strip()]
        lines = match.group(1).splitlines()
        for i, line in enumerate(lines):
            if not line.startswith("$ "):
                continue
            command = re.split(r"\s{2,}#", line[2:])[0].strip()
            shown = lines[i + 1] if i + 1 < len(lines) else ""
            error = shown[len("error: ") :] if shown.startswith("error: ") else None
            if shown.endswith("[y/N]: y"):
                command += " --yes"  # answered at the prompt in the docs
            block.examples.append(Example(command, error))
        if block.examples or block.skip:  # (a block of output alone shows no command)
            blocks.append(block)
    return blocks


def _environment(folder: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "EVOPLAT_DB"}
    env["PATH"] = f"{BIN}{os.pathsep}{env['PATH']}"
    env["HOME"] = str(folder / ".home")  # a first Ray, a first token: as a new user's
    return env


def _folder(tmp: Path) -> Path:
    folder = tmp / "work"
    folder.mkdir(parents=True)
    (folder / "jobs").symlink_to(ROOT / "jobs")
    (folder / ".home").mkdir()
    return folder


def _dashboard(words: list[str], folder: Path, env: dict[str, str]) -> str:
    """Start the dashboard, fetch its page, stop it; returns what went wrong, or ''."""
    proc = subprocess.Popen(
        [*words, "--port", "0"] if "--port" not in words else words,
        cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        found = re.search(r"http://[\w.:\[\]]+/\S*", line)
        if not found:
            return f"no address in {line!r} (exit {proc.poll()})"
        with urllib.request.urlopen(found.group(0), timeout=60) as page:
            return "" if page.status == 200 else f"status {page.status}"
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


def _run(example: Example, folder: Path, env: dict[str, str]) -> tuple[Path, str]:
    """Run one example in ``folder``; returns the folder the next one runs in and what went
    wrong ('' if nothing)."""
    command = example.command
    if command.startswith("cd "):
        target = command[3:].strip()
        outside = ROOT.parent / target
        return (outside if outside.is_dir() else folder / target), ""
    if command.startswith("evoplat dashboard"):
        return folder, _dashboard(shlex.split(command), folder, env)
    if command.startswith("kill "):
        return folder, ""  # shown with a job in the background; it is run in the foreground
    proc = subprocess.run(
        ["bash", "-c", _shortened(command)], cwd=folder, env=env, capture_output=True,
        text=True, timeout=900, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    said = f"exit {proc.returncode}\nstdout: {proc.stdout[-2000:]}\nstderr: {proc.stderr[-2000:]}"
    if example.error is None:
        return folder, "" if proc.returncode == 0 else said
    first = proc.stderr.strip().splitlines()[0] if proc.stderr.strip() else ""
    shown = re.split(r"[0-9'\"(]", example.error)[0].strip()
    if proc.returncode == 0 or not first.startswith("error: " + shown):
        return folder, f"the docs show 'error: {example.error}'\n{said}"
    return folder, ""


def _blocks() -> list[Block]:
    return readme_blocks() + guide_blocks()


def test_the_docs_show_commands() -> None:
    """The parser finds the examples (a changed fence or prompt would hide them all)."""
    assert len(readme_blocks()[0].examples) >= 12
    assert sum(len(b.examples) for b in guide_blocks()) >= 40


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(_blocks())), ids=[b.where for b in _blocks()])
def test_every_command_in_the_docs_runs(
    index: int, tmp_path_factory: pytest.TempPathFactory
) -> None:
    blocks = _blocks()
    block = blocks[index]
    if block.skip is not None:
        pytest.skip(block.skip)
    start = index
    while blocks[start].cont and start > 0:
        start -= 1
    folder = _folder(tmp_path_factory.mktemp("docs"))
    env = _environment(folder)
    for earlier in blocks[start:index]:  # the blocks this one continues, run again
        for example in [Example(c) for c in earlier.setup] + earlier.examples:
            folder, _ = _run(example, folder, env)
    for command in block.setup:
        folder, problem = _run(Example(command), folder, env)
        assert not problem, f"{block.where}: setup {command!r} failed: {problem}"
    for example in block.examples:
        folder, problem = _run(example, folder, env)
        assert not problem, f"{block.where}: {example.command!r}: {problem}"
    shutil.rmtree(folder / ".home", ignore_errors=True)
