"""How fast the command line starts, and ``evoplat evaluate arrowbot`` from standard input.

Three measurements, each the best of several runs of the real console script:

- ``evoplat --help`` and ``evoplat status`` on a small database, against ``python -c pass``
  (the interpreter's own start-up; the target is at most 0.5 s for both commands);
- ``evoplat evaluate arrowbot --set segments=N`` of 100,000 genomes (N = 3) piped in as JSON
  lines, start-up and JSON included, against the per-genome numpy RK4 of
  benchmarks/arrowbot_eval.py (timed on a sample, per genome; the target is at least 100x).

Run: .venv/bin/python benchmarks/cli_startup.py [--genomes 100000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from arrowbot_eval import FAMILY, baseline_error, run_genomes

ROOT = Path(__file__).resolve().parent.parent
EXE = shutil.which("evoplat", path=str(Path(sys.executable).parent)) or "evoplat"


def wall(
    args: list[str], repeats: int, stdin: bytes | None = None, cwd: Path | None = None
) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(args, input=stdin, stdout=subprocess.DEVNULL, check=True, cwd=cwd)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--genomes", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    python = wall([sys.executable, "-c", "pass"], args.repeats)
    help_s = wall([EXE, "--help"], args.repeats)
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "small.db"
        job = ROOT / "jobs" / "quickstart.toml"
        subprocess.run(
            [EXE, "run", str(job), "--inline", "-q", "--db", str(db),
             "--set", "experiment.generations=3"],
            check=True, stdout=subprocess.DEVNULL, cwd=tmp,
        )  # fmt: skip
        status_s = wall([EXE, "status", "--db", str(db)], args.repeats, cwd=Path(tmp))
    print(f"python -c pass      {python:6.3f} s")
    print(f"evoplat --help      {help_s:6.3f} s  ({help_s / python:.1f}x the interpreter)")
    print(f"evoplat status      {status_s:6.3f} s  ({status_s / python:.1f}x the interpreter)")

    n = 3
    genomes = run_genomes(n, 300, 50)
    lines = [
        json.dumps(FAMILY.to_json(g, FAMILY.resolve({"segments": n})))
        for g in (genomes * (args.genomes // len(genomes) + 1))[: args.genomes]
    ]
    stdin = ("\n".join(lines) + "\n").encode()
    cli_s = wall([EXE, "evaluate", "arrowbot", "--set", f"segments={n}"], 3, stdin=stdin)
    sample = genomes[:: max(1, len(genomes) // 500)]
    start = time.perf_counter()
    for g in sample:
        baseline_error(g, n)
    per_genome = (time.perf_counter() - start) / len(sample)
    ratio = per_genome * args.genomes / cli_s
    print(
        f"evaluate arrowbot   {cli_s:6.3f} s for {args.genomes:,} genomes from stdin "
        f"({args.genomes / cli_s:,.0f}/s); numpy RK4 {1 / per_genome:,.0f}/s: {ratio:.0f}x"
    )


if __name__ == "__main__":
    main()
