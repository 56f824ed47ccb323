"""Finding families: by entry point (``evoplat.families``) or by ``module:attribute``."""

from __future__ import annotations

import functools
import importlib
from importlib.metadata import entry_points
from typing import Any

from evoplat.errors import NotFoundError
from evoplat.families._contract import Family

ENTRY_POINT_GROUP = "evoplat.families"


def available_families() -> dict[str, str]:
    """Registered family names and the ``module:attribute`` each entry point names."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


@functools.cache
def load_family(ref: str) -> Family[Any]:
    """The family called ``ref`` (an entry-point name) or found at ``module:attribute``.

    The attribute may be a :class:`Family` instance or a subclass (instantiated without
    arguments). Results are cached per process, so workers resolve each family once.

    Raises:
        NotFoundError: no such family, or the reference does not name a family.
    """
    target = available_families().get(ref, ref)
    if ":" not in target:
        known = ", ".join(sorted(available_families())) or "none installed"
        raise NotFoundError(
            f'unknown family "{ref}" (installed: {known}; or give "module:attribute")'
        )
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise NotFoundError(f'family "{ref}": cannot import module {module_name}: {exc}') from exc
    obj: Any = module
    for part in attr.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise NotFoundError(f'family "{ref}": {module_name} has no attribute {attr}')
    if isinstance(obj, type) and issubclass(obj, Family):
        obj = obj()
    if not isinstance(obj, Family):
        raise NotFoundError(f'family "{ref}": {target} is not an evoplat Family')
    return obj
