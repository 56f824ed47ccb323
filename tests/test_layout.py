"""The repository's standing rules: layout, import boundaries, packaging, compose file."""

from __future__ import annotations

import ast
import importlib
import pkgutil
import subprocess
import sys
import tomllib
import types
from pathlib import Path

import yaml

import cluster_commands
from conftest import ROOT


def test_platform_is_a_source_root_not_a_package() -> None:
    assert not (ROOT / "platform" / "__init__.py").exists()
    assert not (ROOT / "workers" / "__init__.py").exists()


def test_stdlib_platform_module_still_imports_from_the_root() -> None:
    code = (
        "import platform, uuid, sqlalchemy, typer; "
        "assert hasattr(platform, 'system'), platform; "
        "import evoplat, evoplat_workers; print(platform.system())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip()


def test_import_boundaries() -> None:
    """evoplat_workers sees only the family contract; only evoplat.execution imports ray;
    only evoplat.store imports the ORM; evoplat never imports evoplat_workers."""
    lint = Path(sys.executable).parent / "lint-imports"
    proc = subprocess.run(
        [str(lint), str(ROOT / "pyproject.toml")], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "broken" not in proc.stdout.lower().replace("0 broken", "")


def test_every_package_folder_is_listed_for_the_wheel() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(config["tool"]["setuptools"]["packages"])
    roots = config["tool"]["setuptools"]["package-dir"]
    found = set()
    for name, folder in roots.items():
        base = ROOT / folder
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            found.add(".".join([name, *rel.parts]) if rel.parts else name)
    assert found == listed


def test_families_are_registered_as_entry_points() -> None:
    from evoplat.families import available_families, load_family

    assert available_families()["arrowbot"] == "evoplat_workers.arrowbot:family"
    assert load_family("arrowbot").name == "arrowbot"


def _public_modules() -> list[str]:
    """Every package of evoplat and evoplat_workers, and evoplat's public top-level modules."""
    import evoplat
    import evoplat_workers

    names = ["evoplat", "evoplat_workers"]
    for root in (evoplat, evoplat_workers):
        for info in pkgutil.walk_packages(root.__path__, root.__name__ + "."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                names.append(info.name)
    return names


def _defined_public_names(module: types.ModuleType) -> set[str]:
    """What a module offers: the public names it (or, for a package, one of its modules)
    defines - classes, functions and constants - not what it imports from elsewhere."""
    found = set()
    for name, value in vars(module).items():
        if name.startswith("_") or name == "annotations" or isinstance(value, types.ModuleType):
            continue
        home = getattr(value, "__module__", None)
        if not isinstance(home, str):  # a constant: defined where it is found
            home = module.__name__
        if home == module.__name__ or home.startswith(module.__name__ + "."):
            found.add(name)
    return found


def test_public_names() -> None:
    """Every package's and public module's ``__all__`` is exactly what it offers, both ways:
    each listed name exists, and each public name is listed (records.py and errors.py too)."""
    modules = _public_modules()
    assert {"evoplat.records", "evoplat.errors", "evoplat.store"} <= set(modules)
    for name in modules:
        module = importlib.import_module(name)
        listed = getattr(module, "__all__", None)
        assert listed is not None, f"{name} has no __all__"
        assert len(listed) == len(set(listed)), f"{name}.__all__ repeats a name"
        missing = [n for n in listed if not hasattr(module, n)]
        assert not missing, f"{name}.__all__ names what it does not have: {missing}"
        assert not [n for n in listed if n.startswith("_") and n != "__version__"], name
        unlisted = sorted(_defined_public_names(module) - set(listed))
        assert not unlisted, f"{name} offers names that its __all__ does not list: {unlisted}"


def test_every_package_keeps_its_modules_to_itself() -> None:
    """Each package with private modules has an import-linter contract that only it imports
    them (test_import_boundaries checks them), so a new package cannot be forgotten."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    protected = {
        tuple(c["protected_modules"]): c["allowed_importers"]
        for c in config["tool"]["importlinter"]["contracts"]
        if c["type"] == "protected"
    }
    for name in _public_modules():
        module = importlib.import_module(name)
        if name in ("evoplat", "evoplat_workers") or not hasattr(module, "__path__"):
            continue
        assert protected.get((f"{name}.*",)) == [name], f"no contract keeps {name}'s modules"


def test_compose_file_has_every_role_and_the_commands_the_tests_run() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert set(services) == {"postgres", "migrate", "ray-head", "ray-worker", "driver"}
    assert services["migrate"]["command"] == ["evoplat", "db", "upgrade"]
    assert services["migrate"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    # The driver's host joins the cluster as a node without CPUs, then attaches with "auto"
    # (a Ray driver talks to its own host's raylet).
    driver = cluster_commands.shell_steps(services["driver"]["command"])
    assert driver == [
        ["ray", "start", "--address=ray-head:6379", "--num-cpus=0"],
        ["evoplat", "work", "--ray-address", "auto"],
    ]
    assert services["driver"]["command"][:2] == ["sh", "-c"]
    assert "exec evoplat work" in services["driver"]["command"][2]
    head = services["ray-head"]["command"]
    assert head[:3] == ["ray", "start", "--head"] and "--port=6379" in head
    assert "--num-cpus=0" in head  # it schedules; the workers evaluate
    worker = services["ray-worker"]["command"]
    assert worker[:2] == ["ray", "start"] and "--address=ray-head:6379" in worker
    assert "deploy" not in services["ray-worker"] or "replicas" not in services["ray-worker"]
    env = compose["x-evoplat"]["environment"]
    assert env["EVOPLAT_DB"].startswith("postgresql+psycopg://")
    # Ray's token: from the environment, and compose refuses to start without one.
    assert env["RAY_AUTH_TOKEN"].startswith("${RAY_AUTH_TOKEN:?")
    for name in ("migrate", "ray-head", "ray-worker", "driver"):
        assert services[name]["environment"]["RAY_AUTH_TOKEN"] == env["RAY_AUTH_TOKEN"]
    assert (ROOT / "Dockerfile").exists()
    # The commands exist in this CLI with these options.
    evoplat = str(Path(sys.executable).parent / "evoplat")
    for args in (["db", "upgrade", "--help"], ["work", "--help"]):
        out = subprocess.run([evoplat, *args], capture_output=True, text=True, check=True).stdout
        if args[0] == "work":
            assert "--ray-address" in out


def test_readme_quick_start_is_two_commands_and_ci_runs_the_test_one() -> None:
    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Quick start", 1)[1].split("```sh", 1)[1].split("```", 1)[0]
    commands = [line.split("#")[0].strip() for line in block.strip().splitlines()]
    assert commands == ["make demo", "make test"]
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def test_the_runtime_lock_pins_what_running_needs_as_the_full_lock_does() -> None:
    """`make demo` installs requirements-run.lock: every runtime dependency of evoplat
    (recursively), pinned as in requirements.lock, and none of the dev tools."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("runtime_lock", ROOT / ".ci/runtime-lock.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    full = (ROOT / "requirements.lock").read_text().splitlines()
    run = (ROOT / "requirements-run.lock").read_text().splitlines()
    assert set(run) <= set(full)
    pinned = {module._key(line.split("==")[0]) for line in run}
    assert pinned == module.runtime_closure()
    assert not pinned & {"pytest", "mypy", "ruff", "playwright", "hypothesis"}


def test_test_modules_import_no_test_module_and_local_helpers_are_known_to_ruff() -> None:
    """What tests share lives in helper modules (tests/*.py without the test_ prefix), never
    in another test module: importing one runs its module-level code and fixtures twice. Each
    helper is a local folder module for ruff's import order, so a new one is not forgotten."""
    tests = ROOT / "tests"
    helpers = {p.stem for p in tests.glob("*.py") if not p.name.startswith("test_")}
    helpers |= {p.stem for p in tests.glob("*/*.py") if not p.name.startswith("test_")}
    offenders = []
    for path in sorted(tests.rglob("test_*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = (
                [alias.name for alias in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            offenders += [
                f"{path.relative_to(ROOT)} imports {n}" for n in names if n.startswith("test_")
            ]
    assert offenders == []
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    known = set(config["tool"]["ruff"]["lint"]["isort"]["known-local-folder"])
    assert helpers - {"__init__"} <= known, sorted(helpers - known)
