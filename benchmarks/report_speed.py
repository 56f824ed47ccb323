"""How fast `evoplat report` reads a big database, against loading its generations by hand.

Two databases:

1. the full fig. 3.5 job (200 runs x 600 generations, 5.2 M genomes), made with `evoplat run
   jobs/fig3_5.toml` (about 3 minutes here) unless `--fig35 PATH` names one already made;
2. a chapter 3 sweep of thousands of runs (`jobs/ch3_pmm_n3.toml`: 42 grid points x 100 runs
   x 600 generations). Running it would take about an hour here, so its runs are created by
   `evoplat submit` and their rows written straight into the real schema: every generation
   row (2.5 M, with real-looking summaries) and one genome per generation (a real Arrowbot
   genome's bytes), so that fronts, best genomes and ancestries exist. The report's cost grows
   with the generation rows and the runs; it reads genomes only for the final fronts and the
   best genomes' ancestries.

For each, in this process: the baseline is what a user does without the report,
`ea.generations_frame(db, experiment)` (every generation row, parsed into one DataFrame);
then the report (`ea.read_report` + `ea.report_html`, what `evoplat report` does), and the
page's size. Targets: fig. 3.5 <= 20 s, the sweep <= 60 s, the page <= 10 MB.

Run: .venv/bin/python benchmarks/report_speed.py [--fig35 PATH] [--sweep-runs N] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import random
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EVOPLAT = Path(sys.executable).parent / "evoplat"


def timed_report(db: Path, experiment: str) -> tuple[float, float, int]:
    import evoplat.analysis as ea

    start = time.perf_counter()
    frame = ea.generations_frame(str(db), experiment)
    baseline = time.perf_counter() - start
    del frame
    start = time.perf_counter()
    page = ea.report_html(ea.read_report(str(db), experiment, url=f"sqlite:///{db}"))
    seconds = time.perf_counter() - start
    return baseline, seconds, len(page.encode())


def make_fig35(folder: Path) -> Path:
    db = folder / "fig35.db"
    print("making the fig. 3.5 database (evoplat run jobs/fig3_5.toml) ...", flush=True)
    command = [str(EVOPLAT), "run", str(ROOT / "jobs" / "fig3_5.toml"), "--db", str(db), "-q"]
    subprocess.run(command, check=True, capture_output=True)
    return db


def make_sweep(folder: Path, runs: int, generations: int = 600) -> Path:
    """Submit ch3_pmm_n3 (trimmed to ``runs`` runs) and write its rows straight into SQLite."""
    db = folder / "sweep.db"
    tiny = folder / "tiny.db"
    job = ROOT / "jobs" / "ch3_pmm_n3.toml"
    subprocess.run(
        [str(EVOPLAT), "run", str(job), "--inline", "-q", "--db", str(tiny), "--name", "tiny",
         "--set", "experiment.replicates=1", "--set", "experiment.generations=1"],
        check=True, capture_output=True,
    )  # fmt: skip
    blob = sqlite3.connect(tiny).execute("SELECT data FROM genomes LIMIT 1").fetchone()[0]
    subprocess.run(
        [str(EVOPLAT), "submit", str(job), "--db", str(db)], check=True, capture_output=True
    )
    con = sqlite3.connect(db)
    ids = [r[0] for r in con.execute("SELECT id FROM runs ORDER BY id")]
    keep = ids[:runs]
    con.execute(f"DELETE FROM runs WHERE id > {keep[-1]}")
    rng = random.Random(1)
    now = time.time()
    print(f"writing {len(keep)} runs x {generations + 1} generations ...", flush=True)
    for run_id in keep:
        error, gens, genomes = 0.0, [], []
        for g in range(generations + 1):
            error -= rng.random() * 0.02
            summary = {
                "best_error": error,
                "best_connections": float(rng.randint(3, 9)),
                "mu_l1": rng.random(),
                "mu_hamming": rng.random(),
            }
            gens.append((run_id, g, 1, 1, 1, g, json.dumps(summary), f"[{g}]", f"[{g}]", now))
            metrics = {"error": error, "connections": summary["best_connections"]}
            genomes.append(
                (run_id, g, g, None if g == 0 else g - 1, 0, g,
                 "init-dense" if g == 0 else "controller-modify", blob, json.dumps(metrics))
            )  # fmt: skip
        con.executemany(
            "INSERT INTO generations (run_id, generation, population_size, front_size, children,"
            " best_genome_id, summary, population, front, recorded_at)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            gens,
        )
        con.executemany(
            "INSERT INTO genomes (run_id, genome_id, local_id, parent_id, lineage_id,"
            " birth_generation, operator, data, metrics) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            genomes,
        )
    con.execute(
        "UPDATE runs SET status = 'finished', generation = ?, started_at = ?, finished_at = ?",
        (generations, now - 3600, now),
    )
    con.commit()
    con.close()
    return db


def report_line(name: str, baseline: float, seconds: float, size: int, target: float) -> None:
    print(
        f"{name}: report {seconds:.1f} s (target <= {target:.0f} s), page {size / 1e6:.1f} MB; "
        f"loading every generation row by hand {baseline:.1f} s; "
        f"ratio report / by hand: {seconds / baseline:.2f}x"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fig35", type=Path, help="an existing fig. 3.5 database")
    parser.add_argument("--sweep-runs", type=int, default=4200)
    parser.add_argument("--keep", type=Path, help="keep the databases in this folder")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        fig35 = args.fig35 or make_fig35(folder)
        report_line("fig. 3.5 (200 runs, 600 generations)", *timed_report(fig35, "fig3.5"), 20)
        sweep = folder / "sweep.db"
        if not sweep.exists():
            sweep = make_sweep(folder, args.sweep_runs)
        runs = sqlite3.connect(sweep).execute("SELECT count(*) FROM runs").fetchone()[0]
        report_line(
            f"chapter 3 sweep ({runs} runs, 600 generations)",
            *timed_report(sweep, "ch3-pmm-n3"),
            60,
        )


if __name__ == "__main__":
    main()
