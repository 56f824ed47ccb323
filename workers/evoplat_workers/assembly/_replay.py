"""A replay of one assembly simulation as a self-contained plotly page (``evoplat replay``).

Two steps, as everywhere in evoplat's plotting: :func:`replay_data` turns a
``simulate_trace`` into plain arrays (the frames to draw and the fitness components over time),
:func:`replay_figures` draws them, and :func:`page_html` joins both figures into one HTML page
with plotly.js embedded, so it opens offline; :func:`replay_page` does all three.

The page shows, top to bottom:

* the recorded metrics of the genome (what the run stored) beside the replayed ones (this
  simulation's final components, and the controller's connections), compared exactly, with one
  sentence saying whether all are equal (evaluation is deterministic: they must be);
* the scaffolding coefficients alpha of the genome's lineage, if the run's algorithm keeps
  lineages, and the F_S they give with the replayed components;
* the controller: the genome's JSON form;
* the 3-D animation (drawn by ``_replay_scene``, whose docstring lists what it shows): the
  state at the start of every ``EVERY``-th control step, in a view box that holds the parts
  and the robots near them;
* E_p and the fitness components over time: "the value if the run ended here". After step t,
  F_P from E_p(t + 1) (or min E_p so far for ``f_p_form = "best"``), gated by the running
  v_max; F_L and F_X as the running means the simulator keeps; F_A the robots welded so far;
  F_F from the fuel used so far; F_C from the running v_max. Their last values are the
  evaluation's components.

Every text put into the page is escaped with ``html.escape``.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from evoplat_workers.assembly._coefficients import COMPONENTS, scaffolded_fitness
from evoplat_workers.assembly._ctrnn import Controller
from evoplat_workers.assembly._fitness import (
    coherence,
    fuel_left,
    positioning,
    speed_gate,
)
from evoplat_workers.assembly._genome import connection_count, to_json
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._replay_scene import DIGITS, scene_figure
from evoplat_workers.assembly._sensors import light_positions
from evoplat_workers.assembly._world import (
    PART_LENGTH,
    PART_RADIUS,
    light_offsets,
    rotation_matrices,
)

__all__ = [
    "EVERY",
    "VIEW_RADIUS",
    "ReplayData",
    "controller_block",
    "lineage_table",
    "metrics_table",
    "page_html",
    "replay_data",
    "replay_figures",
    "replay_page",
    "replayed_metrics",
]

EVERY = 5
"""Draw every 5th control step (and the last state): 209 frames for 1040 steps."""

VIEW_RADIUS = 30.0
"""A robot farther than this from both parts' centres (at that moment) is left out of the
view's ranges: one that flies off (zero gravity, a stuck thruster) leaves the view rather than
shrinking the assembly to a dot, and its tether ends at a marker on the view's edge."""

_PART_MARGIN = PART_LENGTH / 2 + PART_RADIUS
"""Room around a part's centre in the view: more than its reach (sqrt(5^2 + 2.5^2) = 5.6)."""
_ROBOT_MARGIN = 2.0
"""Room around a robot's centre in the view (its radius is 0.25)."""
_EQUAL_SENTENCE = "The replay reproduces the recorded metrics exactly."


@dataclass(frozen=True)
class ReplayData:
    """What a replay page draws, as plain arrays.

    Attributes:
        steps: control steps simulated (T).
        dt: the control time step.
        frames: the state indices drawn (0, every, 2 every, ..., T).
        part_position: (F, 2, 3) part centres at each frame.
        part_axis: (F, 2, 3) unit axes of the parts (their flat faces' normal).
        part_rotation: (F, 2, 3, 3) part rotation matrices.
        lights: (F, 2, 3, 3) light positions (part, colour, xyz).
        robot_position: (F, 6, 3).
        tether_on: (F, 3) whether each pair's tether pulls in the step starting at the frame.
        welded: (F, 6, 2) the welds after that step's adhesion (robot, part).
        times: (T + 1,) time of every state, 0 .. T dt.
        ep: (T + 1,) E_p of every state.
        components: name -> (T,) the components' running values after each step.
        final: the evaluation's components (what ``evaluate_batch`` returns, minus connections).
        bounds: (3, 2) the view's axis ranges (rounded outwards to the page's 0.001): both
            parts all run long, and every robot while it is within ``VIEW_RADIUS`` of a part,
            with a margin.
        every: every how many control steps a frame is drawn.
    """

    steps: int
    dt: float
    frames: np.ndarray
    part_position: np.ndarray
    part_axis: np.ndarray
    part_rotation: np.ndarray
    lights: np.ndarray
    robot_position: np.ndarray
    tether_on: np.ndarray
    welded: np.ndarray
    times: np.ndarray
    ep: np.ndarray
    components: dict[str, np.ndarray]
    final: dict[str, float]
    bounds: np.ndarray
    every: int = EVERY


def replay_data(
    trace: dict[str, np.ndarray], options: SimOptions, every: int = EVERY
) -> ReplayData:
    """The frames and time series of a ``simulate_trace`` result."""
    steps = int(trace["tether_on"].shape[0])
    every = max(1, every)
    frames = np.unique(np.append(np.arange(0, steps + 1, every), steps))
    action = np.minimum(frames, steps - 1)  # the step that starts at the frame (the last: T - 1)
    rot = rotation_matrices(trace["part_orientation"][frames])
    # A PyBullet cylinder's axis is its local z.
    axis = rot[..., :, 2]
    part_pos = trace["part_position"][frames]
    lights = light_positions(part_pos, rot, light_offsets())  # as the robots' sensors see them
    welded = np.asarray(trace["welded"], dtype=bool)
    ep = np.asarray(trace["ep"], dtype=np.float64)
    return ReplayData(
        steps=steps,
        dt=options.dt,
        frames=frames,
        part_position=part_pos,
        part_axis=axis,
        part_rotation=rot,
        lights=lights,
        robot_position=trace["robot_position"][frames],
        tether_on=np.asarray(trace["tether_on"], dtype=bool)[action],
        welded=welded[action],
        times=np.arange(steps + 1) * options.dt,
        ep=ep,
        components=_components(trace, options, steps),
        final={k: float(v) for k, v in trace.items() if np.ndim(v) == 0},
        bounds=_view_bounds(trace["part_position"], trace["robot_position"]),
        every=every,
    )


def _components(
    trace: dict[str, np.ndarray], options: SimOptions, steps: int
) -> dict[str, np.ndarray]:
    """Each component's running value after every step (the value if the run ended there)."""
    ep = np.asarray(trace["ep"], dtype=np.float64)
    f_p_ungated = positioning(ep[0], ep[1:], np.minimum.accumulate(ep)[1:], options.f_p_form)
    used = np.asarray(trace["fuel_used"], dtype=np.float64)
    welded = np.asarray(trace["welded"], dtype=bool)
    components = {"f_p_ungated": f_p_ungated}
    running = {name: _per_step(trace, f"{name}_t", steps) for name in ("v_max", "f_l", "f_x")}
    v_run = running["v_max"]
    if v_run is not None:
        components["f_p"] = np.where(speed_gate(v_run), f_p_ungated, 0.0)
        components["f_c"] = coherence(v_run)
        components["v_max"] = v_run
    for name in ("f_l", "f_x"):
        values = running[name]
        if values is not None:
            components[name] = values
    components["f_a"] = (
        np.logical_or.accumulate(welded.any(axis=2), axis=0).sum(axis=1).astype(np.float64)
    )
    components["f_f"] = fuel_left(used, options.f_f_form).sum(axis=1)
    return components


def _view_bounds(parts: np.ndarray, robots: np.ndarray) -> np.ndarray:
    """(3, 2) axis ranges holding both parts (T + 1, 2, 3) all run long and every robot
    (T + 1, 6, 3) while it is within VIEW_RADIUS of a part's centre, with margins; rounded
    outwards to the page's precision, so that a point clipped to them stays inside when it
    is rounded."""
    distance = np.linalg.norm(robots[:, :, None, :] - parts[:, None, :, :], axis=3).min(axis=2)
    near = robots[distance <= VIEW_RADIUS]  # (n, 3)
    flat = parts.reshape(-1, 3)
    low = flat.min(axis=0) - _PART_MARGIN
    high = flat.max(axis=0) + _PART_MARGIN
    if len(near):
        low = np.minimum(low, near.min(axis=0) - _ROBOT_MARGIN)
        high = np.maximum(high, near.max(axis=0) + _ROBOT_MARGIN)
    scale = 10.0**DIGITS
    return np.stack([np.floor(low * scale) / scale, np.ceil(high * scale) / scale], axis=1)


def _per_step(trace: dict[str, np.ndarray], name: str, steps: int) -> np.ndarray | None:
    """The trace's per-step values under ``name`` (``v_max_t``, ...), or ``None`` if it has
    none of that length."""
    values = np.asarray(trace.get(name), dtype=np.float64)
    return values if values.shape == (steps,) else None


def replay_figures(data: ReplayData, title: str) -> tuple[Any, Any]:
    """The 3-D animation and the components over time (two plotly figures)."""
    return scene_figure(data, title), _components_figure(data)


def _components_figure(data: ReplayData) -> Any:
    """E_p, and the fitness components the run would have if it ended at each step."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    lines = make_subplots(
        rows=2,
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.08,
        subplot_titles=("positioning error E_p", "fitness components if the run ended here"),
    )
    lines.add_trace(
        go.Scatter(x=np.round(data.times, 6), y=data.ep, name="E_p", mode="lines"), row=1, col=1
    )
    after = np.round(data.times[1:], 6)
    for name, values in data.components.items():
        lines.add_trace(go.Scatter(x=after, y=values, name=name, mode="lines"), row=2, col=1)
    lines.update_xaxes(title_text="time (s)", row=2, col=1)
    lines.update_layout(height=720, title="E_p and fitness components over time")
    return lines


# -- the page -------------------------------------------------------------------------------


def replayed_metrics(data: ReplayData, controller: Controller) -> dict[str, float]:
    """The replay's metrics, as ``evaluate_batch`` gives them: the simulation's final
    components and the controller's connections."""
    return {**data.final, "connections": float(connection_count(controller))}


def _same(recorded: float, replayed: float) -> bool:
    """Exactly equal (a NaN is the same as a NaN: the evaluation gave the same nothing)."""
    return recorded == replayed or (math.isnan(recorded) and math.isnan(replayed))


def _number(value: float | None) -> str:
    """A value at full (repr) precision, or a dash."""
    return "&ndash;" if value is None else html.escape(repr(float(value)))


def metrics_table(recorded: Mapping[str, float] | None, replayed: Mapping[str, float]) -> str:
    """The recorded metrics beside the replayed ones (compared with ==), and one sentence
    saying whether all are equal or which are not."""
    recorded = dict(recorded or {})
    names = [*replayed, *(n for n in recorded if n not in replayed)]
    rows, differ, unrecorded, unreplayed = [], [], [], []
    for name in names:
        old, new = recorded.get(name), replayed.get(name)
        if old is not None and new is not None and _same(old, new):
            verdict = "equal"
        elif old is not None and new is not None:
            differ.append(name)
            verdict = f"differs (replayed - recorded = {new - old!r})"
        elif old is None:
            unrecorded.append(name)
            verdict = "not recorded"
        else:
            unreplayed.append(name)
            verdict = "not replayed"
        css = "" if verdict == "equal" else ' class="differs"'
        rows.append(
            f"<tr><td>{html.escape(name)}</td><td>{_number(old)}</td><td>{_number(new)}</td>"
            f"<td{css}>{html.escape(verdict)}</td></tr>"
        )
    if not recorded:
        sentence = "No recorded metrics were given, so the replayed ones stand alone."
    elif not (differ or unrecorded or unreplayed):
        sentence = _EQUAL_SENTENCE
    else:
        verb = "differs" if len(differ) == 1 else "differ"
        parts = [f"{', '.join(differ)} {verb}" if differ else ""]
        parts.append(f"not recorded: {', '.join(unrecorded)}" if unrecorded else "")
        parts.append(f"not replayed: {', '.join(unreplayed)}" if unreplayed else "")
        sentence = "The replay does not reproduce the recorded metrics: "
        sentence += "; ".join(p for p in parts if p) + "."
    head = "<tr><th>metric</th><th>recorded</th><th>replayed</th><th>equal</th></tr>"
    return (
        "<h2>Recorded and replayed metrics</h2>\n"
        f'<p class="verdict">{html.escape(sentence)}</p>\n'
        f'<table class="values">\n<thead>{head}</thead>\n<tbody>\n'
        + "\n".join(rows)
        + "\n</tbody>\n</table>\n"
    )


def lineage_table(lineage: Mapping[str, Any] | None, replayed: Mapping[str, float]) -> str:
    """The scaffolding coefficients alpha of the genome's lineage (and the F_S they give with
    the replayed components), or a sentence saying that the run keeps no lineages."""
    head = "<h2>Scaffolding coefficients</h2>\n"
    if lineage is None:
        return (
            head + "<p>This run's algorithm keeps no lineages, so the genome has no "
            "scaffolding coefficients alpha.</p>\n"
        )
    about = html.escape(_lineage_sentence(lineage))
    alpha = lineage.get("coefficients")
    if not isinstance(alpha, list | tuple) or not alpha:
        return f"{head}<p>{about} The run records no scaffolding coefficients for it.</p>\n"
    weighs = COMPONENTS if len(alpha) == len(COMPONENTS) else ("",) * len(alpha)
    rows = "\n".join(
        f"<tr><td>alpha_{i}</td><td>{html.escape(w)}</td><td>{_number(a)}</td></tr>"
        for i, (a, w) in enumerate(zip(alpha, weighs, strict=True))
    )
    formula = "F_S = f_p_ungated + " + " + ".join(
        f"alpha_{i} {name}" for i, name in enumerate(COMPONENTS)
    )
    try:
        fs = f" With the replayed components, {formula} = {scaffolded_fitness(replayed, alpha)!r}."
    except (KeyError, TypeError, ValueError):  # not five finite numbers >= 0
        fs = ""
    return (
        f"{head}<p>{about}{html.escape(fs)}</p>\n"
        '<table class="values">\n<thead><tr><th>coefficient</th><th>weighs</th>'
        f"<th>value</th></tr></thead>\n<tbody>\n{rows}\n</tbody>\n</table>\n"
    )


def _lineage_sentence(lineage: Mapping[str, Any]) -> str:
    """E.g. "The genome belongs to lineage 3 (born in generation 2; coefficients-mutated from
    lineage 1; not ended)."."""
    said = []
    if lineage.get("born_generation") is not None:
        said.append(f"born in generation {lineage['born_generation']}")
    origin = lineage.get("origin")
    if origin:
        parent = lineage.get("parent_lineage_id")
        said.append(f"{origin}" + ("" if parent is None else f" from lineage {parent}"))
    ended = lineage.get("ended_generation")
    if "ended_generation" in lineage:
        said.append("not ended" if ended is None else f"ended in generation {ended}")
    name = f"The genome belongs to lineage {lineage.get('lineage_id', '?')}"
    return name + (f" ({'; '.join(said)})." if said else ".")


def _json_text(value: Any, indent: str = "") -> str:
    """JSON with one key per line and each list of plain values (a connection, tau, ...) on
    one line; numbers at full precision."""
    inner = indent + "  "
    if isinstance(value, Mapping) and value:
        items = [f"{inner}{json.dumps(str(k))}: {_json_text(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    nested = isinstance(value, list | tuple) and any(
        isinstance(v, Mapping | list | tuple) for v in value
    )
    if nested:
        return "[\n" + ",\n".join(inner + _json_text(v, inner) for v in value) + f"\n{indent}]"
    return json.dumps(value)


def controller_block(genome_json: Mapping[str, Any]) -> str:
    """The genome's JSON form, folded: readable, and as the one line ``evoplat evaluate``
    reads."""
    line = json.dumps(genome_json, separators=(",", ":"))
    return (
        "<h2>Controller</h2>\n<details>\n<summary>The genome's JSON form (the CTRNN copied "
        "onto every robot)</summary>\n"
        f"<pre>{html.escape(_json_text(genome_json))}</pre>\n"
        "<p>As one line, for <code>evoplat evaluate assembly</code> (with the run's family "
        "parameters as <code>--set</code>):</p>\n"
        f'<pre class="line">{html.escape(line)}</pre>\n</details>\n'
    )


_STYLE = (
    "body{font-family:sans-serif;margin:1em}"
    "table.values{border-collapse:collapse;margin-bottom:1em}"
    "table.values th,table.values td{padding:0.15em 1em 0.15em 0;text-align:left}"
    "table.values td:nth-child(2),table.values td:nth-child(3){font-family:monospace}"
    "table.values thead{border-bottom:1px solid #999}"
    ".differs{color:#b00000;font-weight:bold}"
    ".verdict{font-weight:bold}"
    "pre{background:#f4f4f4;padding:0.5em;overflow-x:auto}"
    "pre.line{white-space:pre-wrap;word-break:break-all}"
)


def page_html(
    data: ReplayData,
    title: str,
    replayed: Mapping[str, float],
    genome_json: Mapping[str, Any],
    *,
    recorded: Mapping[str, float] | None = None,
    lineage: Mapping[str, Any] | None = None,
) -> str:
    """The whole page (plotly.js embedded once) around the figures of ``data``."""
    fig, lines = replay_figures(data, title)
    animation: str = fig.to_html(full_html=False, include_plotlyjs=True, auto_play=False)
    series: str = lines.to_html(full_html=False, include_plotlyjs=False)
    missing = [n for n in ("f_p", "f_c", "v_max", "f_l", "f_x") if n not in data.components]
    note = (
        f"<p>Not drawn over time: {html.escape(', '.join(missing))} (the simulator's trace "
        "holds only their final values, in the table above).</p>\n"
        if missing
        else ""
    )
    intro = (
        f"{data.steps} control steps of {data.dt:g} s, drawn every {data.every} steps. "
        "Spheres: robots, coloured by the light colour their pair senses (diamonds: welded). "
        "Grey cylinders: the parts (part 1 darker), with their red, green and blue light "
        "sources. A robot farther than "
        f"{VIEW_RADIUS:g} from both parts is outside the view: its tether ends at an open "
        "circle on the view's edge, labelled with the robot."
    )
    return (
        '<!DOCTYPE html>\n<html>\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
        f"<h1>{html.escape(title)}</h1>\n"
        + metrics_table(recorded, replayed)
        + lineage_table(lineage, replayed)
        + controller_block(genome_json)
        + f"<h2>The simulation</h2>\n<p>{html.escape(intro)}</p>\n"
        + animation
        + "\n"
        + note
        + series
        + "\n</body>\n</html>\n"
    )


def replay_page(
    controller: Controller,
    options: SimOptions,
    title: str,
    every: int = EVERY,
    *,
    recorded: Mapping[str, float] | None = None,
    lineage: Mapping[str, Any] | None = None,
    genome_json: Mapping[str, Any] | None = None,
) -> str:
    """A self-contained HTML page (plotly.js embedded) replaying ``controller``'s simulation.

    Args:
        controller: the genome to simulate.
        options: the run's simulator options.
        title: the page's heading.
        every: draw every ``every``-th control step.
        recorded: the metrics the run recorded, shown beside the replayed ones.
        lineage: the genome's lineage as the run recorded it (``coefficients`` and the
            lineages table's columns), or ``None`` if the run keeps no lineages.
        genome_json: the genome's JSON form (default: the assembly codec's).
    """
    from evoplat_workers.assembly._simulate import simulate_trace

    data = replay_data(simulate_trace(controller, options), options, every)
    return page_html(
        data,
        title,
        replayed_metrics(data, controller),
        to_json(controller) if genome_json is None else genome_json,
        recorded=recorded,
        lineage=lineage,
    )
