"""The repository's standing rules: layout, import boundaries, packaging, compose file."""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys
import tomllib
from pathlib import Path

import yaml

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


def test_public_names() -> None:
    """Every package's __all__ names exist, and no private module leaks into it."""
    import evoplat

    for info in pkgutil.walk_packages(evoplat.__path__, "evoplat."):
        if info.name.split(".")[-1].startswith("_") or not info.ispkg:
            continue
        module = importlib.import_module(info.name)
        names = getattr(module, "__all__", None)
        assert names is not None, f"{info.name} has no __all__"
        assert len(names) == len(set(names)), info.name
        for name in names:
            assert hasattr(module, name), f"{info.name}.__all__ names missing {name}"
            assert not name.startswith("_"), name


def test_compose_file_has_every_role_and_the_commands_the_tests_run() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert set(services) == {"postgres", "migrate", "ray-head", "ray-worker", "driver"}
    assert services["migrate"]["command"] == ["evoplat", "db", "upgrade"]
    assert services["migrate"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert services["driver"]["command"][:2] == ["evoplat", "work"]
    assert "--ray-address" in services["driver"]["command"]
    head = services["ray-head"]["command"]
    assert head[:3] == ["ray", "start", "--head"] and "--port=6379" in head
    worker = services["ray-worker"]["command"]
    assert worker[:2] == ["ray", "start"] and "--address=ray-head:6379" in worker
    assert "deploy" not in services["ray-worker"] or "replicas" not in services["ray-worker"]
    env = compose["x-evoplat"]["environment"]
    assert env["EVOPLAT_DB"].startswith("postgresql+psycopg://")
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
