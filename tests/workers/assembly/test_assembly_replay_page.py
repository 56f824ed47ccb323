"""The assembly replay page (``_replay`` and ``_replay_scene``): every frame updates every trace in
the figure's order; the parts and the three light colours are legend entries of their own; the
view holds the parts and the robots near them, and every tether drawn ends at a visible marker;
the recorded metrics are compared with the replayed ones exactly; the lineage's coefficients and
the controller are shown."""

from __future__ import annotations

import html
import json
import re
from typing import Any

import numpy as np
import pytest

from evoplat_workers.assembly._coefficients import scaffolded_fitness
from evoplat_workers.assembly._ctrnn import Controller
from evoplat_workers.assembly._genome import to_json
from evoplat_workers.assembly._options import SimOptions
from evoplat_workers.assembly._replay import (
    VIEW_RADIUS,
    ReplayData,
    controller_block,
    lineage_table,
    metrics_table,
    page_html,
    replay_data,
    replayed_metrics,
)
from evoplat_workers.assembly._replay_scene import (
    COLOUR_NAMES,
    PAIR_COLOURS,
    TRACE_NAMES,
    clip_segment,
    scene_figure,
)
from evoplat_workers.assembly._simulate import simulate_batch, simulate_trace

from assembly_controllers import random_controller

OPTIONS = SimOptions(steps=40)
EQUAL = "The replay reproduces the recorded metrics exactly."
Point = tuple[float, float, float]


@pytest.fixture(scope="module")
def controller() -> Controller:
    return random_controller(4)


@pytest.fixture(scope="module")
def trace(controller: Controller) -> dict[str, np.ndarray]:
    return simulate_trace(controller, OPTIONS)


@pytest.fixture(scope="module")
def data(trace: dict[str, np.ndarray]) -> ReplayData:
    return replay_data(trace, OPTIONS)


@pytest.fixture(scope="module")
def stray_trace(trace: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The real run with robots sent out of the view: robot 1 far along +x from state 10 (its
    tether to robot 0 leaves the view), robots 4 and 5 far out on both sides from state 20 (their
    tether crosses the whole view with no robot in it)."""
    robots = trace["robot_position"].copy()
    away = np.array([1.0, 0.0, 0.0])
    robots[10:, 1] += 80.0 * away
    centre = trace["part_position"][20:].mean(axis=1)
    robots[20:, 4] = centre - 120.0 * away
    robots[20:, 5] = centre + 120.0 * away
    return {**trace, "robot_position": robots}


@pytest.fixture(scope="module")
def stray(stray_trace: dict[str, np.ndarray]) -> ReplayData:
    return replay_data(stray_trace, OPTIONS)


def _points(trace: Any) -> list[Point | None]:
    """A trace's points; ``None`` where a NaN row breaks a line."""
    out: list[Point | None] = []
    for x, y, z in zip(trace.x, trace.y, trace.z, strict=True):
        out.append(None if x is None else (float(x), float(y), float(z)))
    return out


def _segments(trace: Any) -> list[tuple[Point, Point]]:
    """The separate segments of a NaN-separated line trace."""
    segments, run = [], []
    for point in [*_points(trace), None]:
        if point is None:
            assert len(run) in (0, 2), run
            if run:
                segments.append((run[0], run[1]))
            run = []
        else:
            run.append(point)
    return segments


def _ranges(fig: Any) -> np.ndarray:
    scene = fig.layout.scene
    return np.array([scene.xaxis.range, scene.yaxis.range, scene.zaxis.range], dtype=float)


def _in(point: Point, ranges: np.ndarray) -> bool:
    return all(ranges[d, 0] <= point[d] <= ranges[d, 1] for d in range(3))


def test_every_frame_updates_every_trace_in_the_figure_order(data: ReplayData) -> None:
    fig = scene_figure(data, "t")
    assert [t.name for t in fig.data] == list(TRACE_NAMES)
    assert len(fig.frames) == len(data.frames) == 9  # states 0, 5, ..., 40
    types = [t.type for t in fig.data]
    for frame, state in zip(fig.frames, data.frames.tolist(), strict=True):
        assert frame.name == str(state)
        assert list(frame.traces) == list(range(len(fig.data)))
        assert [t.type for t in frame.data] == types
        assert [t.name for t in frame.data] == list(TRACE_NAMES)
    # The figure starts at the first frame.
    for shown, first in zip(fig.data, fig.frames[0].data, strict=True):
        assert _points(shown) == _points(first)


def test_parts_and_light_colours_are_legend_entries_of_their_own(data: ReplayData) -> None:
    fig = scene_figure(data, "t")
    parts = [t for t in fig.data if t.type == "mesh3d"]
    assert [t.name for t in parts] == ["part 1", "part 2"]
    assert all(t.showlegend for t in parts)
    assert parts[0].color != parts[1].color
    lights = [t for t in fig.data if "lights" in t.name]
    assert [t.name for t in lights] == [
        f"{name} lights (colour {k})" for k, name in enumerate(COLOUR_NAMES)
    ]
    assert [t.marker.color for t in lights] == list(PAIR_COLOURS)
    index = [list(fig.data).index(t) for t in lights]
    for f, frame in enumerate(fig.frames):
        for k, i in enumerate(index):
            points = _points(frame.data[i])
            assert len(points) == 2 and None not in points  # one light per part
            for p in range(2):
                assert points[p] == pytest.approx(tuple(data.lights[f, p, k]), abs=1e-3)


def test_the_view_holds_the_parts_and_the_robots_near_them(
    data: ReplayData, stray: ReplayData, stray_trace: dict[str, np.ndarray]
) -> None:
    for replay in (data, stray):
        fig = scene_figure(replay, "t")
        ranges = _ranges(fig)
        for frame in fig.frames:  # every vertex of both cylinders
            for part in frame.data[:2]:
                assert all(_in(p, ranges) for p in _points(part) if p is not None)
    parts, robots = stray_trace["part_position"], stray_trace["robot_position"]
    distance = np.linalg.norm(robots[:, :, None] - parts[:, None], axis=3).min(axis=2)
    near = robots[distance <= VIEW_RADIUS]
    assert len(near) > 0
    assert np.all(near - 1.0 >= stray.bounds[:, 0]) and np.all(near + 1.0 <= stray.bounds[:, 1])
    far = robots[distance > VIEW_RADIUS]
    assert len(far) > 0  # robot 1 from state 10, robots 4 and 5 from state 20
    assert not any(_in(tuple(p), stray.bounds) for p in far)


@pytest.mark.parametrize("which", ["real", "stray"])
def test_every_tether_drawn_ends_at_a_visible_marker(
    which: str, data: ReplayData, stray: ReplayData
) -> None:
    replay = data if which == "real" else stray
    fig = scene_figure(replay, "t")
    ranges = _ranges(fig)
    names = list(TRACE_NAMES)
    robots_at = names.index("robots (diamond: welded)")
    cut_at = names.index("tether cut at the view's edge")
    tethers_at = (names.index("tether on"), names.index("tether off"))
    labels: set[str] = set()
    drawn = 0
    for frame in fig.frames:
        robots = {p for p in _points(frame.data[robots_at]) if p is not None and _in(p, ranges)}
        cut = frame.data[cut_at]
        ends = [p for p in _points(cut) if p is not None]
        labels.update(t for t in cut.text if t)
        assert len(ends) == len([t for t in cut.text if t])
        assert all(_in(p, ranges) for p in ends)
        for i in tethers_at:
            for segment in _segments(frame.data[i]):
                drawn += 1
                for end in segment:
                    assert _in(end, ranges), (frame.name, end)
                    assert end in robots or end in ends, (frame.name, end)
    assert drawn > 0
    if which == "real":
        assert labels == set()
    else:
        assert labels == {f"robot {r} outside the view" for r in (1, 4, 5)}
        # Robots 4 and 5 are both out: their tether is cut at both ends.
        texts = [t for t in fig.frames[-1].data[cut_at].text if t]
        assert sorted(texts) == [f"robot {r} outside the view" for r in (1, 4, 5)]


def test_clip_segment() -> None:
    box = np.array([[0.0, 10.0], [0.0, 10.0], [0.0, 10.0]])
    a, b = np.array([5.0, 5.0, 5.0]), np.array([25.0, 5.0, 5.0])
    clipped = clip_segment(a, b, box)
    assert clipped is not None
    assert clipped[0] is a and list(clipped[1]) == [10.0, 5.0, 5.0]  # the inside end is kept
    crossing = clip_segment(np.array([-5.0, 2.0, 3.0]), np.array([15.0, 2.0, 3.0]), box)
    assert crossing is not None
    assert [list(p) for p in crossing] == [[0.0, 2.0, 3.0], [10.0, 2.0, 3.0]]
    assert clip_segment(np.array([-5.0, 20.0, 3.0]), np.array([15.0, 20.0, 3.0]), box) is None
    assert clip_segment(np.array([-5.0, -5.0, 3.0]), np.array([-1.0, 20.0, 3.0]), box) is None


def test_the_replay_is_the_evaluation(controller: Controller, data: ReplayData) -> None:
    """The replayed metrics are the evaluation's, exactly (what the page's table compares)."""
    evaluated = simulate_batch([controller], OPTIONS)
    replayed = replayed_metrics(data, controller)
    assert set(replayed) == {*evaluated, "connections"}
    for name, values in evaluated.items():
        assert replayed[name] == float(values[0]), name


def _rows(text: str) -> list[tuple[str, str, str, str]]:
    pattern = r"<tr><td>([^<]*)</td><td>([^<]*)</td><td>([^<]*)</td><td[^>]*>([^<]*)</td></tr>"
    return re.findall(pattern, text)


def test_the_metrics_table_compares_exactly(controller: Controller, data: ReplayData) -> None:
    replayed = replayed_metrics(data, controller)
    same = metrics_table(dict(replayed), replayed)
    assert EQUAL in same
    rows = _rows(same)
    assert [r[0] for r in rows] == list(replayed)
    assert all(r[1] == r[2] == repr(replayed[r[0]]) and r[3] == "equal" for r in rows)
    changed = {**replayed, "f_l": replayed["f_l"] + 1e-12}
    text = metrics_table(changed, replayed)
    assert EQUAL not in text
    assert "The replay does not reproduce the recorded metrics: f_l differs." in text
    verdicts = {r[0]: r[3] for r in _rows(text)}
    assert [n for n, v in verdicts.items() if v != "equal"] == ["f_l"]
    assert verdicts["f_l"].startswith("differs")
    missing = metrics_table({k: v for k, v in replayed.items() if k != "ep_min"}, replayed)
    assert "not recorded: ep_min" in missing and EQUAL not in missing
    assert "No recorded metrics were given" in metrics_table(None, replayed)


def test_the_lineage_table(controller: Controller, data: ReplayData) -> None:
    replayed = replayed_metrics(data, controller)
    alpha = [1.0, 2.0, 0.5, 4.0, 0.0625]
    lineage = {
        "lineage_id": 3,
        "born_generation": 2,
        "ended_generation": None,
        "parent_lineage_id": 1,
        "origin": "coefficients-mutated",
        "coefficients": alpha,
    }
    text = lineage_table(lineage, replayed)
    rows = re.findall(r"<tr><td>(alpha_\d)</td><td>(\w+)</td><td>([^<]*)</td></tr>", text)
    assert rows == [
        (f"alpha_{i}", name, repr(a))
        for i, (a, name) in enumerate(zip(alpha, ("f_l", "f_x", "f_a", "f_f", "f_c"), strict=True))
    ]
    about = "lineage 3 (born in generation 2; coefficients-mutated from lineage 1; not ended)"
    assert about in text
    assert repr(scaffolded_fitness(replayed, alpha)) in text
    assert "keeps no lineages" in lineage_table(None, replayed)


def test_the_controller_block(controller: Controller) -> None:
    obj = to_json(controller)
    text = controller_block(obj)
    blocks = re.findall(r"<pre[^>]*>(.*?)</pre>", text, re.DOTALL)
    assert len(blocks) == 2 and "<details>" in text
    assert [json.loads(html.unescape(b)) for b in blocks] == [json.loads(json.dumps(obj))] * 2
    assert "\n" not in blocks[1]  # one line, as evoplat evaluate reads it


def test_the_page_is_self_contained_and_escaped(controller: Controller, data: ReplayData) -> None:
    replayed = replayed_metrics(data, controller)
    title = "<b>run & 1</b>"
    text = page_html(data, title, replayed, to_json(controller), recorded=dict(replayed))
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert len(re.findall(r"plotly\.js v\d", text)) == 1  # plotly.js embedded once
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.IGNORECASE)
    assert "<b>run" not in text and html.escape(title) in text
    assert EQUAL in text and "keeps no lineages" in text and "<details>" in text


def test_frames_follow_a_changed_every(trace: dict[str, np.ndarray]) -> None:
    replay = replay_data(trace, OPTIONS, every=10)
    fig = scene_figure(replay, "t")
    assert [f.name for f in fig.frames] == ["0", "10", "20", "30", "40"]
    assert all(len(f.data) == len(fig.data) for f in fig.frames)
