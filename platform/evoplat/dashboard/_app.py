"""The dashboard as an ASGI app (Starlette): pages, their JSON, and plotly.js, all from one
read-only store."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Route

from evoplat.analysis import genome_lineage, read_report, replay_page, report_sections
from evoplat.dashboard import _data, _pages, _replays
from evoplat.dashboard._access import COOKIE, ASGIApp, HostAllowed, TokenRequired
from evoplat.dashboard._source import DatabaseReplacedError, Watched
from evoplat.errors import EvoplatError, NotFoundError
from evoplat.store import MAX_ROW_ID, Store


@functools.cache
def _plotly_js() -> str:
    from plotly.offline import get_plotlyjs

    script: str = get_plotlyjs()
    return script


MAX_ID = MAX_ROW_ID
"""The largest id a row can have (a signed 64-bit integer): a larger one names nothing."""


def _number(text: str) -> int | None:
    """``text`` as a row id or page number: ASCII digits (not ``²`` or ``٣``, which Python
    also calls digits) no larger than :data:`MAX_ID`; else ``None``."""
    if not (text.isascii() and text.isdigit()) or len(text) > len(str(MAX_ID)):
        return None
    value = int(text)
    return value if value <= MAX_ID else None


def _shown(text: str) -> str:
    return repr(text if len(text) <= 30 else text[:30] + "...")


def _int(request: Request, name: str) -> int:
    text = request.path_params[name]
    value = _number(text)
    if value is None:
        raise NotFoundError(f"no {name.replace('_', ' ')} {_shown(text)}")
    return value


def _page(request: Request, pages: int) -> int:
    """The ``?page=`` asked for (1 without one): 404 for a page that is not there."""
    text = request.query_params.get("page", "1")
    page = _number(text)
    if page is None or not 1 <= page <= pages:
        raise NotFoundError(f"no page {_shown(text)} (pages 1 to {pages})")
    return page


Handler = Callable[[Request], Response]


def create_app(
    source: Store | Watched,
    *,
    token: str | None = None,
    hosts: frozenset[str] | None = None,
    cookie: str = COOKIE,
) -> ASGIApp:
    """The dashboard over the store ``source`` (opened read-only by the caller; a
    :class:`~evoplat.dashboard._source.Watched` store is opened again when its file is
    replaced). With ``hosts``, only requests whose Host header names one of them are answered
    (see :class:`~evoplat.dashboard._access.HostAllowed`); with ``token``, every request must
    carry it (see :class:`~evoplat.dashboard._access.TokenRequired`), in the cookie named
    ``cookie`` once it was given in the address."""
    watched = source if isinstance(source, Watched) else Watched.fixed(source)
    # The handlers below read the store of the request being answered from this variable:
    # _answering sets it, and Watched.use replaces the store only while no request is
    # answered, so every request in flight sees the same one.
    store: Store

    def _answering(handler: Handler) -> Handler:
        """Errors as one line: 404 for something that is not there, 503 while a replaced
        database file cannot be opened, 500 for the rest."""

        @functools.wraps(handler)
        def wrapped(request: Request) -> Response:
            nonlocal store
            try:
                with watched.use() as using:
                    store = using
                    return handler(request)
            except NotFoundError as exc:
                return PlainTextResponse(f"404: {exc}\n", status_code=404)
            except DatabaseReplacedError as exc:
                return PlainTextResponse(f"503: {exc}\n", status_code=503)
            except EvoplatError as exc:
                return PlainTextResponse(f"500: {exc}\n", status_code=500)

        return wrapped

    def sections(experiment_id: int, page: int, total: int) -> str:
        """The report's views: of every run, or of one page of them when there are more (a
        report reads each run's rows: 36 s for 50,000 queued runs here, 0.5 s for a page)."""
        if total <= _data.RUNS_PER_PAGE:
            data = read_report(store, experiment_id, url=store.url)
            return "".join(report_sections(data))
        runs, total = _data.page_of_runs(store, experiment_id, page)
        ids = [r.id for r in runs]
        data = read_report(store, experiment_id, url=store.url, run_ids=ids)
        note = _pages.page_note(ids[0], ids[-1], total, page, _data.pages(total))
        return note + "".join(report_sections(data))

    def pages_of(experiment_id: int) -> tuple[int, int]:
        """(runs, pages) of an experiment; 404 for one that is not there."""
        runs = sum(store.experiment(experiment_id).run_counts.values())
        return runs, _data.pages(runs)

    @_answering
    def home(request: Request) -> Response:
        return HTMLResponse(_pages.experiments_page(store.url))

    @_answering
    def experiment(request: Request) -> Response:
        experiment_id = _int(request, "experiment_id")
        name = store.experiment(experiment_id).name
        _, pages = pages_of(experiment_id)
        page = _page(request, pages)
        return HTMLResponse(_pages.experiment_page(experiment_id, name, page, pages))

    @_answering
    def experiment_sections(request: Request) -> Response:
        experiment_id = _int(request, "experiment_id")
        total, pages = pages_of(experiment_id)
        return HTMLResponse(sections(experiment_id, _page(request, pages), total))

    @_answering
    def run(request: Request) -> Response:
        run_id = _int(request, "run_id")
        store.run(run_id)  # 404 for a run that is not there
        return HTMLResponse(_pages.run_page(run_id))

    @_answering
    def api_experiments(request: Request) -> Response:
        return JSONResponse(_data.experiments(store))

    @_answering
    def api_version(request: Request) -> Response:
        experiment_id = _int(request, "experiment_id")
        store.experiment(experiment_id)
        return JSONResponse({"version": _data.version(store, experiment_id)})

    @_answering
    def api_runs(request: Request) -> Response:
        experiment_id = _int(request, "experiment_id")
        _, pages = pages_of(experiment_id)
        page = _page(request, pages)
        runs, total = _data.runs_of(store, experiment_id, page)
        links = [
            f'</api/experiments/{experiment_id}/runs?page={n}>; rel="{rel}"'
            for n, rel in ((page - 1, "prev"), (page + 1, "next"))
            if 1 <= n <= pages
        ]
        headers = {"x-total-count": str(total), "x-page": str(page), "x-pages": str(pages)}
        if links:
            headers["link"] = ", ".join(links)
        return JSONResponse(runs, headers=headers)

    @_answering
    def api_run(request: Request) -> Response:
        return JSONResponse(_data.run(store, _int(request, "run_id")))

    @_answering
    def api_generation(request: Request) -> Response:
        data = _data.generation(store, _int(request, "run_id"), _int(request, "generation"))
        return JSONResponse(data)

    replays = _replays.Replays()

    @_answering
    def replay(request: Request) -> Response:
        run_id, genome_id = _int(request, "run_id"), _int(request, "genome_id")
        with store.snapshot() as reader:
            run = reader.run(run_id)
            record = reader.genomes(run_id, [genome_id])[0]
            lineage = genome_lineage(reader, run_id, record.lineage_id)
        return replays.answer(
            run, record, lineage, lambda: replay_page(run, record, lineage, store.url)
        )

    def plotly_js(request: Request) -> Response:
        return Response(
            _plotly_js(),
            media_type="text/javascript",
            headers={"cache-control": "max-age=86400"},
        )

    routes: list[Any] = [
        Route("/", home),
        Route("/experiments/{experiment_id}", experiment),
        Route("/experiments/{experiment_id}/sections", experiment_sections),
        Route("/runs/{run_id}", run),
        Route("/api/experiments", api_experiments),
        Route("/api/experiments/{experiment_id}/version", api_version),
        Route("/api/experiments/{experiment_id}/runs", api_runs),
        Route("/api/runs/{run_id}", api_run),
        Route("/api/runs/{run_id}/generations/{generation}", api_generation),
        Route("/runs/{run_id}/genomes/{genome_id}/replay", replay),
        Route("/static/plotly.js", plotly_js),
        Route("/favicon.ico", lambda request: Response(status_code=204)),
    ]
    app: ASGIApp = Starlette(routes=routes)
    if token is not None:
        app = TokenRequired(app, token, cookie=cookie)
    if hosts is not None:
        app = HostAllowed(app, hosts)  # outermost: a foreign Host gets nothing else
    return app
