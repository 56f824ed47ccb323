"""Finding families: only among the installed ``evoplat.families`` entry points, by name.

A job file, a ``--set`` or a database row names a family; that name is looked up among the
entry points of installed distributions and nothing else. No module is ever imported because a
name says so (a name such as ``"evil:Fam"`` is just an unknown name): a third-party family is an
installed package with an entry point.
"""

from __future__ import annotations

import functools
import importlib
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from evoplat.errors import NotFoundError
from evoplat.families._contract import Family

ENTRY_POINT_GROUP = "evoplat.families"


def _entry_points() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available_families() -> dict[str, str]:
    """Installed family names and the ``module:attribute`` each entry point names."""
    return {name: ep.value for name, ep in _entry_points().items()}


@functools.cache
def load_family(name: str) -> Family[Any]:
    """The installed family called ``name``.

    The entry point may name a :class:`Family` instance or a subclass (instantiated without
    arguments). Results are cached per process, so workers resolve each family once.

    Raises:
        NotFoundError: no installed family has this name, or its entry point does not give a
            family (or cannot be loaded).
    """
    found = _entry_points().get(name)
    if found is None:
        known = ", ".join(sorted(available_families())) or "none installed"
        raise NotFoundError(
            f'unknown family "{name}" (installed: {known}; a family is an installed package '
            'with an "evoplat.families" entry point)'
        )
    try:
        # What EntryPoint.load() does, spelled out (the safety scan refuses unknown loaders).
        obj: Any = importlib.import_module(found.module)
        for part in found.attr.split(".") if found.attr else ():
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise NotFoundError(
            f'family "{name}": its entry point {found.value} cannot be loaded: {exc}'
        ) from exc
    if isinstance(obj, type) and issubclass(obj, Family):
        obj = obj()
    if not isinstance(obj, Family):
        raise NotFoundError(f'family "{name}": {found.value} is not an evoplat Family')
    return obj
