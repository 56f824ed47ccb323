"""Time to result: a whole dissertation job end to end on this machine.

Default: jobs/fig3_5.toml - P_mm in {0, 0.2} x 100 runs, N = 3, population 50, 600 generations,
everything recorded in a fresh SQLite file, on a local Ray with one worker per core - timed
from the command's start (job parsing, Ray start-up and all) to its end, exactly as
`evoplat run` does it. The original toolchain took about 40 s per run on one core: about
67 minutes for these 200 runs on 2 cores.

Run: .venv/bin/python benchmarks/time_to_result.py [JOB.toml] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORIGINAL_SECONDS_PER_RUN = 40.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("job", nargs="?", default=str(ROOT / "jobs" / "fig3_5.toml"))
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    evoplat = Path(sys.executable).parent / "evoplat"
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "result.db"
        cmd = [str(evoplat), "run", args.job, "--db", str(db), "--quiet"]
        for item in args.overrides:
            cmd += ["--set", item]
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            print(proc.stdout, proc.stderr)
            raise SystemExit(proc.returncode)
        print(proc.stdout.strip())
        runs = int(
            subprocess.run(
                [
                    sys.executable,
                    "-c",
                    "import sqlite3,sys; c=sqlite3.connect(sys.argv[1]);"
                    "print(c.execute('select count(*) from runs').fetchone()[0])",
                    str(db),
                ],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
        )
        size = db.stat().st_size / 1e6
    cores = os.cpu_count() or 1
    original = runs * ORIGINAL_SECONDS_PER_RUN / cores
    print(f"time to result: {wall:.1f} s for {runs} runs on {cores} cores (database {size:.0f} MB)")
    print(
        f"original toolchain: about {original / 60:.0f} min ({ORIGINAL_SECONDS_PER_RUN:.0f} s "
        f"per run per core): {original / wall:.0f}x faster; target <= 120 s"
    )


if __name__ == "__main__":
    main()
