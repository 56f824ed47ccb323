"""A replay of one assembly simulation as a self-contained plotly page (``evoplat replay``).

Two steps, as everywhere in evoplat's plotting: :func:`replay_data` turns a
``simulate_trace`` into plain arrays (the frames to draw and the fitness components over time),
:func:`replay_figures` draws them, and :func:`replay_page` joins both figures into one HTML
page with plotly.js embedded, so it opens offline.

What the 3-D animation shows at a frame (the state at the start of a control step):

* the two parts as translucent cylinders, with their three light sources (colour k = 0, 1, 2 in
  red, green, blue);
* the six robots as spheres in their pair's colour (pair i senses light colour i); a welded
  robot is drawn as a diamond;
* each pair's tether: a solid line in the pair's colour while it pulls (both tether outputs
  > 0 in the step that starts here), a thin dashed grey line while it is off;
* each weld as a thick black line from the robot to the nearest point of its part's axis.

The components over time are "the value if the run ended here": after step t, F_P from
E_p(t + 1) (or min E_p so far for ``f_p_form = "best"``), gated by the running v_max; F_L and F_X
as the running means the simulator keeps; F_A the robots welded so far; F_F from the fuel used
so far; F_C from the running v_max. Their last values are the evaluation's components.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from evoplat_workers.assembly._ctrnn import Controller
from evoplat_workers.assembly._fitness import (
    PAIR_OF_ROBOT,
    coherence,
    fuel_left,
    positioning,
    speed_gate,
)
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._sensors import light_positions
from evoplat_workers.assembly._world import (
    PART_LENGTH,
    PART_RADIUS,
    light_offsets,
    rotation_matrices,
)

__all__ = ["ReplayData", "replay_data", "replay_figures", "replay_page"]

EVERY = 5
"""Draw every 5th control step (and the last state): 209 frames for 1040 steps."""

VIEW_RADIUS = 30.0
"""Robots farther than this from the parts' mean position are left out of the view's ranges."""

_RING = 24  # segments of a cylinder's rim
_PAIR_COLOURS = ("#d62728", "#2ca02c", "#1f77b4")  # light colour k = 0, 1, 2
_PAIRS = ((0, 1), (2, 3), (4, 5))
_DIGITS = 3  # coordinates are rounded to 0.001 in the page: it keeps the file small


@dataclass(frozen=True)
class ReplayData:
    """What a replay page draws, as plain arrays.

    Attributes:
        steps: control steps simulated (T).
        dt: the control time step.
        frames: the state indices drawn (0, EVERY, 2 EVERY, ..., T).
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
        bounds: (3, 2) axis ranges that hold the whole run.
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


def replay_data(
    trace: dict[str, np.ndarray], options: SimOptions, every: int = EVERY
) -> ReplayData:
    """The frames and time series of a ``simulate_trace`` result."""
    steps = int(trace["tether_on"].shape[0])
    frames = np.unique(np.append(np.arange(0, steps + 1, max(1, every)), steps))
    action = np.minimum(frames, steps - 1)  # the step that starts at the frame (the last: T - 1)
    rot = rotation_matrices(trace["part_orientation"][frames])
    # A PyBullet cylinder's axis is its local z.
    axis = rot[..., :, 2]
    part_pos = trace["part_position"][frames]
    lights = light_positions(part_pos, rot, light_offsets())  # as the robots' sensors see them
    robot_pos = trace["robot_position"][frames]

    ep = np.asarray(trace["ep"], dtype=np.float64)
    f_p_ungated = positioning(ep[0], ep[1:], np.minimum.accumulate(ep)[1:], options.f_p_form)
    used = np.asarray(trace["fuel_used"], dtype=np.float64)
    fuel = fuel_left(used, options.f_f_form)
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
    components["f_f"] = fuel.sum(axis=1)
    final = {k: float(v) for k, v in trace.items() if np.ndim(v) == 0}
    # The view holds the parts all run long and the robots while they stay near the work: a
    # robot that flies off (zero gravity, a stuck thruster) leaves the view rather than
    # shrinking the assembly to a dot. (Zoom out to follow it.)
    parts = trace["part_position"].reshape(-1, 3)
    robots = trace["robot_position"].reshape(-1, 3)
    centre = parts.mean(axis=0)
    near = robots[np.linalg.norm(robots - centre, axis=1) <= VIEW_RADIUS]
    everything = np.concatenate([parts, near])
    margin = PART_LENGTH / 2 + PART_RADIUS
    bounds = np.stack([everything.min(axis=0) - margin, everything.max(axis=0) + margin], 1)
    return ReplayData(
        steps=steps,
        dt=options.dt,
        frames=frames,
        part_position=part_pos,
        part_axis=axis,
        part_rotation=rot,
        lights=lights,
        robot_position=robot_pos,
        tether_on=np.asarray(trace["tether_on"], dtype=bool)[action],
        welded=welded[action],
        times=np.arange(steps + 1) * options.dt,
        ep=ep,
        components=components,
        final=final,
        bounds=bounds,
    )


def _per_step(trace: dict[str, np.ndarray], name: str, steps: int) -> np.ndarray | None:
    """The trace's per-step values under ``name`` (``v_max_t``, ...), or ``None`` if it has
    none of that length."""
    values = np.asarray(trace.get(name), dtype=np.float64)
    return values if values.shape == (steps,) else None


# -- drawing --------------------------------------------------------------------------------


def _cylinder_mesh(centre: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, list[list[int]]]:
    """Vertices (2 R + 2, 3) and triangles (i, j, k lists) of a closed cylinder."""
    angles = np.linspace(0.0, 2 * math.pi, _RING, endpoint=False)
    ring = np.stack(
        [PART_RADIUS * np.cos(angles), PART_RADIUS * np.sin(angles), np.zeros(_RING)], 1
    )
    half = np.array([0.0, 0.0, PART_LENGTH / 2])
    local = np.concatenate([ring - half, ring + half, [-half, half]])
    vertices = centre + local @ rot.T
    i: list[int] = []
    j: list[int] = []
    k: list[int] = []
    bottom, top = 2 * _RING, 2 * _RING + 1  # the caps' centres
    for a in range(_RING):
        b = (a + 1) % _RING
        for tri in ((a, b, _RING + a), (b, _RING + b, _RING + a), (a, b, bottom)):
            i.append(tri[0])
            j.append(tri[1])
            k.append(tri[2])
        i.append(_RING + a)
        j.append(_RING + b)
        k.append(top)
    return vertices, [i, j, k]


def _xyz(points: np.ndarray) -> dict[str, list[float | None]]:
    """Scatter3d coordinates; a NaN row breaks a line (it becomes None in the page)."""
    out: dict[str, list[float | None]] = {}
    for d, name in enumerate("xyz"):
        out[name] = [None if math.isnan(v) else round(float(v), _DIGITS) for v in points[:, d]]
    return out


def _segments(pairs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Points of separate line segments, NaN-separated (a NaN point when there are none, so
    that the trace stays in the figure)."""
    rows: list[np.ndarray] = []
    for a, b in pairs:
        rows += [a, b, np.full(3, np.nan)]
    return np.array(rows) if rows else np.full((1, 3), np.nan)


def _frame_traces(data: ReplayData, f: int) -> list[dict[str, Any]]:
    """The traces of frame ``f``, in the figure's trace order."""
    traces: list[dict[str, Any]] = []
    for p in range(2):
        vertices, _ = _cylinder_mesh(data.part_position[f, p], data.part_rotation[f, p])
        traces.append({"type": "mesh3d", **_xyz(vertices)})
    traces.append({"type": "scatter3d", **_xyz(data.lights[f].reshape(-1, 3))})
    robots = data.robot_position[f]
    welded_robot = data.welded[f].any(axis=1)
    traces.append(
        {
            "type": "scatter3d",
            **_xyz(robots),
            "marker": {
                "symbol": ["diamond" if w else "circle" for w in welded_robot],
                "size": 7,
                "color": [_PAIR_COLOURS[PAIR_OF_ROBOT[r]] for r in range(6)],
                "line": {"color": "black", "width": 1},
            },
        }
    )
    for on in (True, False):
        pts = _segments(
            [
                (robots[a], robots[b])
                for i, (a, b) in enumerate(_PAIRS)
                if data.tether_on[f, i] == on
            ]
        )
        traces.append({"type": "scatter3d", **_xyz(pts)})
    welds = []
    for r in range(6):
        for p in range(2):
            if data.welded[f, r, p]:
                centre, axis = data.part_position[f, p], data.part_axis[f, p]
                t = float(
                    np.clip(np.dot(robots[r] - centre, axis), -PART_LENGTH / 2, PART_LENGTH / 2)
                )
                welds.append((robots[r], centre + t * axis))
    traces.append({"type": "scatter3d", **_xyz(_segments(welds))})
    return traces


def replay_figures(data: ReplayData, title: str) -> tuple[Any, Any]:
    """The 3-D animation and the components over time (two plotly figures)."""
    return _scene_figure(data, title), _components_figure(data)


def _scene_figure(data: ReplayData, title: str) -> Any:
    """The parts, lights, robots, tethers and welds, one animation frame per recorded step."""
    import plotly.graph_objects as go

    fig = go.Figure()
    first = _frame_traces(data, 0)
    _, triangles = _cylinder_mesh(data.part_position[0, 0], data.part_rotation[0, 0])
    for p in range(2):
        fig.add_trace(
            go.Mesh3d(
                **{k: first[p][k] for k in "xyz"},
                i=triangles[0],
                j=triangles[1],
                k=triangles[2],
                color="#9e9e9e",
                opacity=0.45,
                flatshading=True,
                name=f"part {p + 1}",
                showlegend=True,
                hoverinfo="name",
            )
        )
    fig.add_trace(
        go.Scatter3d(
            **{k: first[2][k] for k in "xyz"},
            mode="markers",
            marker={"size": 4, "color": [c for _ in range(2) for c in _PAIR_COLOURS]},
            name="light sources",
            text=[f"part {p + 1}, colour {k}" for p in range(2) for k in range(3)],
            hoverinfo="text",
        )
    )
    fig.add_trace(
        go.Scatter3d(
            **{k: first[3][k] for k in "xyz"},
            mode="markers",
            marker=first[3]["marker"],
            name="robots (diamond: welded)",
            text=[f"robot {r}, pair {PAIR_OF_ROBOT[r]}" for r in range(6)],
            hoverinfo="text",
        )
    )
    fig.add_trace(
        go.Scatter3d(
            **{k: first[4][k] for k in "xyz"},
            mode="lines",
            line={"color": "#ff7f0e", "width": 6},
            name="tether on",
            hoverinfo="name",
        )
    )
    fig.add_trace(
        go.Scatter3d(
            **{k: first[5][k] for k in "xyz"},
            mode="lines",
            line={"color": "#9e9e9e", "width": 2, "dash": "dash"},
            name="tether off",
            hoverinfo="name",
        )
    )
    fig.add_trace(
        go.Scatter3d(
            **{k: first[6][k] for k in "xyz"},
            mode="lines",
            line={"color": "black", "width": 8},
            name="weld",
            hoverinfo="name",
        )
    )
    frames = []
    for f, state in enumerate(data.frames.tolist()):
        traces = _frame_traces(data, f)
        # Only coordinates (and the robots' symbols) change; styles stay the figure's.
        for tr in traces:
            if tr is not traces[3]:
                tr.pop("marker", None)
        frames.append(go.Frame(data=traces, name=str(state), traces=list(range(len(traces)))))
    fig.frames = frames
    _scene_layout(fig, data, title)
    return fig


def _scene_layout(fig: Any, data: ReplayData, title: str) -> None:
    """Axes in the world's proportions, a fixed camera, play and pause, a time slider."""
    spans = np.ptp(data.bounds, axis=1)
    play = {"frame": {"duration": 60, "redraw": True}, "fromcurrent": True, "mode": "immediate"}
    still = {"frame": {"duration": 0, "redraw": True}, "mode": "immediate"}
    fig.update_layout(
        title=title,
        height=720,
        uirevision="replay",
        scene={
            **{
                f"{axis}axis": {"range": data.bounds[d].tolist(), "title": axis}
                for d, axis in enumerate("xyz")
            },
            "aspectmode": "manual",
            "aspectratio": {axis: float(spans[d] / spans.max()) for d, axis in enumerate("xyz")},
            "camera": {"eye": {"x": 0.0, "y": -1.6, "z": 0.9}},
        },
        updatemenus=[
            {
                "type": "buttons",
                "direction": "left",
                "x": 0.0,
                "y": 0.0,
                "xanchor": "left",
                "yanchor": "top",
                "pad": {"t": 40},
                "buttons": [
                    {"label": "play", "method": "animate", "args": [None, play]},
                    {
                        "label": "pause",
                        "method": "animate",
                        "args": [[None], {**still, "transition": {"duration": 0}}],
                    },
                ],
            }
        ],
        sliders=[
            {
                "x": 0.12,
                "len": 0.88,
                "y": 0.0,
                "pad": {"t": 30},
                "currentvalue": {"prefix": "t = ", "suffix": " s"},
                "steps": [
                    {
                        "label": f"{state * data.dt:.2f}",
                        "method": "animate",
                        "args": [[str(state)], {**still, "transition": {"duration": 0}}],
                    }
                    for state in data.frames.tolist()
                ],
            }
        ],
    )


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


def replay_page(controller: Controller, options: SimOptions, title: str, every: int = EVERY) -> str:
    """A self-contained HTML page (plotly.js embedded) replaying ``controller``'s simulation."""
    from evoplat_workers.assembly._simulate import simulate_trace

    data = replay_data(simulate_trace(controller, options), options, every)
    fig, lines = replay_figures(data, title)
    animation: str = fig.to_html(full_html=False, include_plotlyjs=True, auto_play=False)
    series: str = lines.to_html(full_html=False, include_plotlyjs=False)
    missing = [n for n in ("f_p", "f_c", "v_max", "f_l", "f_x") if n not in data.components]
    note = (
        f"<p>Not drawn over time: {', '.join(missing)} (the simulator's trace holds only "
        "their final values, in the table below).</p>\n"
        if missing
        else ""
    )
    rows = "".join(
        f"<tr><td>{html.escape(k)}</td><td>{v:.10g}</td></tr>" for k, v in data.final.items()
    )
    return (
        '<!DOCTYPE html>\n<html>\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n"
        "<style>body{font-family:sans-serif;margin:1em}td{padding:0 1em 0 0}</style>\n"
        "</head>\n<body>\n"
        f"<h1>{html.escape(title)}</h1>\n"
        f"<p>{data.steps} control steps of {options.dt:g} s; every {max(1, every)}th step is "
        "drawn. Spheres: robots, coloured by the light colour their pair senses (diamonds: "
        "welded). Grey cylinders: the parts, with their light sources.</p>\n"
        + animation
        + "\n"
        + note
        + series
        + f"\n<h2>Components of this simulation</h2>\n<table>{rows}</table>\n</body>\n</html>\n"
    )
