"""Write requirements-run.lock: the pins of requirements.lock that running evoplat needs.

`make demo` installs only these; `make test` installs all of requirements.lock (the dev tools
too). Run with the project's virtualenv, after `make lock` (which calls it): the runtime
dependencies are read from the installed metadata of evoplat, recursively, without extras
that evoplat does not ask for.
"""

from __future__ import annotations

import re
import sys
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

from packaging.requirements import Requirement


def _key(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def runtime_closure() -> set[str]:
    """The normalised names of every distribution evoplat needs at run time."""
    seen: set[tuple[str, tuple[str, ...]]] = set()

    def walk(name: str, extras: tuple[str, ...]) -> None:
        try:
            dist = distribution(name)
        except PackageNotFoundError:
            return  # a requirement for another platform or Python
        if (_key(name), extras) in seen:
            return
        seen.add((_key(name), extras))
        for text in dist.requires or []:
            req = Requirement(text)
            wanted = extras or ("",)
            if req.marker is None or any(req.marker.evaluate({"extra": e}) for e in wanted):
                walk(req.name, tuple(sorted(req.extras)))

    for text in distribution("evoplat").requires or []:
        req = Requirement(text)
        if req.marker is None or req.marker.evaluate({"extra": ""}):
            walk(req.name, tuple(sorted(req.extras)))
    return {name for name, _ in seen}


def main() -> None:
    root = Path(__file__).resolve().parent.parent
    needed = runtime_closure()
    lines = (root / "requirements.lock").read_text().splitlines()
    kept = [line for line in lines if _key(line.split("==")[0]) in needed]
    missing = needed - {_key(line.split("==")[0]) for line in kept}
    if missing:
        sys.exit(f"requirements.lock does not pin {', '.join(sorted(missing))}: run make lock")
    (root / "requirements-run.lock").write_text("\n".join(kept) + "\n")


if __name__ == "__main__":
    main()
