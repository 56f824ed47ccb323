"""``dashboard``: serve the live report of a run database on a local web page."""

from __future__ import annotations

from typing import Annotated

import typer

from evoplat._shell import shell_quote
from evoplat.cli._common import DbOption, cli_errors, err, fail, open_db, out


@cli_errors
def dashboard(
    db: DbOption = None,
    host: Annotated[
        str,
        typer.Option(
            "--host",
            metavar="ADDRESS",
            help="The address to listen on. Any other than loopback needs the access token.",
        ),
    ] = "127.0.0.1",
    port: Annotated[
        int, typer.Option("--port", metavar="PORT", min=0, max=65535, help="0: any free port.")
    ] = 8765,
    token: Annotated[
        str | None,
        typer.Option(
            "--token",
            metavar="TOKEN",
            envvar="EVOPLAT_DASHBOARD_TOKEN",
            help="The access token (default on a non-loopback address: a new random one, "
            "printed; on loopback: none, unless given).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Serve the experiments of a database as a live web page: progress, the report's views,
    and each run's generations, fronts, best genome and ancestry. New generations appear
    while drivers write; the database is only read.

    Stop it with Ctrl-C.

    Examples:

      evoplat dashboard

      evoplat dashboard --db results.db --port 8800
    """
    import socket

    import uvicorn

    from evoplat.dashboard import (
        Watched,
        cookie_name,
        create_app,
        is_loopback,
        new_token,
        served_names,
    )
    from evoplat.store import resolve_url, sqlite_path

    if token is not None and len(token) < 8:
        raise fail("--token: give at least 8 characters")
    if token is None and not is_loopback(host):
        token = new_token()
    store = Watched(
        lambda: open_db(db, initialize=False, read_only=True), sqlite_path(resolve_url(db))
    )
    try:
        try:
            listener = socket.create_server((host, port), family=_family(host))
        except OSError as exc:
            raise fail(
                f"--host {host} --port {port}: cannot listen there ({exc.strerror})"
            ) from None
        address = listener.getsockname()
        # On loopback only the names of this machine reach it (no DNS rebinding); elsewhere
        # every request needs the token, which a page of another site does not have.
        hosts = served_names(address[0]) if is_loopback(host) else None
        app = create_app(store, token=token, hosts=hosts, cookie=cookie_name(address[1]))
        shown = f"[{address[0]}]" if ":" in address[0] else address[0]
        link = f"http://{shown}:{address[1]}/" + (f"?token={token}" if token else "")
        out.print(f"dashboard of {store.url} at {shell_quote(link)}", markup=False)
        out.print("(read-only; Ctrl-C stops it)", markup=False)
        config = uvicorn.Config(app, log_level="warning", lifespan="off", access_log=False)
        server = uvicorn.Server(config)
        try:
            server.run(sockets=[listener])
        except KeyboardInterrupt:
            err.print("stopped", markup=False)
    finally:
        store.close()


def _family(host: str) -> int:
    import socket

    return socket.AF_INET6 if ":" in host else socket.AF_INET
