"""The dashboard's three pages. Each is static HTML and a script that asks the JSON API and
polls it, so that what drivers record appears without a reload; text from the database is set
with ``textContent`` (never parsed as HTML) or escaped on the server."""

from __future__ import annotations

import html

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 0 2rem 4rem; color: #222; max-width: 1400px; }
header { padding: .6rem 0; border-bottom: 1px solid #ddd; margin-bottom: 1rem; }
header a { margin-right: 1rem; }
table { border-collapse: collapse; margin: .5rem 0 1rem; font-size: .9rem; }
th, td { border: 1px solid #ddd; padding: .2rem .5rem; text-align: right; }
th { background: #f5f5f5; } td.text, th.text { text-align: left; }
.bar { width: 10rem; height: .8rem; background: #eee; display: inline-block; }
.bar span { display: block; height: 100%; background: #1f77b4; }
.note { color: #555; font-size: .9rem; } pre { background: #f7f7f7; padding: .75rem; }
#live { color: #2ca02c; font-size: .85rem; margin-left: 1rem; }
section h2 { margin-top: 2rem; border-bottom: 1px solid #eee; }
"""

_COMMON_JS = """
async function getJSON(url) {
  const response = await fetch(url, {credentials: "same-origin"});
  if (!response.ok) throw new Error(url + ": " + response.status);
  return response.json();
}
function cell(row, value, cls) {
  const td = document.createElement("td");
  td.textContent = value === null || value === undefined ? "-" :
    (typeof value === "number" && !Number.isInteger(value) ? value.toPrecision(6) : String(value));
  if (cls) td.className = cls;
  row.appendChild(td);
  return td;
}
function fillTable(table, columns, rows, textColumns) {
  table.replaceChildren();
  const head = document.createElement("tr");
  for (const c of columns) {
    const th = document.createElement("th");
    th.textContent = c;
    if (textColumns.includes(c)) th.className = "text";
    head.appendChild(th);
  }
  table.appendChild(head);
  for (const r of rows) {
    const tr = document.createElement("tr");
    for (const c of columns) cell(tr, r[c], textColumns.includes(c) ? "text" : "");
    table.appendChild(tr);
  }
}
function pulse() {
  document.getElementById("live").textContent =
    "live: updated " + new Date().toLocaleTimeString();
}
"""


def _page(title: str, body: str, script: str) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}: evoplat dashboard</title>"
        f"<style>{_STYLE}</style>"
        '<script src="/static/plotly.js"></script>'
        "</head><body>"
        '<header><a href="/">experiments</a><span id="live"></span></header>'
        f"{body}<script>{_COMMON_JS}{script}</script></body></html>\n"
    )


def experiments_page(url: str) -> str:
    """The experiments in the database, with their progress (refreshed every 2 s)."""
    body = (
        "<h1>Experiments</h1>"
        f'<p class="note">database {html.escape(url)} (read-only)</p>'
        '<table id="experiments"></table>'
    )
    script = """
async function refresh() {
  const rows = await getJSON("/api/experiments");
  const table = document.getElementById("experiments");
  table.replaceChildren();
  const head = document.createElement("tr");
  for (const c of ["id", "experiment", "family", "runs", "status", "progress"]) {
    const th = document.createElement("th"); th.textContent = c; head.appendChild(th);
  }
  table.appendChild(head);
  for (const e of rows) {
    const tr = document.createElement("tr");
    tr.dataset.experiment = e.name;
    cell(tr, e.id);
    const name = cell(tr, "", "text");
    const link = document.createElement("a");
    link.href = "/experiments/" + e.id; link.textContent = e.name; name.appendChild(link);
    cell(tr, e.family, "text");
    cell(tr, e.runs);
    cell(tr, Object.entries(e.statuses).map(([s, n]) => n + " " + s).join(", "), "text");
    const p = cell(tr, "", "text");
    const bar = document.createElement("span"); bar.className = "bar";
    const fill = document.createElement("span");
    fill.style.width = (100 * e.fraction).toFixed(1) + "%"; bar.appendChild(fill);
    p.appendChild(bar);
    p.appendChild(document.createTextNode(
      " " + e.generations_recorded + " / " + e.generations_total + " generations"));
    table.appendChild(tr);
  }
  pulse();
}
refresh(); setInterval(refresh, 2000);
"""
    return _page("experiments", body, script)


def _page_links(experiment_id: int, page: int, pages: int) -> str:
    if pages <= 1:
        return ""
    links = [
        f'<a href="/experiments/{experiment_id}?page={n}" rel="{rel}">{text}</a>'
        for n, rel, text in ((page - 1, "prev", "previous page"), (page + 1, "next", "next page"))
        if 1 <= n <= pages
    ]
    return f'<p class="note pages">page {page} of {pages}: {" ".join(links)}</p>'


def page_note(first: int, last: int, runs: int, page: int, pages: int) -> str:
    """What the report's views of one page of runs say first."""
    return (
        f'<p class="note" id="page-note">The views below are of runs {first} to {last} only '
        f"(page {page} of {pages}; the experiment has {runs:,} runs).</p>"
    )


def experiment_page(experiment_id: int, name: str, page: int = 1, pages: int = 1) -> str:
    """The report's views of one experiment and its runs, one page of runs at a time. The page
    comes at once; the views follow (a big experiment takes seconds to read), and are read
    again and replaced whenever a generation is recorded."""
    links = _page_links(experiment_id, page, pages)
    body = (
        f'<h1 id="title">{html.escape(name)}</h1>'
        f'<h2>Runs</h2>{links}<table id="runs"></table>{links}'
        f'<div id="report" data-experiment="{experiment_id}">'
        '<p class="note" id="loading">reading the report ...</p></div>'
    )
    script = f"""
const experimentId = {experiment_id};
const pageQuery = "?page={page}";
let seen = null;
function runScripts(container) {{
  for (const old of container.querySelectorAll("script")) {{
    const fresh = document.createElement("script");
    fresh.textContent = old.textContent;
    old.replaceWith(fresh);
  }}
}}
async function refreshRuns() {{
  const runs = await getJSON("/api/experiments/" + experimentId + "/runs" + pageQuery);
  const table = document.getElementById("runs");
  fillTable(table, ["id", "point", "replicate", "status", "generation", "generations",
                    "objective", "best"], runs.map(r => ({{...r, point: JSON.stringify(r.point)}})),
            ["point", "status", "objective"]);
  for (const tr of table.querySelectorAll("tr")) {{
    const first = tr.querySelector("td");
    if (!first) continue;
    const id = first.textContent;
    const link = document.createElement("a");
    link.href = "/runs/" + id; link.textContent = id;
    first.replaceChildren(link);
  }}
}}
let busy = false;
async function refresh() {{
  if (busy) return;
  busy = true;
  try {{
    const v = await getJSON("/api/experiments/" + experimentId + "/version");
    if (v.version !== seen) {{
      await refreshRuns();
      const response = await fetch("/experiments/" + experimentId + "/sections" + pageQuery,
                                   {{credentials: "same-origin"}});
      if (response.ok) {{
        const report = document.getElementById("report");
        report.innerHTML = await response.text();
        runScripts(report);
      }}
      seen = v.version;
    }}
    pulse();
  }} finally {{
    busy = false;
  }}
}}
refresh(); setInterval(refresh, 2000);
"""
    return _page(name, body, script)


def run_page(run_id: int) -> str:
    """One run: its history, a generation slider with that generation's population and
    front, the best genome and its ancestry, and its failures."""
    body = f"""
<h1 id="title">run {run_id}</h1>
<p id="facts" class="note"></p>
<div id="history" style="height:360px"></div>
<h2>Generation <span id="shown">-</span></h2>
<input id="slider" type="range" min="0" max="0" value="0" step="1" style="width:100%">
<p class="note">At the last generation, the slider follows new generations as they are
recorded.</p>
<div id="members" style="height:460px"></div>
<h3>Best genome</h3><table id="best"></table>
<p id="replay" class="note"></p>
<details><summary>the genome</summary><pre id="genome"></pre></details>
<h3>Its ancestry</h3><table id="ancestry"></table>
<h2>Failures</h2><table id="failures"></table><p id="no-failures" class="note"></p>
"""
    script = f"""
const runId = {run_id};
const slider = document.getElementById("slider");
// Plotly renders <b>, <a href> ... in titles and names: text from the database is escaped.
const plain = s => String(s).replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;");
let follow = true, last = null, shown = null;
async function show(g) {{
  const d = await getJSON("/api/runs/" + runId + "/generations/" + g);
  shown = g;
  document.getElementById("shown").textContent = g;
  const [x, y] = [d.objectives[0], d.objectives[1] || d.objectives[0]];
  const part = front => d.members.filter(m => m.front === front);
  const trace = (members, name, color) => ({{
    x: members.map(m => m[x]), y: members.map(m => m[y]), mode: "markers", name: name,
    marker: {{color: color, size: 8}}, text: members.map(m => "genome " + m.genome_id),
  }});
  Plotly.react("members", [trace(part(false), "population", "#aaaaaa"),
                           trace(part(true), "Pareto front", "#d62728")],
               {{title: {{text: "generation " + g + ": " + plain(x) + " against " + plain(y)}},
                 xaxis: {{title: {{text: plain(x)}}}}, yaxis: {{title: {{text: plain(y)}}}},
                 uirevision: "members"}});
  fillTable(document.getElementById("best"), ["genome_id", ...Object.keys(d.best.metrics)],
            [{{genome_id: d.best.genome_id, ...d.best.metrics}}], []);
  document.getElementById("genome").textContent = JSON.stringify(d.best.genome, null, 1);
  const replay = document.getElementById("replay");
  replay.replaceChildren();
  if (d.best.replay) {{
    const link = document.createElement("a");
    link.href = "/runs/" + runId + "/genomes/" + d.best.genome_id + "/replay";
    link.textContent = "replay it in 3-D (simulates: a few seconds)";
    replay.appendChild(link);
    replay.appendChild(document.createTextNode(
      " or: evoplat replay " + d.best.genome_id + " --run " + runId));
  }}
  fillTable(document.getElementById("ancestry"),
            ["genome_id", "birth_generation", "operator", ...d.objectives], d.ancestry,
            ["operator"]);
}}
async function refresh() {{
  const info = await getJSON("/api/runs/" + runId);
  document.getElementById("title").textContent =
    "run " + info.id + " of " + info.experiment;
  document.getElementById("facts").textContent =
    info.status + ", generation " + (info.generation === null ? "-" : info.generation) +
    " of " + info.generations + ", seed " + info.seed + ", point " + JSON.stringify(info.point);
  const o = "best_" + info.objectives[0];
  Plotly.react("history", [{{x: info.history.map(h => h.generation),
                             y: info.history.map(h => h[o]), mode: "lines", name: plain(o)}}],
               {{title: {{text: plain(o) + " over time"}}, xaxis: {{title: {{text: "generation"}}}},
                 uirevision: "history"}});
  const failures = info.failures;
  const failuresTable = document.getElementById("failures");
  fillTable(failuresTable, ["generation", "genome_id", "attempt", "worker", "error"], failures,
            ["worker", "error"]);
  failuresTable.hidden = failures.length === 0;
  document.getElementById("no-failures").textContent =
    failures.length ? "" : "No evaluation failed.";
  if (info.generation !== null && info.generation !== last) {{
    last = info.generation;
    slider.max = last;
    if (follow) {{ slider.value = last; await show(last); }}
  }}
  pulse();
}}
slider.addEventListener("input", () => {{
  follow = Number(slider.value) === Number(slider.max);
  show(Number(slider.value));
}});
refresh(); setInterval(refresh, 2000);
"""
    return _page(f"run {run_id}", body, script)
