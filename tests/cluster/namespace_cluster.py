"""A cluster of hosts on this machine, started with docker-compose.yml's own commands.

Six hosts (Linux namespaces, see tests/netns_hosts.py), named as compose names its services so
that its commands run unchanged:

- ``postgres``: its own Postgres server (initdb into the host's private /tmp), listening on
  the host's address, with compose's user, password and database;
- ``ray-head``: compose's ray-head command (``ray start --head ... --num-cpus=0``);
- ``worker1``, ``worker2``: compose's ray-worker command (``ray start --address=ray-head:6379``);
- ``driver1``, ``driver2``: compose's driver command, in its two steps: the host joins the
  cluster as a node without CPUs, then ``evoplat work --ray-address auto`` (started by each
  test, with the options the test needs added). The schema is brought up from ``driver1`` with
  compose's migrate command.

Every process of a host runs with compose's environment (``EVOPLAT_DB``, the Ray token). The
cluster is made once per module and rebuilt when a test has broken it (cut a worker off).
The test modules import the fixtures (``cluster_factory``, ``cluster_fixture``,
``shared_folder``, ``namespace_hosts``). Where the hosts cannot be made (not root, no
``ip netns``, no Postgres server binaries), the tests skip with one line saying what is missing.
"""

from __future__ import annotations

import contextlib
import glob
import pwd
import secrets
import shutil
import subprocess
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest

import netns_hosts
from cluster_commands import compose, service_command, shell_steps
from netns_hosts import Host, Network
from waiting import BACKSTOP, log_tail

HOSTS = ("postgres", "ray-head", "worker1", "worker2", "driver1", "driver2")
WORKERS = ("worker1", "worker2")
DRIVERS = ("driver1", "driver2")
DATA = "/tmp/pgdata"  # on the postgres host's private /tmp
TESTS = Path(__file__).resolve().parents[1]


def _postgres_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


def unavailable() -> str | None:
    """Why the cluster cannot be made here, in one line (``None`` when it can)."""
    why = netns_hosts.available()
    if why is None and _postgres_bin() is None:
        why = "the Postgres server binaries (initdb) are not installed"
    if why is None and shutil.which("runuser") is None:
        why = "runuser is not installed (Postgres runs as the postgres user)"
    if why is None:
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            why = "there is no postgres user to run the Postgres server as"
    return why


class Cluster:
    """The running hosts, and what the tests do with them."""

    def __init__(self, net: Network):
        self.net = net
        self.logs = net.shared / "logs"
        self.logs.mkdir()
        self.logs.chmod(0o777)
        env = dict(compose()["x-evoplat"]["environment"])
        # compose takes the token from the environment of whoever starts it; so does this.
        env["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
        self.env = {k: str(v) for k, v in env.items()}
        self.url = self.env["EVOPLAT_DB"]  # compose's URL: user, password, host postgres
        self.broken = False
        self._postgres: subprocess.Popen[str] | None = None
        self.ray: dict[str, subprocess.Popen[str]] = {}  # the `ray start --block` of each host

    def __getitem__(self, name: str) -> Host:
        return self.net[name]

    def log(self, name: str) -> Path:
        return self.logs / f"{name}.log"

    def wait(
        self, what: str, condition: Callable[[], object], seconds: float = BACKSTOP, *,
        processes: Sequence[subprocess.Popen[str]] = (),
    ) -> None:  # fmt: skip
        """Wait until ``condition()`` holds, failing at once (with their logs' last lines) if
        one of ``processes`` exits first: :meth:`Network.wait_for`."""
        self.net.wait_for(what, condition, seconds, processes=processes)

    # -- start-up ---------------------------------------------------------------------------

    def start(self) -> None:
        self._init_postgres()
        self.start_postgres()
        self._start_ray("ray-head", service_command("ray-head"), "the Ray head")
        for name in WORKERS:
            self._start_ray(name, service_command("ray-worker"), f"Ray on {name}")
        join, _ = shell_steps(service_command("driver"))
        for name in DRIVERS:
            self[name].run(join, env=self.env)
        self.wait_for_nodes(len(WORKERS) + len(DRIVERS) + 1)
        self["driver1"].run(service_command("migrate"), env=self.env)

    def _init_postgres(self) -> None:
        db = self["postgres"]
        bindir = _postgres_bin()
        assert bindir is not None
        user = self.env["EVOPLAT_DB"].split("//", 1)[1].split(":", 1)[0]
        password_file = self.net.shared / "pgpass"
        password_file.write_text(self.url.split(":", 2)[2].split("@", 1)[0] + "\n")
        password_file.chmod(0o644)  # a test password, compose's own
        db.run(
            [f"{bindir}/initdb", "-D", DATA, "-U", user, f"--pwfile={password_file}",
             "--auth-local=trust", "--auth-host=scram-sha-256"],
            user="postgres",
        )  # fmt: skip
        with_subnet = f"host all all {self.net.subnet}.0/24 scram-sha-256\n"
        db.run(["sh", "-c", f"echo '{with_subnet.strip()}' >> {DATA}/pg_hba.conf"], user="postgres")
        self._bindir = bindir
        self._user = user

    def start_postgres(self) -> None:
        """Start the Postgres server of the postgres host and wait until it answers."""
        db = self["postgres"]
        self._postgres = db.popen(
            [f"{self._bindir}/postgres", "-D", DATA, "-c", f"listen_addresses={db.address}",
             "-c", "unix_socket_directories=/tmp", "-c", "port=5432"],
            log=self.log("postgres"), user="postgres",
        )  # fmt: skip
        self.wait("the Postgres server to answer", self._postgres_answers,
                  processes=[self._postgres])  # fmt: skip
        if not self._database_exists():
            db.run([f"{self._bindir}/createdb", "-h", "/tmp", "-U", self._user, "evoplat"])

    def _postgres_answers(self) -> bool:
        done = self["postgres"].run(
            [f"{self._bindir}/pg_isready", "-h", "postgres", "-p", "5432"], check=False
        )
        return done.returncode == 0

    def _database_exists(self) -> bool:
        done = self["postgres"].run(
            [f"{self._bindir}/psql", "-h", "/tmp", "-U", self._user, "-d", "postgres", "-tAc",
             "SELECT 1 FROM pg_database WHERE datname = 'evoplat'"],
        )  # fmt: skip
        return done.stdout.strip() == "1"

    def stop_postgres(self) -> None:
        """Stop the Postgres server (a fast shutdown: sessions are ended, commits kept)."""
        self["postgres"].run([f"{self._bindir}/pg_ctl", "-D", DATA, "stop", "-m", "fast"],
                             user="postgres")  # fmt: skip
        assert self._postgres is not None
        self._postgres.wait(timeout=60)

    def _start_ray(self, name: str, argv: list[str], what: str) -> None:
        proc = self[name].popen(argv, log=self.log(name), env=self.env)
        self.ray[name] = proc
        self.wait(f"{what} to start", lambda: "Ray runtime started" in self.log(name).read_text(),
                  processes=[proc])  # fmt: skip

    def wait_for_nodes(self, count: int) -> None:
        """Wait until the head counts ``count`` alive nodes."""
        self.wait(f"{count} Ray nodes", lambda: self.alive_nodes() == count,
                  processes=list(self.ray.values()))  # fmt: skip

    def alive_nodes(self) -> int:
        script = (
            "import ray, logging; ray.init(address='auto', logging_level=logging.ERROR); "
            "print(sum(1 for n in ray.nodes() if n['Alive']))"
        )
        done = self["ray-head"].run([f"{netns_hosts.VENV_BIN}/python", "-c", script],
                                    env=self.env, check=False)  # fmt: skip
        return int(done.stdout.strip() or 0) if done.returncode == 0 else -1

    # -- what tests do ----------------------------------------------------------------------

    def work(
        self, name: str, *options: str, env: dict[str, str] | None = None
    ) -> subprocess.Popen[str]:
        """Start compose's driver command (its second step) on host ``name``, with ``options``
        (and compose's environment with ``env`` added)."""
        _, work = shell_steps(service_command("driver"))
        return self[name].popen(
            [*work, *options], log=self.log(f"work-{name}"), env={**self.env, **(env or {})}
        )

    def evoplat(self, *args: str, host: str = "driver1") -> subprocess.CompletedProcess[str]:
        """Run ``evoplat ARGS`` on a host, with compose's environment."""
        return self[host].run(["evoplat", *args], env=self.env)

    def python(self, code: str, *args: str, host: str = "driver1") -> str:
        """Run Python ``code`` (tests/ on its path) on a host; its standard output."""
        env = {**self.env, "PYTHONPATH": str(TESTS)}
        done = self[host].run([f"{netns_hosts.VENV_BIN}/python", "-c", code, *args], env=env)
        return done.stdout

    @contextlib.contextmanager
    def generation_writes_held(self) -> Iterator[None]:
        """For the length of the block no driver can record a generation, so no run can end:
        a session (on driver1) holds the ``generations`` table in EXCLUSIVE mode, which lets
        reads and claims go on but makes every generation's write wait. What drivers started
        in the block hold is then a state, not a race of their speeds. The writes go on, in
        order, when the block ends. (Runs' rows stay locked by the waiting writes, so their
        heartbeats wait too: drivers started here need a lease longer than the block.)"""
        release = self.net.shared / f"release-{secrets.token_hex(4)}"
        log = self.log(release.name)
        code = (
            "import sys; from pathlib import Path; import sqlalchemy as sa; "
            "from waiting import wait_until\n"
            "with sa.create_engine(sys.argv[1]).connect() as conn:\n"
            "    conn.execute(sa.text('LOCK TABLE generations IN EXCLUSIVE MODE'))\n"
            "    print('generations locked', flush=True)\n"
            "    wait_until(Path(sys.argv[2]).exists, 'the release', 1800)\n"
            "    conn.commit()\n"
            "print('generations released', flush=True)\n"
        )
        locker = self["driver1"].popen(
            [f"{netns_hosts.VENV_BIN}/python", "-c", code, self.url, str(release)],
            log=log, env={**self.env, "PYTHONPATH": str(TESTS)},
        )  # fmt: skip
        self.wait("the generations table to be locked",
                  lambda: "generations locked" in log.read_text(), processes=[locker])  # fmt: skip
        try:
            yield
        finally:
            release.touch()
            self.wait("the lock to be released", lambda: locker.poll() is not None)
            assert locker.returncode == 0, log_tail(log)

    def query(self, sql: str, host: str = "driver1") -> list[list[object]]:
        """Rows of ``sql`` on the cluster's database, asked from ``host``."""
        import json

        code = (
            "import json, sys; from dbdump import query; "
            "print(json.dumps([list(r) for r in query(sys.argv[1], sys.argv[2])]))"
        )
        rows: list[list[object]] = json.loads(self.python(code, self.url, sql, host=host))
        return rows

    def same_results(self, reference: str, experiment: str) -> None:
        """Assert the cluster's database holds what ``reference`` holds for ``experiment``."""
        self.python(
            "import sys; from dbdump import assert_same_results; "
            "assert_same_results(sys.argv[1], sys.argv[2], sys.argv[3])",
            reference, self.url, experiment,
        )  # fmt: skip


@pytest.fixture(name="namespace_hosts")
def namespace_hosts() -> None:
    """Skip, saying why in one line, where namespace hosts cannot be made."""
    why = netns_hosts.available()
    if why:
        pytest.skip(f"no namespace hosts here: {why}")


@pytest.fixture(scope="module", name="_cluster_factory")
def cluster_factory() -> Iterator[dict[str, Cluster | Network | None]]:
    why = unavailable()
    if why:
        pytest.skip(f"no namespace cluster here: {why}")
    held: dict[str, Cluster | Network | None] = {"cluster": None, "net": None}
    try:
        yield held
    finally:
        net = held["net"]
        if isinstance(net, Network):
            net.close()


@pytest.fixture(name="cluster")
def cluster_fixture(
    _cluster_factory: dict[str, Cluster | Network | None], request: pytest.FixtureRequest
) -> Iterator[Cluster]:
    """The running cluster; a new one when the last test broke it or failed (a failed test
    may leave drivers working)."""
    failed_before = request.session.testsfailed
    current = _cluster_factory["cluster"]
    if not isinstance(current, Cluster) or current.broken:
        old = _cluster_factory["net"]
        if isinstance(old, Network):
            old.close()
        net = Network(HOSTS)
        _cluster_factory["net"] = net
        net.__enter__()
        current = Cluster(net)
        _cluster_factory["cluster"] = current
        current.broken = True  # until it has started
        current.start()
        current.broken = False
    yield current
    if request.session.testsfailed > failed_before:
        current.broken = True


@pytest.fixture(name="shared")
def shared_folder(cluster: Cluster) -> Path:
    """A fresh folder every host sees (for job files and reference databases)."""
    folder = Path(cluster.net.shared) / f"t{len(list(cluster.net.shared.iterdir()))}"
    folder.mkdir()
    folder.chmod(0o777)
    return folder
