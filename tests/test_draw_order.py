"""One random draw per statement, so that the order of draws is the order of the statements.

Which of two draws in one statement comes first is decided by Python's evaluation order, not
by the spec: in ``w[zeros[rng.below(k)]] = (-1, 1)[rng.below(2)]`` the sign on the right is
drawn before the position on the left, the reverse of arrowbot-replay.md section 3. That one
line made the Arrowbot replay diverge from every original log while the stream stayed in step.
This test reads the families' and the algorithms' code and refuses any statement that draws
twice; a draw is a call of a method of the run's generator (``rng.below(...)``,
``self._rng.random()``) or a call that is handed the generator (``mutate(genome, rng, ...)``).
A comprehension counts once when its element draws once: its draws come one per item, in order.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

from conftest import ROOT

GENERATOR_NAMES = {"rng", "_rng", "stream"}
PRIMITIVES = ROOT / "platform" / "evoplat" / "algorithms" / "_streams.py"
"""The generators themselves, whose primitives are built from several words on purpose."""
SOURCES = sorted(
    path
    for path in [
        *(ROOT / "workers" / "evoplat_workers").rglob("*.py"),
        *(ROOT / "platform" / "evoplat" / "algorithms").glob("*.py"),
    ]
    if path != PRIMITIVES
)


def _is_generator(node: ast.AST) -> bool:
    if isinstance(node, ast.Name):
        return node.id in GENERATOR_NAMES
    return isinstance(node, ast.Attribute) and node.attr in GENERATOR_NAMES


def _draws(node: ast.AST) -> int:
    """How many draws evaluating ``node`` makes, counting a comprehension once."""
    if isinstance(node, ast.Lambda):
        return 0  # its body draws when it is called, where the call is counted
    if isinstance(node, (ast.ListComp, ast.SetComp, ast.GeneratorExp, ast.DictComp)):
        # One draw per item is a sequence in item order; two per item interleave.
        elements = [node.key, node.value] if isinstance(node, ast.DictComp) else [node.elt]
        parts = [*elements, *(c for g in node.generators for c in [*g.ifs, g.iter])]
        return sum(_draws(part) for part in parts)
    here = isinstance(node, ast.Call) and (
        (isinstance(node.func, ast.Attribute) and _is_generator(node.func.value))
        or any(_is_generator(a) for a in [*node.args, *(k.value for k in node.keywords)])
    )
    return int(here) + sum(_draws(child) for child in ast.iter_child_nodes(node))


def _evaluated_parts(statement: ast.stmt) -> list[ast.AST]:
    """The expressions a statement evaluates itself (not those of the statements it holds)."""
    if isinstance(statement, (ast.If, ast.While)):
        return [statement.test]
    if isinstance(statement, (ast.For, ast.AsyncFor)):
        return [statement.iter]
    if isinstance(statement, (ast.With, ast.AsyncWith)):
        return [item.context_expr for item in statement.items]
    if isinstance(statement, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        return []
    if isinstance(statement, ast.Match):
        return [statement.subject]
    if isinstance(statement, ast.Try):
        return []
    return [statement]


def statements_drawing_twice(source: str) -> Iterator[tuple[int, str]]:
    """(line, text) of every statement of ``source`` that makes more than one draw."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.stmt) and sum(map(_draws, _evaluated_parts(node))) > 1:
            yield node.lineno, ast.unparse(node).splitlines()[0]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_statement_draws_at_most_once(path: Path) -> None:
    found = [
        f"{path.relative_to(ROOT)}:{line}: {text}"
        for line, text in statements_drawing_twice(path.read_text(encoding="utf-8"))
    ]
    assert not found, "write one draw per statement, in the spec's order:\n" + "\n".join(found)


@pytest.mark.parametrize(
    ("code", "twice"),
    [
        ("w[zeros[rng.below(len(zeros))]] = (-1, 1)[rng.below(2)]", True),
        ("x = mutate(g, rng, p) + self._rng.random()", True),
        ("if rng.random() < 0.5 and rng.below(3):\n    pass", True),
        ("m = [rng.below(3) + rng.below(3) for _ in range(n)]", True),
        ("position = zeros[rng.below(len(zeros))]\nw[position] = (-1, 1)[rng.below(2)]", False),
        ("m = tuple(rng.below(n + 1) for _ in range(n))", False),
        ("if rng.random() < mu:\n    _mutate_node(v, node, n, rng, params)", False),
        ("new_weight = lambda rng: 2.0 * rng.random() - 1.0", False),
    ],
)
def test_the_check_finds_two_draws_in_one_statement(code: str, twice: bool) -> None:
    assert bool(list(statements_drawing_twice(code))) is twice
