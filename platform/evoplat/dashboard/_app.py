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
from evoplat.dashboard import _data, _pages
from evoplat.dashboard._access import ASGIApp, TokenRequired
from evoplat.errors import EvoplatError, NotFoundError
from evoplat.store import Store


@functools.cache
def _plotly_js() -> str:
    from plotly.offline import get_plotlyjs

    script: str = get_plotlyjs()
    return script


def _int(request: Request, name: str) -> int:
    text = request.path_params[name]
    if not text.isdigit():
        raise NotFoundError(f"no {name.replace('_', ' ')} {text!r}")
    return int(text)


Handler = Callable[[Request], Response]


def _answering(handler: Handler) -> Handler:
    """Errors as one line: 404 for something that is not there, 500 for the rest."""

    @functools.wraps(handler)
    def wrapped(request: Request) -> Response:
        try:
            return handler(request)
        except NotFoundError as exc:
            return PlainTextResponse(f"404: {exc}\n", status_code=404)
        except EvoplatError as exc:
            return PlainTextResponse(f"500: {exc}\n", status_code=500)

    return wrapped


def create_app(store: Store, *, token: str | None = None) -> ASGIApp:
    """The dashboard over ``store`` (opened read-only by the caller). With ``token``, every
    request must carry it (see :class:`~evoplat.dashboard._access.TokenRequired`)."""

    def sections(experiment_id: int) -> str:
        return "".join(report_sections(read_report(store, experiment_id, url=store.url)))

    @_answering
    def home(request: Request) -> Response:
        return HTMLResponse(_pages.experiments_page(store.url))

    @_answering
    def experiment(request: Request) -> Response:
        experiment_id = _int(request, "experiment_id")
        name = store.experiment(experiment_id).name
        return HTMLResponse(_pages.experiment_page(experiment_id, name))

    @_answering
    def experiment_sections(request: Request) -> Response:
        return HTMLResponse(sections(_int(request, "experiment_id")))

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
        store.experiment(experiment_id)
        return JSONResponse(_data.runs_of(store, experiment_id))

    @_answering
    def api_run(request: Request) -> Response:
        return JSONResponse(_data.run(store, _int(request, "run_id")))

    @_answering
    def api_generation(request: Request) -> Response:
        data = _data.generation(store, _int(request, "run_id"), _int(request, "generation"))
        return JSONResponse(data)

    @_answering
    def replay(request: Request) -> Response:
        run_id, genome_id = _int(request, "run_id"), _int(request, "genome_id")
        with store.snapshot() as reader:
            run = reader.run(run_id)
            record = reader.genomes(run_id, [genome_id])[0]
            lineage = genome_lineage(reader, run_id, record.lineage_id)
        page = replay_page(run, record, lineage, store.url)
        if page is None:
            raise NotFoundError(f"run {run_id}'s family has no replay")
        return HTMLResponse(page)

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
        app = TokenRequired(app, token)
    return app
