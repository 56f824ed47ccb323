"""A shared Postgres queue: 4 drivers against 1 on the same sweep, and how soon a dead or hung
driver's runs are taken over.

1. Throughput: the same sweep (16 Arrowbot runs, N = 3, population 30, 400 generations) worked
   by one `evoplat work --inline` process and by four sharing the queue (`--max-held 4`), each
   in a fresh Postgres schema; wall time from the first driver's start to the last one's end.
   The drivers evaluate in their own processes, so on this 2-core machine four cannot be more
   than about twice as fast as one.
2. Takeover: two drivers share a 16-run queue (`--lease-seconds 5`), one holding 8 runs
   (`--max-held 8`), the other the other 8 with room for 8 more (`--max-held 16`; a driver with
   room looks for claimable runs every half lease, here 2.5 s). The first is killed with
   SIGKILL (same host: recognised as dead at once) or stopped with SIGSTOP (hung, or on another
   host: only its lease expiring frees its runs). Measured from the kill, or from the hung
   driver's lease expiry, to the first generation that the survivor records for one of the
   first's runs (the survivor resumes each from its checkpoint).

Run: .venv/bin/python benchmarks/shared_queue.py   (needs the Postgres at 127.0.0.1:5432)
"""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import sqlalchemy as sa

BASE = os.environ.get(
    "EVOPLAT_BENCH_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)
EVOPLAT = str(Path(sys.executable).parent / "evoplat")
JOB = """
[experiment]
name = "queue-bench"
seed = 5
replicates = 8
generations = {generations}

[family]
name = "arrowbot"
segments = 3

[algorithm]
name = "stochastic-pareto"
population = 30

[sweep]
"family.p_morphology" = [0.0, 0.2]
"""


class Schema:
    """A fresh Postgres schema (dropped at the end) and its URL."""

    def __init__(self) -> None:
        self.name = f"bench_{secrets.token_hex(5)}"
        self.engine = sa.create_engine(BASE)
        with self.engine.begin() as conn:
            conn.execute(sa.text(f'CREATE SCHEMA "{self.name}"'))
        self.url = f"{BASE}?options=-csearch_path%3D{self.name}"
        self.reader: sa.Engine | None = None

    def query(self, sql: str) -> list[tuple[object, ...]]:
        if self.reader is None:
            self.reader = sa.create_engine(self.url)
        with self.reader.connect() as conn:
            return [tuple(r) for r in conn.execute(sa.text(sql))]

    def scalar(self, sql: str) -> Any:
        return self.query(sql)[0][0]

    def drop(self) -> None:
        if self.reader is not None:
            self.reader.dispose()
        with self.engine.begin() as conn:
            conn.execute(sa.text(f'DROP SCHEMA "{self.name}" CASCADE'))
        self.engine.dispose()


def evoplat(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    done = subprocess.run([EVOPLAT, *args], capture_output=True, text=True)
    if check and done.returncode != 0:
        raise SystemExit(done.stderr)
    return done


def driver(url: str, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [EVOPLAT, "work", "--db", url, "--inline", "--quiet", *extra],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def throughput(job: Path, drivers: int) -> float:
    schema = Schema()
    try:
        evoplat("submit", str(job), "--db", schema.url)
        start = time.perf_counter()
        procs = [driver(schema.url, "--max-held", str(16 // drivers)) for _ in range(drivers)]
        for p in procs:
            _, err = p.communicate()
            if p.returncode != 0:
                raise SystemExit(err)
        wall = time.perf_counter() - start
        (count,) = schema.query("SELECT count(*) FROM runs WHERE status = 'finished'")[0]
        assert count == 16, count
        return wall
    finally:
        schema.drop()


def takeover(job: Path, how: str) -> tuple[float, float]:
    """Seconds from a driver's death (``kill``) or its lease expiry (``stop``) to the
    survivor's claim of its runs (polled every 20 ms), and to the first generation that the
    survivor records for one of them."""
    schema = Schema()
    procs: list[subprocess.Popen[str]] = []
    try:
        evoplat("submit", str(job), "--db", schema.url)
        lease = ("--lease-seconds", "5")
        victim = driver(schema.url, "--max-held", "8", *lease)
        procs.append(victim)
        wait_until(lambda: schema.scalar("SELECT count(*) FROM runs WHERE status = 'running'") == 8)
        (owner,) = schema.query("SELECT DISTINCT lease_owner FROM runs WHERE status = 'running'")[0]
        # The survivor works the other 8 and has room for 8 more: it looks for claimable runs
        # every few seconds, as every driver with room does.
        survivor = driver(schema.url, "--max-held", "16", *lease)
        procs.append(survivor)
        wait_until(
            lambda: schema.scalar("SELECT count(*) FROM runs WHERE status = 'running'") == 16
        )
        held = [r for (r,) in schema.query(f"SELECT id FROM runs WHERE lease_owner = '{owner}'")]
        ids = ", ".join(str(int(r)) for r in held)  # type: ignore[call-overload]
        if how == "kill":
            victim.send_signal(signal.SIGKILL)
            since = time.time()
        else:
            victim.send_signal(signal.SIGSTOP)
            time.sleep(0.5)  # a heartbeat under way is in
            since = float(
                schema.scalar(f"SELECT max(lease_expires_at) FROM runs WHERE id IN ({ids})")
            )
        wait_until(
            lambda: (
                schema.scalar(
                    f"SELECT count(*) FROM runs WHERE id IN ({ids}) AND lease_owner <> '{owner}'"
                )
                > 0
            ),
            poll=0.02,
        )
        claimed = time.time()
        wait_until(
            lambda: (
                schema.scalar(
                    f"SELECT count(*) FROM generations WHERE run_id IN ({ids}) "
                    f"AND recorded_at > {since}"
                )
                > 0
            )
        )
        taken = float(
            schema.scalar(
                f"SELECT min(recorded_at) FROM generations WHERE run_id IN ({ids}) "
                f"AND recorded_at > {since}"
            )
        )
        return claimed - since, taken - since
    finally:
        for proc in procs:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGCONT)
                proc.send_signal(signal.SIGTERM)
            proc.communicate()
        schema.drop()


def wait_until(condition: Callable[[], bool], timeout: float = 120.0, poll: float = 0.05) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise SystemExit("timed out: the drivers did not get there")
        time.sleep(poll)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        job = Path(tmp) / "queue.toml"
        job.write_text(JOB.format(generations=400))
        if "--takeover-only" not in sys.argv:
            one = throughput(job, 1)
            four = throughput(job, 4)
            print(
                f"16 runs x 400 generations on Postgres: 1 driver {one:.1f} s, "
                f"4 drivers {four:.1f} s"
            )
            print(f"4 drivers against 1: {one / four:.2f}x (2 cores: at most about 2x)")
        long_job = Path(tmp) / "long.toml"
        long_job.write_text(JOB.format(generations=5000))
        for how, what in (
            ("kill", "dead driver (SIGKILL, same host), from the kill"),
            ("stop", "hung driver (SIGSTOP, lease 5 s), from its lease expiry"),
        ):
            claim, first = takeover(long_job, how)
            print(f"{what}: claimed {claim:.2f} s, first new generation {first:.2f} s")
        print(
            "(a driver with room looks for claimable runs every 5 s or half lease, here 2.5 s; "
            "the first generation then waits for the survivor's segments in flight to be written)"
        )


if __name__ == "__main__":
    main()
