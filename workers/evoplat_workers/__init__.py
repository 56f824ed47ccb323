"""The genome families evoplat evaluates on its workers.

Each subpackage implements :class:`evoplat.families.Family` and is registered as an entry point
in the ``evoplat.families`` group. Nothing here touches the store, the driver or Ray.
"""

__all__: list[str] = []
