"""The replay page's HTML and CSS (the script is ``simulator.replay_script``); filled in by
``simulator.replay.render_page``. Kept as Python strings so the package needs no data files.

The first script only records errors (``error``, ``unhandledrejection``, ``console.error``) and,
on ``?selftest=...``, writes the self-check into ``<pre id="selftest">`` even if the main script
failed to start, so a headless browser's ``--dump-dom`` always finds a verdict.
"""

PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:">
<title>replay: {{TITLE}}</title>
<script>
window.__errors = [];
window.addEventListener("error", function (e) { window.__errors.push(String(e.message || e)); });
window.addEventListener("unhandledrejection", function (e) { window.__errors.push("unhandled rejection: " + String(e.reason)); });
(function () {
  var original = console.error;
  console.error = function () { window.__errors.push(Array.prototype.join.call(arguments, " ")); original.apply(console, arguments); };
})();
window.addEventListener("load", function () {
  var mode = new URLSearchParams(location.search).get("selftest");
  if (!mode) return;
  var result;
  try { result = window.__replaySelftest ? window.__replaySelftest(mode) : {frames: null, note: "the replay script did not start"}; }
  catch (err) { window.__errors.push("selftest: " + String(err && err.stack || err)); result = {frames: null}; }
  result.errors = window.__errors.slice();
  result.ok = result.errors.length === 0 && result.frames > 0;
  var pre = document.getElementById("selftest");
  pre.textContent = JSON.stringify(result);
  pre.hidden = false;
});
</script>
<style>
:root { --ink: #1d2330; --muted: #667085; --line: #d0d5dd; --panel: #f8f9fb; --accent: #2563eb; }
* { box-sizing: border-box; }
body { margin: 0; font: 14px/1.35 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: var(--ink); background: #fff; }
header { padding: 8px 16px; border-bottom: 1px solid var(--line); display: flex; gap: 16px; align-items: baseline; flex-wrap: wrap; }
header h1 { font-size: 17px; margin: 0; }
header .sub { color: var(--muted); font-size: 13px; }
main { display: flex; gap: 16px; padding: 10px 16px; align-items: flex-start; }
#stage { flex: 0 0 auto; }
canvas { display: block; border: 1px solid var(--line); border-radius: 4px; background: #fff; }
#controls { display: flex; gap: 8px; align-items: center; margin-top: 8px; }
#controls button { font: inherit; min-width: 38px; padding: 4px 8px; border: 1px solid var(--line); border-radius: 4px; background: #fff; cursor: pointer; }
#controls button:focus-visible, #controls input:focus-visible, #controls select:focus-visible { outline: 2px solid var(--accent); }
#slider { flex: 1 1 auto; min-width: 120px; }
#clock { font-variant-numeric: tabular-nums; min-width: 150px; text-align: right; }
aside { flex: 1 1 300px; max-width: 380px; background: var(--panel); border: 1px solid var(--line); border-radius: 6px; padding: 10px 12px; }
aside h2 { font-size: 13px; text-transform: uppercase; letter-spacing: .04em; color: var(--muted); margin: 12px 0 6px; }
aside h2:first-child { margin-top: 0; }
#gauge { position: relative; height: 22px; border: 1px solid #98a2b3; border-radius: 4px; background: #fff; overflow: hidden; }
#gauge-fill { position: absolute; inset: 0 auto 0 0; width: 100%; background: #16a34a; }
#gauge-text { position: absolute; inset: 0; text-align: center; line-height: 20px; font-weight: 600; font-variant-numeric: tabular-nums; }
#status { margin-top: 6px; min-height: 1.4em; }
#status.charging { color: #b45309; font-weight: 600; }
table { border-collapse: collapse; width: 100%; font-variant-numeric: tabular-nums; }
td { padding: 2px 0; }
td.v { text-align: right; font-weight: 600; }
.legend { display: grid; grid-template-columns: 26px 1fr; gap: 4px 8px; align-items: center; font-size: 12.5px; }
.legend canvas { border: 0; }
.note { color: var(--muted); font-size: 12px; margin-top: 8px; }
.warn { color: #b42318; }
#selftest { white-space: pre-wrap; font-size: 11px; }
</style>
</head>
<body>
<header><h1>{{TITLE}}</h1><span class="sub" id="subtitle"></span></header>
<main>
<div id="stage">
<canvas id="grid" width="700" height="700" aria-label="the episode on the grid"></canvas>
<div id="controls">
<button id="play" title="play / pause (space)" aria-label="play">&#9654;</button>
<button id="back" title="previous frame (left arrow)" aria-label="previous frame">&#9664;&#9664;</button>
<button id="fwd" title="next frame (right arrow)" aria-label="next frame">&#9654;&#9654;</button>
<label>speed <select id="speed" aria-label="playback speed">
<option value="60">60&times;</option><option value="300">300&times;</option><option value="900">900&times;</option>
<option value="1800" selected>1800&times;</option><option value="3600">3600&times;</option><option value="7200">7200&times;</option>
</select></label>
<input id="slider" type="range" min="0" max="0" value="0" step="1" aria-label="frame">
<span id="clock"></span>
</div>
</div>
<aside>
<h2>battery</h2>
<div id="gauge"><div id="gauge-fill"></div><div id="gauge-text"></div></div>
<div id="status"></div>
<h2>data</h2>
<table>
<tr><td>collected</td><td class="v" id="c-collected"></td></tr>
<tr><td>dropped (overflow)</td><td class="v" id="c-dropped"></td></tr>
<tr><td>still buffered</td><td class="v" id="c-buffered"></td></tr>
<tr><td>generated</td><td class="v" id="c-generated"></td></tr>
<tr><td>charging sessions</td><td class="v" id="c-recharges"></td></tr>
</table>
<h2>legend</h2>
<div class="legend" id="legend"></div>
<p class="note" id="framesnote"></p>
<p class="note">Keys: space play/pause, &larr; &rarr; one frame, Home/End. Speed is simulated seconds per second.</p>
</aside>
</main>
<pre id="selftest" hidden></pre>
<script id="replay-data" type="application/json">{{DATA}}</script>
<script>
{{SCRIPT}}
</script>
</body>
</html>
"""
