"""Every command the docs show runs, and says what the docs show it saying: README.md's and
the user guide's console examples.

Each command is run with the installed console script in a scratch folder (with ``jobs/``
linked in), so a renamed option, a job file that no longer exists, a command that now fails or
a message that now reads otherwise makes this test fail. A command whose shown output begins
with ``error:`` must fail, with that error. What is run differs from what is printed in these
ways only, to keep the suite short: ``evoplat run``/``submit`` of a job file get ``--set
experiment.generations=2`` (or keep a smaller number they give), one replicate, and for the
assembly family 40 simulation steps; ``run``/``work``/``resume`` get ``--inline`` unless they
name a Ray cluster; and a prompt the docs show answered with ``y`` is answered with ``--yes``.
A command shown in the background (``... &``) to be killed (``kill -9 %1``) is started in the
background, stopped in its third generation write (``EVOPLAT_CRASH_AT``) and killed there, so
that it is mid-run whatever the machine's speed; it must die of the signal.

The output the docs show after a command must appear in what it prints (stdout and stderr), in
order: a ``...`` line stands for lines left out, and the output may hold more lines (progress,
say) than the docs show. Spaces and table rules are compared loosely; after a shortened command
numbers are compared as ``#`` (and the word after them in the singular), and where the test
added ``--inline``, the executor's name is not compared. The few outputs that a shortened run
cannot give are listed in :data:`NOT_COMPARED`, with why.

README.md's ``sh`` blocks run in order in one folder. Each ``console`` block of the user guide
runs in a folder of its own, after the commands of an HTML comment before it that says what
state the example assumes (``<!-- docs-test: setup CMD && CMD -->``), or in the previous
block's folder (``<!-- docs-test: continue -->``), whose commands must then succeed again;
``<!-- docs-test: skip REASON -->`` leaves a block out, saying why (the reasons are listed by
``pytest -rs``).
"""

from __future__ import annotations

import itertools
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

import psutil
import pytest

from waiting import wait_until

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
LONG = 2  # generations of a shortened job


@dataclass
class Example:
    """One command of the docs, with what it should say if it is shown to fail, and the
    output the docs show after it (``...`` standing for lines left out)."""

    command: str
    error: str | None = None
    shown: list[str] = field(default_factory=list)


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
            output = list(itertools.takewhile(lambda x: not x.startswith("$ "), lines[i + 1 :]))
            shown = output[0] if output else ""
            error = shown[len("error: ") :] if shown.startswith("error: ") else None
            if shown.endswith("[y/N]: y"):
                command += " --yes"  # answered at the prompt in the docs
                output = output[1:]  # the prompt is not printed when --yes answers it
            block.examples.append(Example(command, error, output))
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


def _dashboard(words: list[str], folder: Path, env: dict[str, str], shown: list[str]) -> str:
    """Start the dashboard, compare what it prints with the docs, fetch its page, stop it;
    returns what went wrong, or ''."""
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
        # The docs show the default port (the test asks for a free one), and the line that
        # follows the address is not read: the dashboard goes on running.
        printed = re.sub(r"(http://127\.0\.0\.1:)\d+", r"\g<1>8765", line)
        unshown = _unshown(shown[:1], [printed], numbers=True)
        if unshown:
            return unshown
        with urllib.request.urlopen(found.group(0), timeout=60) as page:
            return "" if page.status == 200 else f"status {page.status}"
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


STOP_AT = 3
"""A command the docs run in the background (``&``) to ``kill`` it is stopped (SIGSTOP) in its
STOP_AT-th generation write, mid-run whatever the machine's speed, and killed there."""

NOT_COMPARED = {
    "evoplat resume --workers 2": "a local Ray's plan and counts, of runs the setup queued",
    "evoplat status --experiment quickstart": "a snapshot taken while a run was still running",
    "evoplat status --experiment quickstart --runs": "a snapshot taken while a run was running",
}
"""Commands (as the docs print them) whose shown output the shortened examples cannot give,
and why: their exit status is checked, not their output. (After a ``kill``, ``evoplat status``
is not compared either: which runs had finished depends on how far the driver got.)"""

_NUMBER = re.compile(r"-?\d+(?:,\d{3})*(?:\.\d+)?(?:e[-+]?\d+)?")


def _normalized(line: str, numbers: bool, inlined: bool) -> str:
    """``line`` compared loosely: runs of spaces and of table rules as one; unless
    ``numbers``, every number as ``#`` and the word after it in the singular (a shortened
    run's counts and timings differ); if ``inlined`` (the test added ``--inline``), the
    executor unnamed."""
    if not numbers:
        line = re.sub(r"# (\w+?)s\b", r"# \1", _NUMBER.sub("#", line))
    if inlined:
        line = re.sub(r"on (InlineExecutor|local Ray) with", "on EXECUTOR with", line)
    line = re.sub(r"([━─═])\1+", r"\1", line)
    return " ".join(line.split())


def _unshown(shown: list[str], said: list[str], numbers: bool, inlined: bool = False) -> str:
    """The first line the docs show that the output lacks ('' if none): the shown lines must
    come in the output in this order (a ``...`` line stands for lines left out; the output may
    also hold lines the docs leave out, such as progress on stderr)."""
    have = iter([_normalized(x, numbers, inlined) for x in said if x.strip()])
    for line in shown:
        want = _normalized(line, numbers, inlined)
        if want in ("", "...") or any(want == got for got in have):
            continue
        return f"the docs show {line!r}, which is not in the output (in this order)"
    return ""


_ASSIGNMENT = re.compile(r"^(?P<name>[A-Za-z_]\w*)=(?P<value>.*)$")


@dataclass
class Session:
    """Where the examples of a block run, and what they left: the folder, the environment,
    whether a shortened command ran (so that counts may differ from the docs'), the commands
    run in the background."""

    folder: Path
    env: dict[str, str]
    shortened: bool = False
    background: list[subprocess.Popen[str]] = field(default_factory=list)
    killed: bool = False

    def close(self) -> None:
        """Kill what is still running in the background."""
        for proc in self.background:
            if proc.poll() is None:
                proc.kill()
            proc.wait()


def _background(command: str, session: Session) -> str:
    """Start ``command`` (shown ending with ``&``) and wait until it is stopped mid-run."""
    env = {**session.env, "EVOPLAT_CRASH_AT": f"record:{STOP_AT}:stop"}
    # In the hidden home folder: the examples may list the folder they run in.
    log = Path(session.env["HOME"]) / f"background-{len(session.background)}.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            ["bash", "-c", f"exec {_shortened(command.removesuffix('&').strip())}"],
            cwd=session.folder, env=env, stdout=out, stderr=subprocess.STDOUT, text=True,
            stdin=subprocess.DEVNULL,
        )  # fmt: skip
    session.background.append(proc)

    def stopped() -> bool:
        try:
            return psutil.Process(proc.pid).status() == psutil.STATUS_STOPPED
        except psutil.NoSuchProcess:
            return False

    wait_until(stopped, f"{command!r} stopped mid-run", processes=[proc], log=log)
    return ""


def _kill(command: str, session: Session) -> str:
    """``kill -9 %1``: SIGKILL to the (stopped) background job; it must die of it."""
    words = command.split()
    if words[1:] != ["-9", "%1"] or not session.background:
        return f"no background job for {command!r} (the docs show one with '&' first)"
    proc = session.background[0]
    proc.kill()
    code = proc.wait(timeout=300)
    session.killed = True
    return "" if code == -signal.SIGKILL else f"{command!r}: the job ended with {code}"


def _run(example: Example, session: Session) -> str:
    """Run one example in the session; returns what went wrong ('' if nothing)."""
    command, folder, env = example.command, session.folder, session.env
    if command.startswith("cd "):
        target = command[3:].strip()
        outside = ROOT.parent / target
        session.folder = outside if outside.is_dir() else folder / target
        return ""
    if command.startswith("evoplat dashboard"):
        return _dashboard(shlex.split(command), folder, env, example.shown)
    if command.startswith("kill "):
        return _kill(command, session)
    if command.endswith("&"):
        session.shortened = True
        return _background(command, session)
    assignment = _ASSIGNMENT.match(command)
    if assignment and len(shlex.split(command)) == 1:  # a shell variable for what follows
        (session.env[assignment["name"]],) = shlex.split(assignment["value"])
        return ""
    run = _shortened(command)
    session.shortened |= run != command
    inlined = "--inline" in shlex.split(run) and "--inline" not in shlex.split(command)
    proc = subprocess.run(
        ["bash", "-c", run], cwd=folder, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, timeout=900, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    said = f"exit {proc.returncode}\noutput: {proc.stdout[-3000:]}"
    if example.error is None and proc.returncode != 0:
        return said
    if example.error is not None and proc.returncode == 0:
        return f"the docs show 'error: {example.error}'\n{said}"
    if command in NOT_COMPARED or (session.killed and command == "evoplat status"):
        return ""
    said_lines = proc.stdout.splitlines()
    unshown = _unshown(example.shown, said_lines, not session.shortened, inlined)
    return f"{unshown}\n{said}" if unshown else ""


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
    session = Session(folder := _folder(tmp_path_factory.mktemp("docs")), _environment(folder))
    try:
        for earlier in blocks[start:index]:  # the blocks this one continues, run again
            for example in [Example(c) for c in earlier.setup] + earlier.examples:
                problem = _run(example, session)
                assert not problem, f"{earlier.where} (run again): {example.command!r}: {problem}"
        for command in block.setup:
            problem = _run(Example(command), session)
            assert not problem, f"{block.where}: setup {command!r} failed: {problem}"
        for example in block.examples:
            problem = _run(example, session)
            assert not problem, f"{block.where}: {example.command!r}: {problem}"
    finally:
        session.close()
    shutil.rmtree(folder / ".home", ignore_errors=True)
