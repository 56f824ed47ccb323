"""The reduced appendix A.1 experiment through the platform, and what a GRN genome costs on disk.

1. jobs/grn_reduced_pcc.toml and jobs/grn_reduced_ptsm.toml (P&CC-random, P&CC-sparse and
   P&TSM-sparse for N = 10 and 30, 10 runs of 500 generations each: 60 runs) with `evoplat run`
   into a fresh SQLite file on local Ray, timed from the command's start to its end. The
   baseline, measured in this process, is the original's way of evaluating: one genome at a time,
   one numpy matrix-vector product per step (benchmarks/grn_eval.py), on a sample of the genomes
   the platform recorded; the ratio is the baseline's projected time for every recorded genome
   against the platform's wall time (the baseline on one core, the platform on all of them).
2. One full task-B run (N = 30, P&CC-sparse, population 100, 2250 generations) in a file of its
   own: bytes per recorded genome, against the original's text population logs.

Run: .venv/bin/python benchmarks/grn_experiment.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import random
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from grn_eval import FAMILY, baseline_fitness

ROOT = Path(__file__).resolve().parents[1]
EVOPLAT = Path(sys.executable).parent / "evoplat"

TASK_B_RUN = """
[experiment]
name = "task-b-one-run"
seed = 2298
generations = {generations}

[family]
name = "grn"
size = 30
initial = "sparse"
modularity = "best"

[algorithm]
name = "stochastic-pareto"
population = 100
p_cc = 0.25
tie_break = "none"
"""


def evoplat_run(job: Path, db: Path, overrides: list[str]) -> float:
    cmd = [str(EVOPLAT), "run", str(job), "--db", str(db), "--quiet"]
    for item in overrides:
        cmd += ["--set", item]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        print(proc.stdout, proc.stderr)
        raise SystemExit(proc.returncode)
    print("  " + proc.stdout.strip().splitlines()[1])
    return wall


def genomes_by_size(db: Path) -> dict[int, int]:
    with sqlite3.connect(db) as conn:
        rows = conn.execute(
            "SELECT json_extract(r.params, '$.family.size'), count(*) FROM genomes g "
            "JOIN runs r ON r.id = g.run_id GROUP BY 1"
        ).fetchall()
    return {int(n): int(count) for n, count in rows}


def sample(db: Path, n: int, count: int) -> list:
    with sqlite3.connect(db) as conn:
        blobs = [
            row[0]
            for row in conn.execute(
                "SELECT g.data FROM genomes g JOIN runs r ON r.id = g.run_id "
                "WHERE json_extract(r.params, '$.family.size') = ?",
                (n,),
            )
        ]
    chosen = random.Random(1).sample(blobs, min(count, len(blobs)))
    params = FAMILY.resolve({"size": n})
    return [FAMILY.decode(blob, params) for blob in chosen]


def baseline_rate(genomes: list, n: int) -> float:
    start = time.perf_counter()
    for genome in genomes:
        baseline_fitness(genome, n)
    return len(genomes) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 runs of 100 generations each")
    args = parser.parse_args()
    overrides = ["experiment.replicates=2", "experiment.generations=100"] if args.quick else []
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "reduced.db"
        print("the reduced appendix experiment through the platform:")
        wall = sum(
            evoplat_run(ROOT / "jobs" / f"grn_reduced_{kind}.toml", db, overrides)
            for kind in ("pcc", "ptsm")
        )
        counts = genomes_by_size(db)
        total = sum(counts.values())
        projected = 0.0
        for n, count in sorted(counts.items()):
            rate = baseline_rate(sample(db, n, 300), n)
            projected += count / rate
            print(f"  N = {n}: {count:,} genomes recorded; baseline {rate:,.0f} genomes/s")
        print(
            f"reduced experiment: {wall:.1f} s wall on {cores} cores, {total:,} genomes recorded "
            f"({total / wall:,.0f} genomes/s)"
        )
        print(
            f"baseline (one genome at a time, one core): {projected:.0f} s projected for the "
            f"same genomes: {projected / wall:.0f}x"
        )

        generations = 200 if args.quick else 2250
        job = Path(tmp) / "task_b.toml"
        job.write_text(TASK_B_RUN.format(generations=generations))
        one = Path(tmp) / "task_b.db"
        print(f"one task-B run (N = 30, P&CC-sparse, {generations} generations):")
        evoplat_run(job, one, [])
        with sqlite3.connect(one) as conn:
            conn.execute("VACUUM")
            genomes = conn.execute("SELECT count(*) FROM genomes").fetchone()[0]
            row_bytes = conn.execute(
                "SELECT sum(pgsize) FROM dbstat WHERE name IN ('genomes', "
                "'sqlite_autoindex_genomes_1')"
            ).fetchone()[0]
            lines = conn.execute("SELECT data FROM genomes LIMIT 2000").fetchall()
        size = one.stat().st_size
        params = FAMILY.resolve({"size": 30})
        # The original's population logs: "score id w1 ... w900" per genome, as text.
        text = sum(
            len(f"{0.123456789012:.12g} {123456} ")
            + len(" ".join(map(str, FAMILY.decode(blob, params).values)))
            + 1
            for (blob,) in lines
        ) / len(lines)
        print(
            f"storage: {genomes:,} genomes, {size / 1e6:.1f} MB file = {size / genomes:.0f} "
            f"bytes per genome ({row_bytes / genomes:.0f} in the genomes table and its index); "
            f"the original's text logs: {text:.0f} bytes per genome: {text / (size / genomes):.1f}x"
        )
        print(
            f"100 such runs: {100 * size / 1e9:.1f} GB"
            + (" (at this run length)" if args.quick else "")
        )


if __name__ == "__main__":
    main()
