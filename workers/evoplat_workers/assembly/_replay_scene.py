"""The 3-D animation of a replay page (``_replay`` makes its data and the page around it).

Traces, in the figure's order (:data:`TRACE_NAMES`), each its own legend entry:

* ``part 1``, ``part 2``: the parts as translucent cylinders in two greys;
* one trace per light colour k = 0, 1, 2 (red, green, blue; pair k's robots sense colour k),
  each holding that colour's two light sources, one per part;
* the six robots as spheres in their pair's colour; a welded robot is drawn as a diamond;
* ``tether on``: each pair's tether as a thick orange line while it pulls (both tether outputs
  > 0 in the step that starts at the frame); ``tether off``: a thin dashed grey line;
* the tether ends at the view's edge: a robot outside the view box (plotly does not draw
  what lies outside its axis ranges) would leave its tether ending in empty space, so every
  tether is clipped to the box and an end that was cut gets an open circle labelled
  "robot N outside the view";
* ``weld``: each weld as a thick black line from the robot to the nearest point of its part's
  axis.

Every animation frame updates every trace, in the same order (:func:`frame_traces`).
"""

from __future__ import annotations

import html
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from evoplat_workers.assembly._fitness import PAIR_OF_ROBOT
from evoplat_workers.assembly._world import PAIRS, PART_LENGTH, PART_RADIUS

if TYPE_CHECKING:
    from evoplat_workers.assembly._replay import ReplayData

__all__ = [
    "COLOUR_NAMES",
    "DIGITS",
    "PAIR_COLOURS",
    "PART_COLOURS",
    "TRACE_NAMES",
    "clip_segment",
    "frame_traces",
    "inside",
    "scene_figure",
    "scene_layout",
]

PAIR_COLOURS = ("#d62728", "#2ca02c", "#1f77b4")
"""Light colour k = 0, 1, 2, and the colour of pair k's robots (they sense colour k)."""
COLOUR_NAMES = ("red", "green", "blue")
"""The names of the light colours k = 0, 1, 2."""
PART_COLOURS = ("#6e6e6e", "#b4b4b4")
"""Part 1 a darker grey than part 2."""
DIGITS = 3
"""Coordinates are rounded to 0.001 in the page: it keeps the file small."""

TRACE_NAMES: tuple[str, ...] = (
    "part 1",
    "part 2",
    *(f"{name} lights (colour {k})" for k, name in enumerate(COLOUR_NAMES)),
    "robots (diamond: welded)",
    "tether on",
    "tether off",
    "tether cut at the view's edge",
    "weld",
)
"""The scene's traces, in the figure's (and every frame's) order."""

_RING = 24  # segments of a cylinder's rim
_ROBOTS = 6

Segment = tuple[np.ndarray, np.ndarray]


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
        out[name] = [None if math.isnan(v) else round(float(v), DIGITS) for v in points[:, d]]
    return out


def _segments(pairs: list[Segment]) -> np.ndarray:
    """Points of separate line segments, NaN-separated (a NaN point when there are none, so
    that the trace stays in the figure)."""
    rows: list[np.ndarray] = []
    for a, b in pairs:
        rows += [a, b, np.full(3, np.nan)]
    return np.array(rows) if rows else np.full((1, 3), np.nan)


def inside(point: np.ndarray, box: np.ndarray) -> bool:
    """Whether ``point`` lies in the (3, 2) box of axis ranges (its faces included)."""
    return bool(np.all((box[:, 0] <= point) & (point <= box[:, 1])))


def clip_segment(a: np.ndarray, b: np.ndarray, box: np.ndarray) -> Segment | None:
    """The part of the segment from ``a`` to ``b`` inside the (3, 2) ``box`` (Liang-Barsky),
    or ``None`` if none of it is. An end inside the box is returned unchanged."""
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return None
    d = b - a
    t0, t1 = 0.0, 1.0
    for axis in range(3):
        lo, hi, start, step = float(box[axis, 0]), float(box[axis, 1]), a[axis], d[axis]
        if step == 0.0:
            if not lo <= start <= hi:
                return None
            continue
        ta, tb = (lo - start) / step, (hi - start) / step
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    if t0 > t1:
        return None
    low, high = box[:, 0], box[:, 1]
    first = a if t0 == 0.0 else np.clip(a + t0 * d, low, high)
    last = b if t1 == 1.0 else np.clip(a + t1 * d, low, high)
    return first, last


def _tethers(
    data: ReplayData, f: int
) -> tuple[list[Segment], list[Segment], list[tuple[np.ndarray, int]]]:
    """Frame ``f``'s tethers clipped to the view box: those that pull, those that do not, and
    the ends that were cut (the point on the box and the robot beyond it)."""
    robots = data.robot_position[f]
    drawn: dict[bool, list[Segment]] = {True: [], False: []}
    cut: list[tuple[np.ndarray, int]] = []
    for i, (a, b) in enumerate(PAIRS):
        clipped = clip_segment(robots[a], robots[b], data.bounds)
        if clipped is None:  # the whole tether is outside the view
            continue
        drawn[bool(data.tether_on[f, i])].append(clipped)
        for robot, end in zip((a, b), clipped, strict=True):
            if not inside(robots[robot], data.bounds):
                cut.append((end, robot))
    return drawn[True], drawn[False], cut


def _welds(data: ReplayData, f: int) -> list[Segment]:
    """Each weld of frame ``f``: the robot and the nearest point of its part's axis."""
    robots = data.robot_position[f]
    welds = []
    for r in range(_ROBOTS):
        for p in range(2):
            if data.welded[f, r, p]:
                centre, axis = data.part_position[f, p], data.part_axis[f, p]
                t = float(
                    np.clip(np.dot(robots[r] - centre, axis), -PART_LENGTH / 2, PART_LENGTH / 2)
                )
                welds.append((robots[r], centre + t * axis))
    return welds


def frame_traces(data: ReplayData, f: int) -> list[dict[str, Any]]:
    """What frame ``f`` draws: one dict per trace, in the figure's order (:data:`TRACE_NAMES`),
    with what moves (coordinates; the robots' symbols; the cut ends' labels)."""
    traces: list[dict[str, Any]] = []
    for p in range(2):
        vertices, _ = _cylinder_mesh(data.part_position[f, p], data.part_rotation[f, p])
        traces.append({"type": "mesh3d", **_xyz(vertices)})
    for k in range(3):
        traces.append({"type": "scatter3d", **_xyz(data.lights[f, :, k])})
    welded = data.welded[f].any(axis=1)
    marker = {
        "symbol": ["diamond" if w else "circle" for w in welded],
        "size": 7,
        "color": [PAIR_COLOURS[PAIR_OF_ROBOT[r]] for r in range(_ROBOTS)],
        "line": {"color": "black", "width": 1},
    }
    traces.append({"type": "scatter3d", **_xyz(data.robot_position[f]), "marker": marker})
    on, off, cut = _tethers(data, f)
    traces.append({"type": "scatter3d", **_xyz(_segments(on))})
    traces.append({"type": "scatter3d", **_xyz(_segments(off))})
    ends = np.array([end for end, _ in cut]) if cut else np.full((1, 3), np.nan)
    labels = [f"robot {r} outside the view" for _, r in cut] or [""]
    traces.append({"type": "scatter3d", **_xyz(ends), "text": labels})
    traces.append({"type": "scatter3d", **_xyz(_segments(_welds(data, f)))})
    for trace, name in zip(traces, TRACE_NAMES, strict=True):
        trace["name"] = name
    return traces


def _styles(data: ReplayData) -> list[dict[str, Any]]:
    """How each trace is drawn (what no frame changes), in the figure's order."""
    _, (i, j, k) = _cylinder_mesh(data.part_position[0, 0], data.part_rotation[0, 0])
    parts = [
        {
            "type": "mesh3d",
            **{"i": i, "j": j, "k": k, "color": PART_COLOURS[p], "opacity": 0.45},
            **{"flatshading": True, "showlegend": True, "hoverinfo": "name"},
        }
        for p in range(2)
    ]
    lights = [
        {
            "type": "scatter3d",
            "mode": "markers",
            "marker": {"size": 5, "color": PAIR_COLOURS[c], "line": {"color": "black", "width": 1}},
            "text": [f"part {p + 1}, {COLOUR_NAMES[c]} light (colour {c})" for p in range(2)],
            "hoverinfo": "text",
        }
        for c in range(3)
    ]
    robots = {
        "type": "scatter3d",
        "mode": "markers",
        "text": [f"robot {r}, pair {PAIR_OF_ROBOT[r]}" for r in range(_ROBOTS)],
        "hoverinfo": "text",
    }

    def line(colour: str, width: int, **extra: str) -> dict[str, Any]:
        style = {"color": colour, "width": width, **extra}
        return {"type": "scatter3d", "mode": "lines", "line": style, "hoverinfo": "name"}

    cut = {
        "type": "scatter3d",
        "mode": "markers+text",
        "marker": {"symbol": "circle-open", "size": 9, "color": "black"},
        "textposition": "top center",
        "textfont": {"size": 11, "color": "#333333"},
        "hoverinfo": "text",
    }
    tethers = [line("#ff7f0e", 6), line("#9e9e9e", 2, dash="dash")]
    return [*parts, *lights, robots, *tethers, cut, line("black", 8)]


def scene_figure(data: ReplayData, title: str) -> Any:
    """The parts, lights, robots, tethers and welds, one animation frame per drawn step."""
    import plotly.graph_objects as go

    first = frame_traces(data, 0)
    fig = go.Figure(
        data=[{**style, **moving} for style, moving in zip(_styles(data), first, strict=True)]
    )
    everything = list(range(len(TRACE_NAMES)))
    fig.frames = [
        go.Frame(data=frame_traces(data, f), name=str(state), traces=everything)
        for f, state in enumerate(data.frames.tolist())
    ]
    scene_layout(fig, data, title)
    return fig


def scene_layout(fig: Any, data: ReplayData, title: str) -> None:
    """Axes in the world's proportions, a fixed camera, play and pause, a time slider."""
    spans = np.ptp(data.bounds, axis=1)
    play = {"frame": {"duration": 60, "redraw": True}, "fromcurrent": True, "mode": "immediate"}
    still = {"frame": {"duration": 0, "redraw": True}, "mode": "immediate"}
    fig.update_layout(
        # Plotly renders <b>, <a href> ... in a title; the title holds names from the run
        # database, shown as typed.
        title=html.escape(title, quote=False),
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
