"""GRN initialisation and mutation statistics, both variants (spec: grn.md "Mutation")."""

from __future__ import annotations

from collections import Counter

import pytest

from evoplat.algorithms import DefaultStream
from evoplat.errors import GenomeFormatError
from evoplat.families import load_family
from evoplat_workers.grn import GrnGenome
from evoplat_workers.grn._genome import decode, encode, from_json, to_json
from evoplat_workers.grn._variation import _mutate_node, fractions

FAMILY = load_family("grn")
SAMPLES = 20_000


def params(**kw: object) -> dict[str, object]:
    return FAMILY.resolve(kw)


def close_to(count: int, total: int, p: float) -> bool:
    sd = (total * p * (1 - p)) ** 0.5
    return abs(count - total * p) <= 5 * sd + 1


def test_fractions_are_the_originals() -> None:
    assert fractions(params()) == (0.25, 0.5)
    d_f, d_i = fractions(params(insert_delete_ratio=3.0))
    assert (d_f, d_i) == (0.125, 0.5)


def test_each_node_is_picked_with_probability_0_05(monkeypatch: pytest.MonkeyPatch) -> None:
    import evoplat_workers.grn._variation as variation

    picked: Counter[int] = Counter()
    real = variation._mutate_node

    def counting(v: list[int], node: int, *args: object) -> None:
        picked[node] += 1
        real(v, node, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(variation, "_mutate_node", counting)
    stream = DefaultStream.seeded(1)
    p = params(size=10)
    parent = GrnGenome.of(tuple([1, 0, -1, 0, 0, 1, 0, 0, -1, 0] * 10))
    trials = SAMPLES // 2
    none = 0
    for _ in range(trials):
        before = sum(picked.values())
        _, op = FAMILY.mutate(parent, stream, p)
        none += sum(picked.values()) == before
        assert op == ("no-change" if sum(picked.values()) == before else "node-mutation")
    for node in range(10):
        assert close_to(picked[node], trials, 0.05)
    assert close_to(none, trials, 0.95**10)


def node_ops(column: list[int], rng: DefaultStream, p: dict[str, object], n: int) -> Counter[str]:
    """What happens to node 0's column over many single-node operations."""
    out: Counter[str] = Counter()
    column = [x & 0xFF for x in column]  # weights as signed bytes
    for _ in range(SAMPLES):
        v = bytearray(n * n)
        for k, x in enumerate(column):
            v[k * n] = x
        before = sum(1 for k in range(n) if v[k * n])
        _mutate_node(v, 0, n, rng, p)
        after = sum(1 for k in range(n) if v[k * n])
        changed = [v[k * n] for k in range(n)] != column
        out[
            "delete"
            if after < before
            else "insert"
            if after > before
            else "swap"
            if changed
            else "none"
        ] += 1
    return out


def test_operation_frequencies_and_fall_through() -> None:
    stream = DefaultStream.seeded(2)
    n = 6
    code = params(size=n)
    mid = node_ops([1, 0, -1, 0, 1, 0], stream, code, n)
    assert close_to(mid["delete"], SAMPLES, 0.25)
    assert close_to(mid["insert"], SAMPLES, 0.25)
    assert close_to(mid["swap"] + mid["none"], SAMPLES, 0.5)  # a swap may restore the column
    empty = node_ops([0] * n, stream, code, n)
    assert empty == {"insert": SAMPLES}  # [code]: delete and swap fall through to an insert
    full = node_ops([1] * n, stream, code, n)
    assert full["insert"] == 0 and close_to(full["delete"], SAMPLES, 0.25)
    text = params(size=n, impossible="skip")
    empty_text = node_ops([0] * n, stream, text, n)
    assert close_to(empty_text["none"], SAMPLES, 0.25)  # a delete on nothing: unchanged
    assert close_to(empty_text["insert"], SAMPLES, 0.75)  # insert, and swap's insert half
    full_text = node_ops([1] * n, stream, text, n)
    # An insert on a full column does nothing, and a swap refills the freed slot with the
    # same sign half of the time.
    assert close_to(full_text["none"], SAMPLES, 0.25 + 0.5 / 2)
    assert close_to(full["none"], SAMPLES, 0.75 / 2)  # [code]: the insert falls through


def test_column_code_and_row_text() -> None:
    stream = DefaultStream.seeded(3)
    n = 5
    p = params(size=n, node_probability=1.0)
    child, _ = FAMILY.mutate(GrnGenome.of((0,) * 25), stream, p)
    cols = {i % n for i, v in enumerate(child.values) if v}
    assert len(cols) == n  # every node (column) got exactly one connection
    per_col = Counter(i % n for i, v in enumerate(child.values) if v)
    assert set(per_col.values()) == {1}
    child, _ = FAMILY.mutate(
        GrnGenome.of((0,) * 25), stream, params(size=n, node_probability=1.0, mutation_axis="row")
    )
    per_row = Counter(i // n for i, v in enumerate(child.values) if v)
    assert set(per_row.values()) == {1} and len(per_row) == n


def test_no_node_picked_still_makes_a_new_genome() -> None:
    stream = DefaultStream.seeded(4)
    child, op = FAMILY.mutate(GrnGenome.of((1,) * 4), stream, params(size=2, node_probability=0.0))
    assert op == "no-change" and child.values == (1,) * 4


def test_sparse_initial_genomes_are_mostly_empty_for_n_10() -> None:
    stream = DefaultStream.seeded(5)
    p = params(size=10, initial="sparse")
    empty = 0
    for _ in range(SAMPLES // 2):
        g, op = FAMILY.initial(stream, p)
        assert op == "init-sparse"
        per_col = Counter(i % 10 for i, v in enumerate(g.values) if v)
        assert all(c == 1 for c in per_col.values())
        empty += g.connections == 0
    assert close_to(empty, SAMPLES // 2, 0.95**10)  # about 60%


def test_random_initial_genomes() -> None:
    stream = DefaultStream.seeded(6)
    counts: Counter[int] = Counter()
    for _ in range(1000):
        g, op = FAMILY.initial(stream, params(size=10))
        assert op == "init-random"
        counts.update(g.values)
    for v in (-1, 0, 1):
        assert close_to(counts[v], 100_000, 1 / 3)


def test_codecs() -> None:
    stream = DefaultStream.seeded(7)
    p = params(size=7)
    for _ in range(100):
        g, _ = FAMILY.initial(stream, p)
        assert decode(encode(g), 7) == g and from_json(to_json(g), 7) == g
    assert to_json(GrnGenome.of((1, 0, -1, 1)))["matrix"] == [[1, 0], [-1, 1]]
    with pytest.raises(GenomeFormatError, match="2 rows of 2"):
        from_json({"matrix": [[1, 0]]}, 2)
    # Stored at two bits a weight: 1 + 225 bytes for N = 30.
    assert len(encode(GrnGenome.of([-1, 1, 0] * 300))) == 226
    assert encode(GrnGenome.of((1, 0, -1, 1))) == bytes((2, 0b01_11_00_01))
    with pytest.raises(GenomeFormatError, match="expected 2 bytes"):
        decode(b"\x02\x00\x00", 2)
    with pytest.raises(GenomeFormatError, match="out of range"):
        decode(bytes((2, 0b10)), 2)  # the unused code
    with pytest.raises(GenomeFormatError, match="out of range"):
        decode(bytes((3, 0, 0, 0b100)), 3)  # a weight beyond N^2 in the padding
