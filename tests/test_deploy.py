"""The deployment files (deploy/) run docker-compose.yml's commands, so they cannot drift apart.

docker-compose.yml is the one place the cluster's commands are written (tests/cluster_commands.py
reads them), and the namespace cluster test (tests/cluster/) starts its hosts with them. Here
each file a user would run is read the way its runner reads it - the sbatch script's lines
(backslash continuations joined, ``srun`` prefixes removed), the ``ray start`` that KubeRay
writes from a RayCluster's ``rayStartParams``, a Job's container command - and compared with the
compose commands, option by option, up to the host names and the differences listed below,
which docs/deployment.md explains. Each altered copy in ``MUTATIONS`` must be caught.

Every Ray process must also hold the cluster's token (Ray's token authentication, on by
default): compose gives ``RAY_AUTH_TOKEN`` from the environment to every service, the sbatch
script exports it before its first Ray command, and on Kubernetes it comes from one Secret
(the RayCluster's ``authOptions``, the driver Job's env). No token is written in the
repository. Each altered copy in ``TOKEN_MUTATIONS`` must be caught.
"""

from __future__ import annotations

import os
import re
import secrets
import shlex
import shutil
import subprocess
import sys
import textwrap
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import pytest
import yaml  # type: ignore[import-untyped]

import cluster_commands
from conftest import ROOT

DEPLOY = ROOT / "deploy"
SBATCH = DEPLOY / "slurm" / "evoplat.sbatch"
KUBE = DEPLOY / "kubernetes"
DOCS = ROOT / "docs" / "deployment.md"
BIN = Path(sys.executable).parent

Command = Callable[[str, Mapping[str, str]], list[str]]
"""Gives a compose service's argv with its host names replaced (cluster_commands'
``service_command``, or an altered one in the tests that edit compose in memory)."""

# Options of `ray start` that take no value; every other option takes one.
FLAGS_WITHOUT_VALUE = frozenset({"--head", "--block"})

# The host names that stand for compose's, per deployment.
SLURM_HOSTS = {"ray-head": "$head_ip"}
KUBE_HEAD_SERVICE = "evoplat-head-svc"  # KubeRay names it <RayCluster name>-head-svc
KUBE_HOSTS = {"ray-head": KUBE_HEAD_SERVICE}


@dataclass(frozen=True)
class Step:
    """One command a deployment file must run: compose service ``service``'s step ``step``
    (``sh -c "A && exec B"`` has two), with options ``changed`` set to other values (added if
    compose has none). ``srun`` says whether the sbatch script runs it through srun."""

    service: str
    step: int = 0
    changed: Mapping[str, str | None] = field(default_factory=dict)
    srun: bool = False


# The allowed, documented differences (docs/deployment.md and the sbatch script's header).
SLURM_STEPS = [
    Step(
        "ray-head",
        changed={"--node-ip-address": "$head_ip", "--num-cpus": "$head_cpus"},
        srun=True,
    ),
    Step("ray-worker", changed={"--num-cpus": "$SLURM_CPUS_PER_TASK"}, srun=True),
    Step("migrate"),
    Step("driver", 0, changed={"--node-ip-address": "$head_ip"}),
    Step("driver", 1),
]
# What KubeRay adds to rayStartParams (its docs/guidance/rayStartParams.md); "<...>" values
# stand for what KubeRay computes.
KUBERAY_HEAD_ADDS = {"--port": "6379", "--block": None, "--metrics-export-port": "8080"}
KUBERAY_WORKER_ADDS = {
    "--address": f"{KUBE_HEAD_SERVICE}:6379",  # the Service's full name, in fact
    "--block": None,
    "--metrics-export-port": "8080",
}
FROM_LIMITS = {"--num-cpus": "<cpu limit>", "--memory": "<memory limit>"}
KUBE_HEAD = Step(
    "ray-head", changed={"--memory": "<memory limit>", "--metrics-export-port": "8080"}
)
KUBE_WORKER = Step(
    "ray-worker",
    changed={
        "--num-cpus": "<cpu limit>",
        "--memory": "<memory limit>",
        "--metrics-export-port": "8080",
    },
)


def options(words: list[str]) -> tuple[tuple[str, ...], dict[str, str | None]]:
    """``(program words, {option: value})`` of a command: ``ray start --port=1 --block`` gives
    ``(("ray", "start"), {"--port": "1", "--block": None})``. The order of options does not
    matter to ray or evoplat; a repeated option or a stray word is an error."""
    program = []
    rest = list(words)
    while rest and not rest[0].startswith("-"):
        program.append(rest.pop(0))
    found: dict[str, str | None] = {}
    while rest:
        word = rest.pop(0)
        if not word.startswith("-"):
            raise ValueError(f"{shlex.join(words)}: a word where an option belongs: {word!r}")
        name, value = word.split("=", 1) if "=" in word else (word, None)
        if value is None and name not in FLAGS_WITHOUT_VALUE:
            if not rest:
                raise ValueError(f"{shlex.join(words)}: {name} has no value")
            value = rest.pop(0)
        if name in found:
            raise ValueError(f"{shlex.join(words)}: {name} given twice")
        found[name] = value
    return tuple(program), found


def expected(step: Step, hosts: Mapping[str, str], command: Command) -> list[str]:
    """The words ``step`` stands for: compose's, with the host names and changes applied."""
    argv = command(step.service, hosts)
    program, found = options(cluster_commands.shell_steps(argv)[step.step])
    found.update(step.changed)
    return [
        *program,
        *(name if value is None else f"{name}={value}" for name, value in found.items()),
    ]


def differences(what: str, got: list[str], want: list[str]) -> list[str]:
    """How ``got`` differs from ``want``, option by option (empty if they agree)."""
    try:
        got_program, got_options = options(got)
    except ValueError as error:
        return [f"{what}: {error}"]
    want_program, want_options = options(want)
    problems = []
    if got_program != want_program:
        problems.append(f"{what}: runs {' '.join(got_program)!r}, not {' '.join(want_program)!r}")
    for name in sorted(set(got_options) | set(want_options)):
        if name not in want_options:
            problems.append(f"{what}: has {name}, which the compose command has not")
        elif name not in got_options:
            problems.append(f"{what}: lacks {name}")
        elif got_options[name] != want_options[name]:
            problems.append(
                f"{what}: {name}={got_options[name]}, expected {name}={want_options[name]}"
            )
    return problems


# --- Slurm -------------------------------------------------------------------------------------


def _without_srun(words: list[str]) -> tuple[list[str], bool]:
    """``words`` without a leading ``srun OPTIONS`` (and ``exec``), and whether srun was there."""
    if words[:1] == ["exec"]:
        words = words[1:]
    if words[:1] != ["srun"]:
        return words, False
    rest = words[1:]
    while rest and rest[0].startswith("-"):
        takes_value = len(rest[0]) == 2  # -w NODE, -N 1; long options are written --x=y
        rest = rest[2:] if takes_value else rest[1:]
    return rest, True


def sbatch_commands(text: str) -> tuple[list[tuple[list[str], bool]], int]:
    """The ``ray start`` and ``evoplat`` commands of an sbatch script, in order, each with
    whether it runs through srun; and how many such commands the script has in all, wherever
    they are (each must start its own line, so that none is hidden from this reading)."""
    joined = text.replace("\\\n", " ")
    found = []
    mentions = 0
    for line in joined.splitlines():
        if line.lstrip().startswith("#"):
            continue
        words = shlex.split(line, comments=True)
        code = shlex.join(words)
        mentions += len(re.findall(r"\bray start\b", code))
        mentions += len(re.findall(r"(?<![\w/.$-])evoplat [a-z]", code))
        if words[-1:] == ["&"]:
            words = words[:-1]
        if not words:
            continue
        words, srun = _without_srun(words)
        if words[:2] == ["ray", "start"] or words[:1] == ["evoplat"]:
            found.append((words, srun))
    return found, mentions


def slurm_problems(text: str, command: Command = cluster_commands.service_command) -> list[str]:
    """How the sbatch script's commands differ from compose's (empty if they agree)."""
    got, mentions = sbatch_commands(text)
    if mentions != len(got):
        return [f"sbatch: {mentions - len(got)} ray start/evoplat command(s) do not start a line"]
    if len(got) != len(SLURM_STEPS):
        return [
            f"sbatch: runs {len(got)} ray start/evoplat commands, not {len(SLURM_STEPS)}: "
            + "; ".join(shlex.join(words) for words, _ in got)
        ]
    problems = []
    for (words, srun), step in zip(got, SLURM_STEPS, strict=True):
        what = f"sbatch, compose {step.service} step {step.step}"
        problems += differences(what, words, expected(step, SLURM_HOSTS, command))
        if srun != step.srun:
            problems.append(f"{what}: {'runs' if srun else 'does not run'} through srun")
    return problems


# --- Kubernetes --------------------------------------------------------------------------------


def kube_docs(name: str, text: str | None = None) -> list[dict[str, Any]]:
    """The documents of deploy/kubernetes/NAME (or of ``text``)."""
    loaded = yaml.safe_load_all(text if text is not None else (KUBE / name).read_text())
    return [doc for doc in loaded if doc]


def _ray_start(group: dict[str, Any], head: bool) -> list[str]:
    """The ``ray start`` KubeRay runs for a head or worker group."""
    container = group["template"]["spec"]["containers"][0]
    params = {f"--{key}": str(value) for key, value in (group.get("rayStartParams") or {}).items()}
    adds = dict(KUBERAY_HEAD_ADDS if head else KUBERAY_WORKER_ADDS)
    limits = container.get("resources", {}).get("limits", {})
    if "cpu" in limits:
        adds["--num-cpus"] = FROM_LIMITS["--num-cpus"]
    if "memory" in limits:
        adds["--memory"] = FROM_LIMITS["--memory"]
    words = ["ray", "start", *(["--head"] if head else [])]
    for name, value in {**adds, **params}.items():
        bare = value is None or (value == "true" and name in FLAGS_WITHOUT_VALUE)
        words.append(name if bare else f"{name}={value}")
    return words


def raycluster_problems(
    docs: list[dict[str, Any]], command: Command = cluster_commands.service_command
) -> list[str]:
    """How the RayCluster's head and workers differ from compose's (empty if they agree)."""
    (cluster,) = docs
    problems = []
    if (cluster["apiVersion"], cluster["kind"]) != ("ray.io/v1", "RayCluster"):
        problems.append("raycluster.yaml: not a ray.io/v1 RayCluster")
    if f"{cluster['metadata']['name']}-head-svc" != KUBE_HEAD_SERVICE:
        problems.append(f"raycluster.yaml: its head Service is not {KUBE_HEAD_SERVICE}")
    spec = cluster["spec"]
    groups = [("head", spec["headGroupSpec"], KUBE_HEAD)]
    groups += [(g["groupName"], g, KUBE_WORKER) for g in spec["workerGroupSpecs"]]
    for name, group, step in groups:
        what = f"raycluster.yaml {name} group"
        for container in group["template"]["spec"]["containers"]:
            if "command" in container or "args" in container:
                problems.append(f"{what}: a container sets its own command; KubeRay's must run")
        got = _ray_start(group, head=step is KUBE_HEAD)
        problems += differences(what, got, expected(step, KUBE_HOSTS, command))
    return problems


def job_problems(
    name: str,
    docs: list[dict[str, Any]],
    service: str,
    command: Command = cluster_commands.service_command,
) -> list[str]:
    """How a Job's container command differs from compose service ``service``'s."""
    (job,) = docs
    (container,) = job["spec"]["template"]["spec"]["containers"]
    argv = [*container.get("command", []), *container.get("args", [])]
    got = cluster_commands.shell_steps(argv)
    want = cluster_commands.shell_steps(command(service, KUBE_HOSTS))
    problems = []
    if len(got) != len(want):
        problems.append(f"{name}: runs {len(got)} commands, compose {service} {len(want)}")
    for index, (got_words, want_words) in enumerate(zip(got, want, strict=False)):
        problems += differences(f"{name} step {index}", got_words, want_words)
    return problems


# --- Ray's token -------------------------------------------------------------------------------

TOKEN_ENV = "RAY_AUTH_TOKEN"
RAY_SECRET = "evoplat-ray-auth"  # the Secret that holds the RayCluster's token
KUBERAY_TOKEN_KEY = "auth_token"  # the key KubeRay's authOptions.secretName wants
TOKEN_PLACEHOLDER = "CHANGE-ME-RAY-TOKEN"


def _code_lines(text: str) -> list[str]:
    """The sbatch script's lines without comments, continuations joined."""
    lines = []
    for line in text.replace("\\\n", " ").splitlines():
        if not line.lstrip().startswith("#"):
            lines.append(shlex.join(shlex.split(line, comments=True)) if line.strip() else "")
    return lines


def sbatch_token_problems(text: str) -> list[str]:
    """How the sbatch script fails to give every Ray process (the srun steps, ``ray status``,
    the driver's ``ray start`` and the driver) one token from the environment."""
    lines = _code_lines(text)
    ray = [i for i, line in enumerate(lines) if re.search(r"\b(ray|srun)\b", line)]
    exports = [i for i, line in enumerate(lines) if re.match(rf"export {TOKEN_ENV}\b", line)]
    problems = []
    if not exports:
        problems.append(f"sbatch: does not export {TOKEN_ENV}")
    elif ray and exports[0] > ray[0]:
        problems.append(f"sbatch: exports {TOKEN_ENV} only after a Ray command: {lines[ray[0]]!r}")
    for line in lines:
        for value in re.findall(rf"\b{TOKEN_ENV}=(\S*)", line):
            if not value.startswith("$"):  # from the environment, or made by a command
                problems.append(f"sbatch: {TOKEN_ENV} set to a literal: {line!r}")
        if re.search(rf"\bunset {TOKEN_ENV}\b|\benv -i\b|\bsrun\b.*--export", line):
            problems.append(f"sbatch: a command runs without the token: {line!r}")
        if re.match(r"(echo|printf)\b", line) and TOKEN_ENV in line:
            problems.append(f"sbatch: prints the token: {line!r}")
        if re.match(r"set -[a-z]*x", line):
            problems.append(f"sbatch: set -x would print the token: {line!r}")
    return problems


def _secret(docs: list[dict[str, Any]], name: str) -> dict[str, Any] | None:
    return next((doc for doc in docs if doc["metadata"]["name"] == name), None)


def _token_ref(container: dict[str, Any], what: str) -> list[str]:
    """How a container's RAY_AUTH_TOKEN differs from a reference to the token's Secret."""
    item = _env(container).get(TOKEN_ENV)
    if item is None:
        return [f"{what}: no {TOKEN_ENV} in its env"]
    if "value" in item:
        return [f"{what}: {TOKEN_ENV} is written in the file, not read from a Secret"]
    ref = item.get("valueFrom", {}).get("secretKeyRef", {})
    if (ref.get("name"), ref.get("key")) != (RAY_SECRET, KUBERAY_TOKEN_KEY):
        return [f"{what}: {TOKEN_ENV} is not the Secret {RAY_SECRET}'s {KUBERAY_TOKEN_KEY}"]
    return []


def kube_token_problems(
    secrets: list[dict[str, Any]], cluster: list[dict[str, Any]], driver: list[dict[str, Any]]
) -> list[str]:
    """How the manifests fail to give every Ray process one token from one Secret: the
    RayCluster through KubeRay's authOptions (KubeRay sets RAY_AUTH_TOKEN on the head and the
    workers from ``secretName``), the driver Job through its env."""
    problems = []
    secret = _secret(secrets, RAY_SECRET)
    if secret is None:
        problems.append(f"secret.yaml: no Secret {RAY_SECRET}")
    elif KUBERAY_TOKEN_KEY not in secret.get("stringData", {}):
        problems.append(f"secret.yaml: {RAY_SECRET} has no {KUBERAY_TOKEN_KEY}")
    (raycluster,) = cluster
    auth = raycluster["spec"].get("authOptions") or {}
    if auth.get("mode", "token" if auth else None) != "token":
        problems.append("raycluster.yaml: no authOptions with mode token")
    if auth.get("secretName") != RAY_SECRET:
        problems.append(f"raycluster.yaml: authOptions.secretName is not {RAY_SECRET}")
    spec = raycluster["spec"]
    for group in [spec["headGroupSpec"], *spec["workerGroupSpecs"]]:
        for container in group["template"]["spec"]["containers"]:
            if TOKEN_ENV in _env(container):  # KubeRay sets it; one written here must agree
                problems += _token_ref(container, f"raycluster.yaml {container['name']}")
    (job,) = driver
    (container,) = job["spec"]["template"]["spec"]["containers"]
    problems += _token_ref(container, "driver-job.yaml")
    return problems


def token_literals(text: str) -> list[str]:
    """Token values written in a file: what RAY_AUTH_TOKEN or auth_token is set to, other than
    the environment, a command that makes one or the placeholder; and any long hex string."""
    found = re.findall(r"\b[0-9a-fA-F]{32,}\b", text)
    for value in re.findall(
        rf"(?<![${{])\b(?:{TOKEN_ENV}|{KUBERAY_TOKEN_KEY})\s*[:=]\s*(\S+)", text
    ):
        if not value.strip("'\"`").startswith(("$", "...", TOKEN_PLACEHOLDER)):
            found.append(value)
    return found


def _token_files() -> dict[str, str]:
    """The deployment files, compose and the deployment docs, by name."""
    paths = [path for path in sorted(DEPLOY.rglob("*")) if path.is_file()]
    paths += [cluster_commands.COMPOSE, DOCS, ROOT / "docs" / "user-guide.md"]
    return {str(path.relative_to(ROOT)): path.read_text() for path in paths}


# --- The checks on the real files --------------------------------------------------------------


def test_the_sbatch_script_runs_the_compose_commands() -> None:
    assert slurm_problems(SBATCH.read_text()) == []


def test_the_raycluster_runs_the_compose_head_and_workers() -> None:
    assert raycluster_problems(kube_docs("raycluster.yaml")) == []


def test_the_jobs_run_the_compose_migrate_and_driver() -> None:
    assert job_problems("migrate-job.yaml", kube_docs("migrate-job.yaml"), "migrate") == []
    assert job_problems("driver-job.yaml", kube_docs("driver-job.yaml"), "driver") == []


def test_the_allowed_differences_are_documented() -> None:
    """Each option on which a deployment differs from compose is named in docs/deployment.md,
    and the sbatch script's header names its own."""
    docs = DOCS.read_text()
    header = SBATCH.read_text().split("set -euo pipefail", 1)[0]
    for step in [*SLURM_STEPS, KUBE_HEAD, KUBE_WORKER]:
        for name in step.changed:
            assert name in docs, f"docs/deployment.md does not explain {name}"
    for step in SLURM_STEPS:
        for name in step.changed:
            assert name in header, f"the sbatch script's header does not explain {name}"


def under_ci() -> bool:
    """True under a CI service (they set ``CI=true``), where every check must run."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def test_the_sbatch_script_is_valid_bash() -> None:
    proc = subprocess.run(["bash", "-n", str(SBATCH)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    if shutil.which("shellcheck") is None:
        missing = "shellcheck is not installed (apt-get install shellcheck; make test does)"
        # A skipped check would pass CI without having run: only a developer may go without.
        if under_ci():
            pytest.fail(f"{missing}, and CI must run it")
        pytest.skip(missing)
    proc = subprocess.run(["shellcheck", str(SBATCH)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_every_kubernetes_file_parses_and_names_the_compose_images() -> None:
    compose = cluster_commands.compose()
    evoplat_image = compose["x-evoplat"]["image"]
    postgres_image = compose["services"]["postgres"]["image"]
    files = sorted(KUBE.glob("*.yaml"))
    assert {f.name for f in files} == {
        "secret.yaml",
        "postgres.yaml",
        "migrate-job.yaml",
        "raycluster.yaml",
        "driver-job.yaml",
    }
    for path in files:
        text = path.read_text()
        for image in re.findall(r"image:\s*(\S+)", text):
            assert image in (evoplat_image, postgres_image), f"{path.name}: image {image}"
        assert kube_docs(path.name)


def test_the_raycluster_asks_for_the_ray_of_the_lock() -> None:
    lock = (ROOT / "requirements-run.lock").read_text()
    (pinned,) = re.findall(r"^ray==(\S+)$", lock, flags=re.M)
    (cluster,) = kube_docs("raycluster.yaml")
    assert cluster["spec"]["rayVersion"] == pinned


def _env(container: dict[str, Any]) -> dict[str, Any]:
    return {item["name"]: item for item in container.get("env", [])}


def test_the_database_url_comes_from_the_secret_and_only_where_it_is_needed() -> None:
    """The migrate and driver Jobs and the Ray head (for `kubectl exec evoplat submit`) read
    EVOPLAT_DB from the evoplat-db Secret; Ray workers never see the database."""
    secret = _secret(kube_docs("secret.yaml"), "evoplat-db")
    assert secret is not None
    keys = set(secret["stringData"])
    readers = [
        kube_docs("migrate-job.yaml")[0]["spec"]["template"],
        kube_docs("driver-job.yaml")[0]["spec"]["template"],
        kube_docs("raycluster.yaml")[0]["spec"]["headGroupSpec"]["template"],
    ]
    for template in readers:
        ref = _env(template["spec"]["containers"][0])["EVOPLAT_DB"]["valueFrom"]["secretKeyRef"]
        assert ref["name"] == secret["metadata"]["name"] and ref["key"] in keys
    for group in kube_docs("raycluster.yaml")[0]["spec"]["workerGroupSpecs"]:
        assert "EVOPLAT_DB" not in _env(group["template"]["spec"]["containers"][0])
    statefulset = kube_docs("postgres.yaml")[1]
    ref = _env(statefulset["spec"]["template"]["spec"]["containers"][0])["POSTGRES_PASSWORD"]
    assert ref["valueFrom"]["secretKeyRef"]["key"] in keys


def test_no_password_is_written_in_the_deployment_files() -> None:
    """Every password in deploy/ is a placeholder; the sbatch script names none at all."""
    placeholders = {"CHANGE-ME-PASSWORD", "PASSWORD", "..."}
    for path in sorted(DEPLOY.rglob("*")):
        if path.is_file():
            text = path.read_text()
            for password in re.findall(r"postgresql(?:\+psycopg)?://[^:/@\s]+:([^@\s]+)@", text):
                assert password in placeholders, f"{path}: a password in a database URL"
            assert "POSTGRES_PASSWORD: " not in text, path
    secret = _secret(kube_docs("secret.yaml"), "evoplat-db")
    assert secret is not None
    assert secret["stringData"]["postgres-password"] == "CHANGE-ME-PASSWORD"


def test_the_sbatch_script_refuses_to_start_without_a_database_url(tmp_path: Path) -> None:
    env = {
        "PATH": os.environ["PATH"],
        "HOME": str(tmp_path),
        "EVOPLAT_VENV": str(BIN.parent),
    }
    proc = subprocess.run(
        ["bash", str(SBATCH)], env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: set EVOPLAT_DB, or write the database URL to {tmp_path}/.evoplat-db"
    ]


def test_every_ray_process_gets_the_token_from_the_environment_or_a_secret() -> None:
    """The sbatch script exports RAY_AUTH_TOKEN before its first Ray command; the RayCluster's
    head and workers (KubeRay's authOptions) and the driver Job read it from one Secret."""
    assert sbatch_token_problems(SBATCH.read_text()) == []
    problems = kube_token_problems(
        kube_docs("secret.yaml"), kube_docs("raycluster.yaml"), kube_docs("driver-job.yaml")
    )
    assert problems == []
    (secret,) = [d for d in kube_docs("secret.yaml") if d["metadata"]["name"] == RAY_SECRET]
    assert secret["stringData"][KUBERAY_TOKEN_KEY] == TOKEN_PLACEHOLDER


def test_compose_gives_every_service_the_token_from_the_environment() -> None:
    """Every evoplat service (they all run Ray or evoplat) has RAY_AUTH_TOKEN, compose's
    ``${RAY_AUTH_TOKEN:?...}``: taken from the environment, or compose refuses to start."""
    services = cluster_commands.compose()["services"]
    for name in ("migrate", "ray-head", "ray-worker", "driver"):
        value = services[name]["environment"][TOKEN_ENV]
        assert value.startswith("${RAY_AUTH_TOKEN:?"), (name, value)


def test_no_token_is_written_in_the_repository() -> None:
    for name, text in _token_files().items():
        assert token_literals(text) == [], f"{name}: a token is written in it"


# --- Every evoplat and ray option used exists --------------------------------------------------


@cache
def _help(*program: str) -> str:
    exe = str(BIN / program[0])
    proc = subprocess.run(
        [exe, *program[1:], "--help"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, f"{' '.join(program)} --help: {proc.stderr}"
    return proc.stdout


def _every_command() -> list[list[str]]:
    """Every command written in deploy/ (for the RayCluster: its rayStartParams; what KubeRay
    adds is KubeRay's own, some of it hidden options of ray start)."""
    words = [w for w, _ in sbatch_commands(SBATCH.read_text())[0]]
    cluster = kube_docs("raycluster.yaml")[0]["spec"]
    for group in [cluster["headGroupSpec"], *cluster["workerGroupSpecs"]]:
        params = group.get("rayStartParams") or {}
        words.append(["ray", "start", *(f"--{key}={value}" for key, value in params.items())])
    for name in ("migrate-job.yaml", "driver-job.yaml"):
        container = kube_docs(name)[0]["spec"]["template"]["spec"]["containers"][0]
        words += cluster_commands.shell_steps(container["command"])
    return words


def test_every_evoplat_and_ray_option_used_exists() -> None:
    commands = _every_command()
    assert {tuple(options(w)[0]) for w in commands} == {
        ("ray", "start"),
        ("evoplat", "db", "upgrade"),
        ("evoplat", "work"),
    }
    for words in commands:
        program, found = options(words)
        text = _help(*program)
        for name in found:
            assert re.search(rf"(?<![\w-]){re.escape(name)}(?![\w-])", text), (
                f"{' '.join(program)} has no option {name}"
            )


# --- Editing one file and not the other is caught ----------------------------------------------


def _altered_compose(service: str, old: str, new: str) -> Command:
    def command(name: str, hosts: Mapping[str, str]) -> list[str]:
        argv = cluster_commands.service_command(name, hosts)
        if name != service:
            return argv
        joined = "\x00".join(argv)
        assert old in joined, (service, old)
        return joined.replace(old, new).split("\x00")

    return command


def _sbatch(old: str, new: str) -> Callable[[Command], list[str]]:
    def check(command: Command) -> list[str]:
        text = SBATCH.read_text()
        assert old in text, old
        return slurm_problems(text.replace(old, new, 1), command)

    return check


def _kube(name: str, old: str, new: str) -> Callable[[Command], list[str]]:
    def check(command: Command) -> list[str]:
        text = (KUBE / name).read_text()
        assert old in text, old
        docs = kube_docs(name, text.replace(old, new, 1))
        if name == "raycluster.yaml":
            return raycluster_problems(docs, command)
        service = {"migrate-job.yaml": "migrate", "driver-job.yaml": "driver"}[name]
        return job_problems(name, docs, service, command)

    return check


def _all_files(command: Command) -> list[str]:
    problems = slurm_problems(SBATCH.read_text(), command)
    problems += raycluster_problems(kube_docs("raycluster.yaml"), command)
    problems += job_problems("migrate-job.yaml", kube_docs("migrate-job.yaml"), "migrate", command)
    problems += job_problems("driver-job.yaml", kube_docs("driver-job.yaml"), "driver", command)
    return problems


HEAD_LINE = '--port=6379 --num-cpus="$head_cpus"'
MUTATIONS: dict[str, tuple[Callable[[Command], list[str]], Command, str]] = {
    # name: (the check on an altered copy, the compose commands, a word the problem names)
    "sbatch head port": (
        _sbatch(HEAD_LINE, '--port=6380 --num-cpus="$head_cpus"'),
        cluster_commands.service_command,
        "--port",
    ),
    "sbatch worker without --block": (
        _sbatch(
            '--num-cpus="$SLURM_CPUS_PER_TASK" --block &', '--num-cpus="$SLURM_CPUS_PER_TASK" &'
        ),
        cluster_commands.service_command,
        "--block",
    ),
    "sbatch driver attaches by address": (
        _sbatch("--ray-address auto", '--ray-address "$head_ip:6379"'),
        cluster_commands.service_command,
        "--ray-address",
    ),
    "sbatch driver joins with CPUs": (
        _sbatch("--num-cpus=0 --node", "--node"),
        cluster_commands.service_command,
        "--num-cpus",
    ),
    "sbatch head outside srun": (
        _sbatch(
            'srun --nodes=1 --ntasks=1 -w "$head_node" \\\n    ray start --head', "ray start --head"
        ),
        cluster_commands.service_command,
        "srun",
    ),
    "sbatch without db upgrade": (
        _sbatch("evoplat db upgrade\n", "\n"),
        cluster_commands.service_command,
        "commands",
    ),
    "sbatch command hidden mid-line": (
        _sbatch("evoplat db upgrade\n", "true && evoplat db upgrade\n"),
        cluster_commands.service_command,
        "do not start a line",
    ),
    "raycluster head with CPUs": (
        _kube("raycluster.yaml", 'num-cpus: "0"', 'num-cpus: "1"'),
        cluster_commands.service_command,
        "--num-cpus",
    ),
    "raycluster head without dashboard-host": (
        _kube("raycluster.yaml", 'dashboard-host: "0.0.0.0"', 'dashboard-port: "8265"'),
        cluster_commands.service_command,
        "--dashboard-host",
    ),
    "raycluster workers with fixed CPUs": (
        _kube("raycluster.yaml", "rayStartParams: {}", 'rayStartParams: {num-cpus: "4"}'),
        cluster_commands.service_command,
        "--num-cpus",
    ),
    "raycluster head with its own command": (
        _kube(
            "raycluster.yaml",
            "image: evoplat:latest # build",
            'command: ["ray", "start", "--head"]\n            image: evoplat:latest # build',
        ),
        cluster_commands.service_command,
        "its own command",
    ),
    "driver job attaches by address": (
        _kube(
            "driver-job.yaml",
            "exec evoplat work --ray-address auto",
            "exec evoplat work --ray-address evoplat-head-svc:6379",
        ),
        cluster_commands.service_command,
        "--ray-address",
    ),
    "migrate job checks instead": (
        _kube("migrate-job.yaml", '"db", "upgrade"', '"db", "check"'),
        cluster_commands.service_command,
        "evoplat db check",
    ),
    "compose head gains an option": (
        _all_files,
        _altered_compose("ray-head", "--block", "--block\x00--num-gpus=0"),
        "--num-gpus",
    ),
    "compose driver holds fewer runs": (
        _all_files,
        _altered_compose("driver", "--ray-address auto", "--ray-address auto --max-held 8"),
        "--max-held",
    ),
    "compose worker moves its head": (
        _all_files,
        _altered_compose("ray-worker", ":6379", ":6380"),
        "--address",
    ),
}


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_an_edit_to_one_side_only_is_caught(name: str) -> None:
    check, command, named = MUTATIONS[name]
    problems = check(command)
    assert problems, f"{name}: not caught"
    assert any(named in problem for problem in problems), problems


def _token_check(name: str, *edits: tuple[str, str]) -> Callable[[], list[str]]:
    """The token check of deploy file ``name`` (sbatch, or a Kubernetes file) on a copy with
    each ``(old, new)`` of ``edits`` applied."""

    def check() -> list[str]:
        path = SBATCH if name == "sbatch" else KUBE / name
        text = path.read_text()
        for old, new in edits:
            assert old in text, old
            text = text.replace(old, new, 1)
        if name == "sbatch":
            return sbatch_token_problems(text) + token_literals(text)
        docs = {f: kube_docs(f) for f in ("secret.yaml", "raycluster.yaml", "driver-job.yaml")}
        docs[name] = kube_docs(name, text)
        problems = kube_token_problems(
            docs["secret.yaml"], docs["raycluster.yaml"], docs["driver-job.yaml"]
        )
        return problems + token_literals(text)

    return check


# Stands for a token someone pasted in; made here, so no token is written in this file.
_PASTED = "0a1b" * 16
SBATCH_HEAD = 'srun --nodes=1 --ntasks=1 -w "$head_node" \\\n    ray start --head'
SBATCH_MAKES_TOKEN = "RAY_AUTH_TOKEN=$(python -c 'import secrets; print(secrets.token_hex(32))')"
RAYCLUSTER_AUTH = "  authOptions:\n    mode: token\n    secretName: evoplat-ray-auth\n"
DRIVER_TOKEN_ENV = """            - name: RAY_AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: evoplat-ray-auth
                  key: auth_token
"""
TOKEN_MUTATIONS: dict[str, tuple[Callable[[], list[str]], str]] = {
    # name: (the check on an altered copy, a word the problem names)
    "sbatch does not export the token": (
        _token_check("sbatch", ("export RAY_AUTH_TOKEN\n", "\n")),
        "does not export",
    ),
    "sbatch exports the token after starting Ray": (
        _token_check(
            "sbatch",
            ("export RAY_AUTH_TOKEN\n", "\n"),
            ("exec evoplat work", "export RAY_AUTH_TOKEN\nexec evoplat work"),
        ),
        "only after a Ray command",
    ),
    "sbatch writes a token": (
        _token_check("sbatch", (SBATCH_MAKES_TOKEN, f"RAY_AUTH_TOKEN={_PASTED}")),
        "literal",
    ),
    "sbatch prints the token": (
        _token_check(
            "sbatch",
            ("export RAY_AUTH_TOKEN\n", 'export RAY_AUTH_TOKEN\necho "$RAY_AUTH_TOKEN"\n'),
        ),
        "prints the token",
    ),
    "sbatch runs the head without the environment": (
        _token_check("sbatch", (SBATCH_HEAD, SBATCH_HEAD.replace("srun", "srun --export=NONE"))),
        "without the token",
    ),
    "raycluster without authOptions": (
        _token_check("raycluster.yaml", (RAYCLUSTER_AUTH, "")),
        "authOptions",
    ),
    "raycluster with auth disabled": (
        _token_check("raycluster.yaml", ("mode: token", "mode: disabled")),
        "mode token",
    ),
    "raycluster reads another Secret": (
        _token_check("raycluster.yaml", ("secretName: evoplat-ray-auth", "secretName: other")),
        "secretName",
    ),
    "raycluster workers with a written token": (
        _token_check(
            "raycluster.yaml",
            (
                "              env:\n                - name: RAY_USAGE_STATS_ENABLED",
                f"              env:\n                - name: RAY_AUTH_TOKEN\n"
                f"                  value: {_PASTED}\n"
                "                - name: RAY_USAGE_STATS_ENABLED",
            ),
        ),
        "written in the file",
    ),
    "driver job without the token": (
        _token_check("driver-job.yaml", (DRIVER_TOKEN_ENV, "")),
        "no RAY_AUTH_TOKEN",
    ),
    "driver job with another key": (
        _token_check("driver-job.yaml", ("key: auth_token", "key: RAY_AUTH_TOKEN")),
        "auth_token",
    ),
    "secret without the token": (
        _token_check("secret.yaml", ("name: evoplat-ray-auth", "name: evoplat-ray")),
        "no Secret evoplat-ray-auth",
    ),
    "secret with a pasted token": (
        _token_check("secret.yaml", ("auth_token: CHANGE-ME-RAY-TOKEN", f"auth_token: {_PASTED}")),
        _PASTED,
    ),
}


@pytest.mark.parametrize("name", sorted(TOKEN_MUTATIONS))
def test_a_missing_or_written_token_is_caught(name: str) -> None:
    check, named = TOKEN_MUTATIONS[name]
    problems = check()
    assert problems, f"{name}: not caught"
    assert any(named in problem for problem in problems), problems


# --- The sbatch script, run --------------------------------------------------------------------

# Stand-ins for Slurm on one machine: srun runs its command here, every node is this one.
TURNS = """
    if [[ "$1" != start ]]; then exec REAL_RAY "$@"; fi
    block=0; args=()
    for arg in "$@"; do
      if [[ "$arg" == --block ]]; then block=1; else args+=("$arg"); fi
    done
    flock /tmp/ray/start.lock REAL_RAY "${args[@]}" || exit $?
    if (( block )); then exec sleep infinity; fi  # as --block does: the step lasts
"""
"""A ``ray`` for the one-machine sbatch test: ``ray start`` waits for its turn (and for
``--block``, stays), every other command is the real ``ray``'s."""

RAY_LOGS_TO_STDERR = (
    "tail -n 30 /tmp/ray/session_*/logs/raylet*.out /tmp/ray/session_*/logs/raylet*.err "
    "/tmp/ray/session_*/logs/gcs_server.out >&2"
)
"""Shows the end of the Ray logs of the namespace's private /tmp/ray, which goes with it: what
a Ray process that failed to start said."""

STANDINS = {
    "srun": """
        while [[ $# -gt 0 && "$1" == -* ]]; do
          case "$1" in -w|-N|-n|-c) shift 2;; *) shift;; esac
        done
        exec "$@"
    """,
    "scontrol": """[[ "$1 $2" == "show hostnames" ]] && tr ',' '\\n' <<<"$3" """,
    "hostname": 'echo "::1 127.0.0.1"',
}


# Stand-ins for ray and evoplat that write down which command ran with which token.
RECORDER = """
printf '%s %s %s\\n' "$(basename "$0")" "$1" "${RAY_AUTH_TOKEN:-<none>}" >>"$TOKENS_LOG"
"""


@pytest.mark.parametrize("given", [True, False], ids=["given", "made"])
def test_every_ray_process_of_the_sbatch_script_gets_one_token(tmp_path: Path, given: bool) -> None:
    """The script itself, with stand-ins for srun, scontrol, ray and evoplat: the head and
    worker steps, ``ray status``, the driver's node and the driver all run with the same
    RAY_AUTH_TOKEN, the submitter's if given, else one the script made; it is never printed."""
    venv = tmp_path / "venv" / "bin"
    venv.mkdir(parents=True)
    (venv / "activate").write_text(f'PATH="{venv}:$PATH"\n')
    (venv / "python").symlink_to(sys.executable)
    for name, body in {**STANDINS, "ray": RECORDER, "evoplat": RECORDER}.items():
        path = venv / name
        path.write_text("#!/bin/bash\n" + textwrap.dedent(body))
        path.chmod(0o755)
    log = tmp_path / "tokens"
    env = {
        "PATH": os.environ["PATH"],
        "HOME": str(tmp_path),
        "EVOPLAT_VENV": str(venv.parent),
        "EVOPLAT_DB": f"sqlite:///{tmp_path / 'runs.db'}",
        "SLURM_JOB_NODELIST": "node1,node2",
        "SLURMD_NODENAME": "node1",
        "SLURM_CPUS_PER_TASK": "2",
        "TOKENS_LOG": str(log),
    }
    token = secrets.token_hex(32)
    if given:
        env[TOKEN_ENV] = token
    proc = subprocess.run(
        ["bash", str(SBATCH)], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    runs = [line.split(" ") for line in log.read_text().splitlines()]
    # The head, the worker and the driver's node start; the order of the head's step (in the
    # background) and `ray status` is not fixed.
    assert sorted(" ".join(run[:2]) for run in runs) == [
        "evoplat db",
        "evoplat work",
        "ray start",
        "ray start",
        "ray start",
        "ray status",
    ]
    tokens = {run[2] for run in runs}
    assert len(tokens) == 1, "not one token for all"
    (used,) = tokens
    assert re.fullmatch(r"[0-9a-f]{64}", used), "not a 256-bit hex token"
    assert used == token if given else used != token
    assert used not in proc.stdout + proc.stderr


@pytest.mark.slow
@pytest.mark.ray
def test_the_sbatch_script_works_a_queue_on_one_machine(tmp_path: Path) -> None:
    """The script itself, with stand-ins for srun and scontrol, on a two-"node" allocation that
    is this machine: head and worker start, the schema is brought up, the driver joins with no
    CPUs, attaches with "auto" and works a small job to the end. It runs in a network namespace
    of its own (only its loopback) with a private /tmp/ray and its own process ids, so no
    other Ray is in reach, nor stopped.

    The script's ``ray start`` commands take turns (TURNS): on an allocation each runs on a host
    of its own, but here the worker's and the driver's node start at once on one address, and
    Ray picks a node's ports by asking for free ones and letting them go, so both could pick
    the same one (a raylet aborted in bind, 3 times in 10 with a CPU busy)."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare for a private network and /tmp/ray")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    # The script activates EVOPLAT_VENV: this one puts the turn-taking `ray` before the real
    # environment's commands.
    (venv / "bin" / "activate").write_text(
        f"PATH={shlex.quote(str(venv / 'bin'))}:{shlex.quote(str(BIN))}:$PATH\n"
    )
    standins = {**STANDINS, "ray": TURNS.replace("REAL_RAY", shlex.quote(str(BIN / "ray")))}
    for name, body in standins.items():
        path = (venv / "bin" if name == "ray" else bin_dir) / name
        path.write_text("#!/bin/bash\n" + textwrap.dedent(body))
        path.chmod(0o755)
    db = f"sqlite:///{tmp_path / 'runs.db'}"
    evoplat = str(BIN / "evoplat")
    env = {**os.environ, "EVOPLAT_DB": db, "RAY_USAGE_STATS_ENABLED": "0"}
    for args in (
        ["db", "upgrade"],
        [
            "submit",
            "jobs/quickstart.toml",
            "--set",
            "experiment.generations=3",
            "--set",
            "experiment.replicates=1",
        ],
    ):
        subprocess.run([evoplat, *args], cwd=ROOT, env=env, check=True, capture_output=True)
    # A PID namespace too: Ray's `auto` and `ray stop` look for Ray processes with ps, and
    # would find (and stop) other Rays on this machine. Whatever the script leaves running
    # ends with the namespace's first process.
    inside = (
        "set -e; mkdir -p /tmp/ray; mount -t tmpfs tmpfs /tmp/ray; ip link set lo up; "
        f"bash {shlex.quote(str(SBATCH))} || "
        f"{{ code=$?; {RAY_LOGS_TO_STDERR} || true; exit $code; }}"
    )
    env |= {
        "PATH": f"{bin_dir}:{os.environ['PATH']}",
        "EVOPLAT_VENV": str(venv),
        "SLURM_JOB_NODELIST": "node1,node2",
        "SLURMD_NODENAME": "node1",
        "SLURM_CPUS_PER_TASK": "2",
    }
    proc = subprocess.run(
        [
            "unshare",
            "--net",
            "--mount",
            "--propagation",
            "private",
            "--pid",
            "--kill-child",
            "--mount-proc",
            "bash",
            "-c",
            inside,
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-8000:]
    assert "Ray head on node1 (127.0.0.1:6379), 2 node(s)" in out
    status = subprocess.run(
        [evoplat, "status", "--db", db], env=env, capture_output=True, text=True, check=True
    ).stdout
    assert "2 finished" in status, status
