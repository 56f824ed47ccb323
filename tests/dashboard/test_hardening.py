"""The dashboard's edges (issue 22): the Host header a page of another site sends (DNS
rebinding), the token cookie of two dashboards on two ports, experiments of many runs (a
version of constant size, runs and the report's views by page), a database file replaced
under a running dashboard, and ids that are no ids. Real servers (``evoplat dashboard``) asked
over HTTP on loopback, except where the ASGI middleware alone is checked."""

from __future__ import annotations

import asyncio
import http.client
import http.cookiejar
import json
import os
import re
import urllib.error
import urllib.request
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from conftest import write_job
from console_script import cli
from sample_jobs import arrowbot_job
from served import Served, serve, stop


def submit(db: str, tmp_path: Path, name: str, replicates: int = 2) -> None:
    """Queue an experiment of ``replicates`` runs (never worked: a queue is enough here)."""
    job = write_job(
        tmp_path,
        arrowbot_job(name, seed=3, replicates=replicates, generations=4, population=6),
        f"{name}.toml",
    )
    done = cli("submit", str(job), "--db", db)
    assert done.code == 0, done


def ask(served: Served, path: str, host: str | None = None) -> tuple[int, str]:
    """GET ``path`` with the Host header ``host`` (default: the address it printed)."""
    address = served.base.removeprefix("http://")
    name, _, port = address.rpartition(":")
    connection = http.client.HTTPConnection(name.strip("[]"), int(port), timeout=60)
    try:
        connection.request("GET", path, headers={"Host": host or address})
        response = connection.getresponse()
        return response.status, response.read().decode()
    finally:
        connection.close()


@pytest.fixture
def queued(db_url: str, tmp_path: Path) -> str:
    submit(db_url, tmp_path, "edges")
    return db_url


@pytest.fixture
def dashboard(queued: str, evoplat_bin: str) -> Iterator[Served]:
    served = serve(evoplat_bin, "--db", queued)
    yield served
    stop(served)


# -- 6: DNS rebinding ---------------------------------------------------------------------


@pytest.mark.slow
def test_a_foreign_host_name_gets_403_and_nothing_else(dashboard: Served) -> None:
    """A page of rebind.attacker.example whose name resolves to 127.0.0.1 sends its own name
    as the Host: 403 in one line, for every path (a missing one too: the check comes before
    any routing or reading), while the loopback names, with any port, are answered."""
    port = dashboard.base.rpartition(":")[2]
    for host in (
        f"rebind.attacker.example:{port}",
        "rebind.attacker.example",
        f"127.0.0.1.nip.io:{port}",
    ):
        for path in ("/", "/api/runs/1", "/api/experiments", "/experiments/1/sections", "/nowhere"):
            status, body = ask(dashboard, path, host)
            assert status == 403 and body.count("\n") == 1, (host, path, status, body)
            assert body.startswith("403: "), body
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LocalHost:{port}", "localhost:9000"):
        status, body = ask(dashboard, "/api/experiments", host)
        assert status == 200 and json.loads(body)[0]["name"] == "edges", (host, status, body)


def test_host_names_taken_and_refused() -> None:
    """HostAllowed as an ASGI app, for a dashboard on 127.0.0.1 and one on ::1."""
    from evoplat.dashboard import HostAllowed, served_names

    async def app(scope: dict[str, object], receive: object, send: object) -> None:
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    def status(address: str, *hosts: bytes) -> object:
        sent: list[dict[str, object]] = []

        async def send(message: dict[str, object]) -> None:
            sent.append(message)

        async def receive() -> dict[str, object]:
            return {"type": "http.request"}

        scope = {"type": "http", "headers": [(b"host", h) for h in hosts]}
        asyncio.run(HostAllowed(app, served_names(address))(scope, receive, send))
        return sent[0]["status"]

    taken = [b"127.0.0.1:8765", b"localhost:8765", b"localhost", b"[::1]:8765", b"[::1]"]
    for host in [*taken, b"LOCALHOST:1", b"[0:0:0:0:0:0:0:1]:8765", b"127.0.0.1:80"]:
        assert status("127.0.0.1", host) == 200, host
    assert status("127.0.0.5", b"127.0.0.5:8765") == 200
    assert status("::1", b"[::1]:8765") == 200
    refused = [
        b"rebind.attacker.example:8765",
        b"localhost.:8765",
        b"localhost.attacker.example",
        b"127.0.0.1.attacker.example:8765",
        b"127.0.0.2:8765",
        b"localhost:8765:1",
        b"localhost:x",
        b"localhost:\xb2",
        b"[::1",
        b"[::1]x",
        b"[::2]:8765",
        b"",
    ]
    for host in refused:
        assert status("127.0.0.1", host) == 403, host
    assert status("127.0.0.1") == 403  # no Host at all
    assert status("127.0.0.1", b"localhost:1", b"evil.example:1") == 403  # two of them


# -- 7: the token cookie of two dashboards --------------------------------------------------


@pytest.mark.slow
def test_two_dashboards_on_two_ports_keep_their_own_cookies(queued: str, evoplat_bin: str) -> None:
    """One browser (a cookie jar) opens the printed address of a dashboard, then of another on
    another port of the same host: both still let it in, by their own HttpOnly, SameSite=Strict
    cookie (one cookie name for both: the second overwrote the first, 401)."""
    first = serve(evoplat_bin, "--db", queued, "--token", "first-token-1234")
    try:
        second = serve(evoplat_bin, "--db", queued, "--token", "second-token-5678")
        try:
            jar = http.cookiejar.CookieJar()
            browser = urllib.request.build_opener(urllib.request.HTTPCookieProcessor(jar))

            def status(url: str) -> int:
                try:
                    with browser.open(url, timeout=60) as response:
                        return int(response.status)
                except urllib.error.HTTPError as exc:
                    return exc.code

            with browser.open(first.link, timeout=60) as response:
                cookie = response.headers["set-cookie"]
            assert status(second.link) == 200
            for served in (first, second, first):
                assert status(served.base + "/api/experiments") == 200, served.base
            assert len(jar) == 2
            port = first.base.rpartition(":")[2]
            assert re.fullmatch(
                rf"evoplat-token-{port}=first-token-1234; Path=/; HttpOnly; SameSite=Strict",
                cookie,
            ), cookie
            assert status(first.base + "/api/experiments?token=second-token-5678") == 401
        finally:
            stop(second)
    finally:
        stop(first)


# -- 8: many runs -----------------------------------------------------------------------------


@pytest.mark.slow
def test_the_version_is_small_and_runs_come_by_page(tmp_path: Path, evoplat_bin: str) -> None:
    """With 20,000 runs the version polled every 2 s is as long as with 2 (it was every run's
    id and status: 938 KB for 50,000), and it changes when a run does; the runs and the
    report's views come 500 runs at a time, with links to the next page."""
    db = f"sqlite:///{tmp_path / 'runs.db'}"
    submit(db, tmp_path, "small")  # runs 1 and 2
    submit(db, tmp_path, "big", replicates=20_000)  # runs 3 to 20,002
    served = serve(evoplat_bin, "--db", db)
    try:
        small_status, small = served.get("/api/experiments/1/version")
        big_status, big = served.get("/api/experiments/2/version")
        assert small_status == big_status == 200
        assert len(big) == len(small) < 100, (small, big)
        assert small != big

        (_, listed) = served.json("/api/experiments")  # type: ignore[misc]
        assert listed["runs"] == 20_000 and listed["statuses"] == {"queued": 20_000}
        assert listed["generations_total"] == 20_000 * 5 and listed["family"] == "arrowbot"

        request = urllib.request.Request(served.base + "/api/experiments/2/runs")
        with urllib.request.urlopen(request, timeout=60) as response:
            runs = json.loads(response.read())
            assert response.headers["x-total-count"] == "20000"
            assert response.headers["link"] == '</api/experiments/2/runs?page=2>; rel="next"'
        assert [r["id"] for r in runs] == list(range(3, 503))
        last = served.json("/api/experiments/2/runs?page=40")
        assert isinstance(last, list) and [r["id"] for r in last] == list(range(19503, 20003))
        for page in ("0", "41", "x", "%C2%B2", "1" * 5000):
            status, body = served.get(f"/api/experiments/2/runs?page={page}")
            assert status == 404 and body.count("\n") == 1, (page, body)

        status, page_one = served.get("/experiments/2")
        assert status == 200 and 'href="/experiments/2?page=2" rel="next"' in page_one
        status, sections = served.get("/experiments/2/sections?page=2")
        assert status == 200, sections[:300]
        assert "of runs 503 to 1002 only (page 2 of 40; the experiment has 20,000 runs)" in sections
        assert "500 queued" in sections and "20000 queued" not in sections, sections[:2000]
        status, sections = served.get("/experiments/1/sections")
        assert status == 200 and "page-note" not in sections and "2 queued" in sections
    finally:
        stop(served)
    assert served.process.stderr is not None
    assert served.process.stderr.read() == ""


def test_the_totals_the_database_counts_are_the_runs(db_url: str, tmp_path: Path) -> None:
    """The store's totals per status and its pages of runs, read by SQL, agree with what the
    contract computes from every run (both backends), and they change as the runs do."""
    from evoplat.store import StoreReader, open_store

    submit(db_url, tmp_path, "other")
    submit(db_url, tmp_path, "totals", replicates=7)
    store = open_store(db_url)
    try:
        with store.snapshot() as reader:
            exp = reader.experiment("totals").id
            totals = reader.run_totals(exp)
            assert totals == StoreReader.run_totals(reader, exp)
            assert [(t.status, t.runs) for t in totals] == [("queued", 7)]
            every = reader.runs(exp)
            assert reader.run_page(exp, 0, 5) == every[:5]
            assert reader.run_page(exp, 5, 5) == every[5:]
            assert reader.run_page(exp, 7, 5) == []
            assert reader.run_totals(2**63) == [] and reader.run_page(2**63, 0, 5) == []
        owner = "test-owner"
        (claimed,) = store.claim_runs(owner, limit=1, lease_seconds=60.0, experiment_id=exp)
        with store.snapshot() as reader:
            after = reader.run_totals(exp)
            assert after == StoreReader.run_totals(reader, exp) and after != totals
            assert [(t.status, t.runs) for t in after] == [("queued", 6), ("running", 1)]
        assert claimed.experiment_id == exp
    finally:
        store.close()


# -- 9: a database file replaced under the dashboard ------------------------------------------


@pytest.mark.slow
def test_a_replaced_database_file_is_read_anew(tmp_path: Path, evoplat_bin: str) -> None:
    """``mv new.db runs.db`` under a running dashboard whose pool holds connections to the old
    file: every later answer is the new file's (they were the old file's, on the pooled
    connections); a file that is no database gets 503 in one line until a database is back."""
    path, new, junk = tmp_path / "runs.db", tmp_path / "new.db", tmp_path / "junk.db"
    submit(f"sqlite:///{path}", tmp_path, "before")
    submit(f"sqlite:///{new}", tmp_path, "after-one")
    submit(f"sqlite:///{new}", tmp_path, "after-two")
    junk.write_bytes(b"not a database\n" * 100)
    served = serve(evoplat_bin, "--db", str(path))

    def names() -> list[str]:
        listed = served.json("/api/experiments")
        assert isinstance(listed, list)
        return [e["name"] for e in listed]

    def many(n: int) -> list[list[str]]:
        with ThreadPoolExecutor(8) as pool:
            return list(pool.map(lambda _: names(), range(n)))

    try:
        assert many(16) == [["before"]] * 16  # (several pooled connections now)
        os.replace(new, path)
        assert [names() for _ in range(8)] + many(24) == [["after-one", "after-two"]] * 32
        assert served.get("/experiments/2")[0] == 200
        os.replace(junk, path)
        for _ in range(3):
            status, body = served.get("/api/experiments")
            assert status == 503 and body.count("\n") == 1 and "replaced" in body, body
        submit(f"sqlite:///{tmp_path / 'back.db'}", tmp_path, "back")
        os.replace(tmp_path / "back.db", path)
        assert many(8) == [["back"]] * 8
    finally:
        stop(served)


# -- 10: ids that are no ids ------------------------------------------------------------------


@pytest.mark.slow
def test_every_bad_id_is_a_404(dashboard: Served, queued: str) -> None:
    """Ids in paths are ASCII digits that fit a 64-bit row id: ``²`` (which Python calls a
    digit, and int() refuses: a 500), Arabic-Indic digits, 2**63 and a number of 5,000 digits
    (more than int() converts) are each a 404 in one line on both backends."""
    bad = ["%C2%B2", "%D9%A3", str(2**63), "1" * 5000, "-1", "1.0", "0x1", "%201"]
    templates = [
        "/experiments/{}",
        "/experiments/{}/sections",
        "/runs/{}",
        "/api/experiments/{}/version",
        "/api/experiments/{}/runs",
        "/api/runs/{}",
        "/api/runs/1/generations/{}",
        "/api/runs/{}/generations/0",
        "/runs/1/genomes/{}/replay",
    ]
    for template in templates:
        for value in bad:
            path = template.format(value)
            status, body = ask(dashboard, path)
            assert status == 404 and body.count("\n") == 1, (path, status, body[:300])
    pages = (
        "/experiments/1?page=%C2%B2",
        "/experiments/1?page=0",
        "/experiments/1/sections?page=2",
    )
    for path in pages:
        status, body = ask(dashboard, path)
        assert status == 404 and body.count("\n") == 1, (path, status, body[:300])
    if queued.startswith("sqlite"):  # (Postgres: ids above 2**31 are issue 22's item 11)
        assert ask(dashboard, f"/api/runs/{2**63 - 1}")[0] == 404
