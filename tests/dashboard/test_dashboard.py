"""``evoplat dashboard`` served by the real command (uvicorn), asked over HTTP on loopback: its
JSON against the recorded rows, its errors, read-only use, and the token on a non-loopback
address (a network namespace of the test's own)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from conftest import write_job
from console_script import evoplat_command
from dbdump import query
from sample_jobs import assembly_job
from served import JOB, Served, serve, stop
from unprivileged import launcher, other_user


@pytest.fixture
def database(db_url: str, tmp_path: Path, evoplat_bin: str) -> str:
    job = write_job(tmp_path, JOB)
    done = subprocess.run(
        [evoplat_bin, "run", str(job), "--inline", "-q", "--db", db_url],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return db_url


@pytest.fixture
def dashboard(database: str, evoplat_bin: str) -> Iterator[Served]:
    served = serve(evoplat_bin, "--db", database)
    yield served
    stop(served)


@pytest.mark.slow
def test_the_json_is_what_was_recorded(dashboard: Served, database: str) -> None:
    (exp,) = dashboard.json("/api/experiments")
    assert exp["name"] == "dash" and exp["runs"] == 4 and exp["statuses"] == {"finished": 4}
    assert exp["generations_recorded"] == exp["generations_total"] == 4 * 7
    runs = dashboard.json(f"/api/experiments/{exp['id']}/runs")
    assert isinstance(runs, list) and len(runs) == 4
    run_id = runs[0]["id"]
    info = dashboard.json(f"/api/runs/{run_id}")
    assert isinstance(info, dict)
    recorded = query(
        database,
        f"SELECT generation, summary FROM generations WHERE run_id = {run_id} ORDER BY generation",
    )
    assert [h["best_error"] for h in info["history"]] == [
        json.loads(s)["best_error"] for _, s in recorded
    ]
    generation = dashboard.json(f"/api/runs/{run_id}/generations/3")
    assert isinstance(generation, dict)
    (population, front) = query(
        database,
        f"SELECT population, front FROM generations WHERE run_id = {run_id} AND generation = 3",
    )[0]
    assert [m["genome_id"] for m in generation["members"]] == json.loads(population)
    assert [m["genome_id"] for m in generation["members"] if m["front"]] == sorted(
        json.loads(front), key=json.loads(population).index
    )
    ancestry = generation["ancestry"]
    assert (
        ancestry[0]["operator"].startswith("init")
        and ancestry[-1]["genome_id"] == generation["best"]["genome_id"]
    )


@pytest.mark.slow
def test_pages_and_errors(dashboard: Served) -> None:
    for path in ("/", "/experiments/1", "/runs/1", "/static/plotly.js"):
        status, body = dashboard.get(path)
        assert status == 200, (path, body[:200])
    status, body = dashboard.get("/experiments/1/sections")
    assert body.count("<section id=") >= 8 and "family.p_morphology = 0.2" in body
    for path in ("/runs/999", "/experiments/x", "/api/runs/1/generations/99", "/api/runs/99"):
        status, body = dashboard.get(path)
        assert status == 404 and body.count("\n") == 1, (path, body)


@pytest.mark.slow
def test_it_serves_a_database_it_may_not_write(tmp_path: Path, evoplat_bin: str) -> None:
    """Read-only: a SQLite file (mode 444, in a folder of mode 555) that the dashboard's user
    may not write - as root, the dashboard runs as the user ``nobody`` - is served, and the
    folder stays file for file, byte for byte, as it was."""
    prefix = other_user()
    base = Path(tempfile.mkdtemp(prefix="evoplat-dashboard-read-only-"))
    base.chmod(0o755)  # pytest's tmp_path is private to this user
    folder, home = base / "results", base / "home"
    folder.mkdir()
    home.mkdir()
    home.chmod(0o777)
    db = folder / "runs.db"
    try:
        job = write_job(tmp_path, JOB)
        done = subprocess.run(
            [evoplat_bin, "run", str(job), "--inline", "-q", "--db", str(db)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, done.stderr
        db.chmod(0o444)
        folder.chmod(0o555)
        before = {p.name: p.read_bytes() for p in folder.iterdir()}
        assert list(before) == ["runs.db"]
        # The dashboard's user may indeed neither write the file nor add one beside it.
        tries = subprocess.run(
            [*prefix, sys.executable, "-c", CANNOT_WRITE, str(db)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert tries.returncode == 0 and tries.stdout.split() == ["refused", "refused"], (
            tries.stdout + tries.stderr
        )
        program = launcher(base / "evoplat-as-reader", evoplat_command(prefix), home)
        served = serve(str(program), "--db", str(db))
        try:
            (listed,) = served.json("/api/experiments")  # type: ignore[misc]
            assert listed["name"] == "dash"
            assert served.get(f"/experiments/{listed['id']}")[0] == 200
            assert served.get("/api/runs/1/generations/2")[0] == 200
        finally:
            stop(served)
        assert served.process.stderr is not None
        said = served.process.stderr.read()
        assert said.count("is read as an immutable file") == 1, said
        assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    finally:
        for path in (folder, db):
            if path.exists():
                path.chmod(0o755)
        shutil.rmtree(base, ignore_errors=True)


CANNOT_WRITE = """
import os, sys
db = sys.argv[1]
for attempt in (lambda: open(db, "r+b"), lambda: open(db + "-probe", "xb")):
    try:
        attempt().close()
        print("written")
    except PermissionError:
        print("refused")
"""
"""Prints, for the file given and for a new file beside it, whether this user may write it."""


def _netns_possible() -> bool:
    return shutil.which("ip") is not None and os.geteuid() == 0


@pytest.mark.slow
def test_a_non_loopback_address_needs_the_token(database: str, evoplat_bin: str) -> None:
    """The dashboard listens on an address of a veth pair this test makes; a client in the
    test's own network namespace gets 401 without the printed token and 200 with it."""
    assert _netns_possible(), "this test makes a network namespace: it needs root and iproute2"
    tag = os.getpid() % 200 + 20
    ns, here, there = f"evoplat-dash-{os.getpid()}", f"evd{os.getpid()}a", f"evd{os.getpid()}b"
    host, client = f"10.231.{tag}.1", f"10.231.{tag}.2"

    def ip(*args: str) -> None:
        subprocess.run(["ip", *args], check=True, capture_output=True, text=True)

    served = None
    try:
        ip("netns", "add", ns)
        ip("link", "add", here, "type", "veth", "peer", "name", there)
        ip("link", "set", there, "netns", ns)
        ip("addr", "add", f"{host}/30", "dev", here)
        ip("link", "set", here, "up")
        ip("netns", "exec", ns, "ip", "addr", "add", f"{client}/30", "dev", there)
        ip("netns", "exec", ns, "ip", "link", "set", there, "up")
        ip("netns", "exec", ns, "ip", "link", "set", "lo", "up")
        served = serve(evoplat_bin, "--db", database, "--host", host)
        token = served.link.split("token=")[1]
        assert len(token) >= 20
        probe = (
            "import sys, urllib.request, urllib.error\n"
            "req = urllib.request.Request(sys.argv[1])\n"
            "if len(sys.argv) > 2: req.add_header('Authorization', 'Bearer ' + sys.argv[2])\n"
            "try:\n"
            "    print(urllib.request.urlopen(req, timeout=20).status)\n"
            "except urllib.error.HTTPError as e:\n"
            "    print(e.code)\n"
        )
        for path, args, expected in [
            ("/", [], "401"),
            ("/api/experiments", [], "401"),
            ("/static/plotly.js", [], "401"),
            ("/api/experiments?token=wrong", [], "401"),
            ("/api/experiments", [token], "200"),
            (f"/?token={token}", [], "200"),
        ]:
            done = subprocess.run(
                ["ip", "netns", "exec", ns, sys.executable, "-c", probe, served.base + path, *args],
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert done.stdout.strip() == expected, (path, done.stdout, done.stderr)
    finally:
        if served is not None:
            stop(served)
        subprocess.run(["ip", "link", "del", here], capture_output=True)
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_loopback_needs_no_token_but_takes_one() -> None:
    from evoplat.dashboard import is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("10.0.0.1") and not is_loopback("::")


def test_the_token_is_taken_from_query_cookie_or_header() -> None:
    """TokenRequired as an ASGI app: 401 without the token; with it from ``?token=`` (which
    sets the cookie), the cookie, or ``Authorization: Bearer``, the request passes."""
    import asyncio

    from evoplat.dashboard import TokenRequired

    async def app(scope: dict[str, object], receive: object, send: object) -> None:
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    guarded = TokenRequired(app, "s3cret-token")

    def ask(
        query: bytes = b"", headers: list[tuple[bytes, bytes]] | None = None
    ) -> list[dict[str, object]]:
        sent: list[dict[str, object]] = []

        async def send(message: dict[str, object]) -> None:
            sent.append(message)

        async def receive() -> dict[str, object]:
            return {"type": "http.request"}

        scope = {"type": "http", "query_string": query, "headers": headers or []}
        asyncio.run(guarded(scope, receive, send))
        return sent

    assert ask()[0]["status"] == 401
    assert ask(b"token=wrong")[0]["status"] == 401
    assert ask(headers=[(b"cookie", b"a=b; evoplat_dashboard_token=nope")])[0]["status"] == 401
    passed = ask(b"token=s3cret-token")
    assert passed[0]["status"] == 200
    assert (
        b"set-cookie",
        b"evoplat_dashboard_token=s3cret-token; Path=/; HttpOnly; SameSite=Strict",
    ) in passed[0]["headers"]
    assert (
        ask(headers=[(b"cookie", b"a=b; evoplat_dashboard_token=s3cret-token")])[0]["status"] == 200
    )
    assert ask(headers=[(b"authorization", b"Bearer s3cret-token")])[0]["status"] == 200


ASSEMBLY_JOB = assembly_job("tiny-assembly", generations=1)


@pytest.mark.slow
def test_the_run_page_links_to_the_replay(tmp_path: Path, evoplat_bin: str) -> None:
    """An assembly run's best genome is replayed by the dashboard on request: the page says
    the replayed metrics equal the recorded ones. An Arrowbot run has no replay (404)."""
    db = f"sqlite:///{tmp_path / 'runs.db'}"
    job = write_job(tmp_path, ASSEMBLY_JOB)
    command = [evoplat_bin, "run", str(job), "--inline", "-q", "--db", db, "--set"]
    done = subprocess.run([*command, "family.steps=20"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    arrowbot = write_job(tmp_path, JOB, "arrowbot.toml")
    done = subprocess.run(
        [evoplat_bin, "run", str(arrowbot), "--inline", "-q", "--db", db],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    served = serve(evoplat_bin, "--db", db)
    try:
        generation = served.json("/api/runs/1/generations/1")
        assert isinstance(generation, dict) and generation["best"]["replay"] is True
        best = generation["best"]["genome_id"]
        status, page = served.get(f"/runs/1/genomes/{best}/replay")
        assert status == 200, page[:300]
        assert "The replay reproduces the recorded metrics exactly." in page
        status, body = served.get("/runs/2/genomes/0/replay")
        assert status == 404 and "has no replay" in body
    finally:
        stop(served)
