"""The replay page's script: plain JavaScript drawing on one <canvas>, no library (docs/replay.md).

Time model: the playhead is a simulated time ``now``; the frame shown is the last one at or before
it (binary search), the node and the battery are interpolated towards the next frame. A drawing
costs O(relays + trail), whatever the episode's length, so a day plays as smoothly as an hour.
"""

SCRIPT = r"""
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("replay-data").textContent);
  const N = D.t.length, K = D.relays.length, M = D.grid, SLOT = D.slot_s;
  const T = Float64Array.from(D.t), E = Float64Array.from(D.e);
  const steps = D.path.steps, PN = steps.length + 2;  // the undecimated path: the start, every row, the end
  const PX = new Float64Array(PN), PY = new Float64Array(PN), PT = new Float64Array(PN);
  PX[0] = D.start[0]; PY[0] = D.start[1];
  const jumps = new Map(D.path.times.map(function (p) { return [p[0], p[1]]; }));  // rows not one slot after the previous
  for (let i = 1; i <= steps.length; i++) {
    const c = steps.charCodeAt(i - 1) - 97; PX[i] = PX[i - 1] + Math.floor(c / 3) - 1; PY[i] = PY[i - 1] + c % 3 - 1;
    PT[i] = jumps.has(i) ? jumps.get(i) : PT[i - 1] + SLOT;
  }
  PX[PN - 1] = PX[PN - 2]; PY[PN - 1] = PY[PN - 2]; PT[PN - 1] = Math.max(PT[PN - 2], T[N - 1]);
  const A = D.a.map(function (i) { return D.actions[i]; });
  function cumulative(d) { const o = new Float64Array(d.length); let s = 0; for (let i = 0; i < d.length; i++) { s += d[i]; o[i] = s; } return o; }
  const COL = cumulative(D.collected), DROP = cumulative(D.dropped), REC = cumulative(D.recharges), BUF = D.buffered;
  const served = new Int32Array(N).fill(-1); D.served.forEach(function (p) { served[p[0]] = p[1]; });
  const refused = new Uint8Array(N); D.refused.forEach(function (f) { refused[f] = 1; });
  const TX = new Int32Array(N).fill(-1), TY = new Int32Array(N).fill(-1);
  (D.target || []).forEach(function (p) { TX[p[0]] = p[1]; TY[p[0]] = p[2]; });
  const overflowAt = D.relays.map(function () { return []; });  // per relay: frames that dropped data
  D.overflow.forEach(function (p) { overflowAt[p[1]].push(p[0]); });
  const TRAIL_S = 40 * SLOT, FLASH_S = 6 * SLOT, END = T[N - 1];

  const $ = function (id) { return document.getElementById(id); };
  const canvas = $("grid"), ctx = canvas.getContext("2d"), slider = $("slider");
  let size = 700, cell = 30, ox = 40, oy = 10, dpr = 1, background = null;
  let now = 0, playing = false, speed = 1800, last = null;

  function fmtBits(b) { return b >= 1e9 ? (b / 1e9).toFixed(3) + " Gbit" : (b / 1e6).toFixed(3) + " Mbit"; }
  function fmtTime(s) { const h = Math.floor(s / 3600), m = Math.floor(s % 3600 / 60), x = Math.floor(s % 60); return String(h).padStart(2, "0") + ":" + String(m).padStart(2, "0") + ":" + String(x).padStart(2, "0"); }
  function px(x) { return ox + (x + 0.5) * cell; }
  function py(y) { return oy + (M - 0.5 - y) * cell; }
  function search(A, n, t) { let lo = 0, hi = n - 1; while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (A[mid] <= t) lo = mid; else hi = mid - 1; } return lo; }
  function frameAt(t) { return search(T, N, t); }
  function lastBefore(list, f) { let lo = 0, hi = list.length - 1, best = -1; while (lo <= hi) { const mid = (lo + hi) >> 1; if (list[mid] <= f) { best = list[mid]; lo = mid + 1; } else hi = mid - 1; } return best; }
  function fillColour(v) { return "hsl(" + Math.round(130 * (1 - v)) + ", 70%, " + (48 - 6 * v) + "%)"; }

  function layout() {
    const avail = Math.max(320, Math.min(window.innerHeight - 120, window.innerWidth - 420, 900));
    size = Math.floor(avail); dpr = window.devicePixelRatio || 1;
    canvas.style.width = canvas.style.height = size + "px";
    canvas.width = canvas.height = Math.round(size * dpr);
    ox = 40; oy = 8; cell = (size - ox - 10) / M;
    background = document.createElement("canvas");
    background.width = background.height = canvas.width;
    const b = background.getContext("2d"); b.scale(dpr, dpr);
    b.fillStyle = "#fff"; b.fillRect(0, 0, size, size);
    b.strokeStyle = "#eceef2"; b.lineWidth = 1; b.beginPath();
    for (let i = 0; i <= M; i++) { b.moveTo(ox + i * cell, oy); b.lineTo(ox + i * cell, oy + M * cell); b.moveTo(ox, oy + i * cell); b.lineTo(ox + M * cell, oy + i * cell); }
    b.stroke(); b.strokeStyle = "#98a2b3"; b.strokeRect(ox, oy, M * cell, M * cell);
    b.fillStyle = "#475467"; b.font = "11px system-ui, sans-serif"; b.textAlign = "center"; b.textBaseline = "top";
    const step = M <= 25 ? 1 : M <= 60 ? 5 : 10;
    for (let i = 0; i < M; i += step) { b.fillText(String(i), px(i), oy + M * cell + 3); }
    b.textAlign = "right"; b.textBaseline = "middle";
    for (let i = 0; i < M; i += step) { b.fillText(String(i), ox - 4, py(i)); }
    b.textAlign = "center"; b.fillText("x (cell, east \u2192)", ox + M * cell / 2, oy + M * cell + 20);
    b.save(); b.translate(11, oy + M * cell / 2); b.rotate(-Math.PI / 2); b.fillText("y (cell, north \u2192)", 0, 0); b.restore();
    D.safe.forEach(function (s) { drawSafe(b, px(s[0]), py(s[1]), cell); });
    const s0 = D.start; drawStar(b, px(s0[0]), py(s0[1]), Math.max(5, cell * 0.28), "#fff", "#111");
  }
  function drawSafe(c, x, y, w) {
    c.fillStyle = "rgba(22, 163, 74, 0.22)"; c.strokeStyle = "#15803d"; c.lineWidth = 1.5;
    c.fillRect(x - w / 2 + 1, y - w / 2 + 1, w - 2, w - 2); c.strokeRect(x - w / 2 + 1, y - w / 2 + 1, w - 2, w - 2);
    c.fillStyle = "#15803d"; c.font = "bold " + Math.round(w * 0.45) + "px system-ui, sans-serif"; c.textAlign = "center"; c.textBaseline = "middle";
    c.fillText("+", x + w * 0.3, y - w * 0.28);
  }
  function drawStar(c, x, y, r, fill, stroke) {
    c.beginPath();
    for (let i = 0; i < 10; i++) { const a = -Math.PI / 2 + i * Math.PI / 5, q = i % 2 ? r * 0.45 : r; c.lineTo(x + q * Math.cos(a), y + q * Math.sin(a)); }
    c.closePath(); c.fillStyle = fill; c.fill(); c.strokeStyle = stroke; c.lineWidth = 1.3; c.stroke();
  }
  const COLOURS = []; for (let i = 0; i <= 100; i++) COLOURS.push(fillColour(i / 100));
  function drawRelays(c, f, t, clock) {  // in passes, so the context state changes a few times per picture, not per relay
    const w = cell * 0.62, h = w / 2, flash = Math.floor(clock / 250) % 2 === 0, labels = cell >= 16;
    const outline = new Path2D(), waiting = new Path2D(), flashing = new Path2D(), shown = [];
    for (let k = 0; k < K; k++) {
      const r = D.relays[k], x = px(r.x), y = py(r.y);
      if (r.active_from_s > t) { waiting.rect(x - h, y - h, w, w); continue; }
      const v = Math.min(1, D.fill[k][f] / 1000);
      c.fillStyle = "#fff"; c.fillRect(x - h, y - h, w, w);
      if (v > 0) { c.fillStyle = COLOURS[Math.round(100 * v)]; c.fillRect(x - h, y + h - w * v, w, w * v); }
      outline.rect(x - h, y - h, w, w); shown.push(k);
      const lo = lastBefore(overflowAt[k], f);
      if (flash && lo >= 0 && t - T[lo] <= FLASH_S) flashing.rect(x - h - 3, y - h - 3, w + 6, w + 6);
    }
    c.strokeStyle = "#344054"; c.lineWidth = 1.2; c.stroke(outline);
    c.setLineDash([3, 3]); c.strokeStyle = "#98a2b3"; c.stroke(waiting); c.setLineDash([]);
    c.strokeStyle = "#fff"; c.lineWidth = 6; c.stroke(flashing); c.strokeStyle = "#dc2626"; c.lineWidth = 3; c.stroke(flashing);
    if (!labels) return;  // ids and per cent only where a cell is big enough to read them
    c.fillStyle = "#101828"; c.textAlign = "center"; c.textBaseline = "bottom"; c.font = Math.round(Math.max(9, cell * 0.32)) + "px system-ui, sans-serif";
    shown.forEach(function (k) { const r = D.relays[k]; c.fillText(String(k), px(r.x), py(r.y) - h - 1); });
    c.textBaseline = "top"; c.font = Math.round(Math.max(8, cell * 0.26)) + "px system-ui, sans-serif";
    shown.forEach(function (k) { const m = D.fill[k][f], r = D.relays[k]; if (m > 0) c.fillText((m / 10).toFixed(m < 100 ? 1 : 0) + "%", px(r.x), py(r.y) + h + 2); });
  }
  function lerp(V, W, i, n, t) { if (i >= n - 1 || !(t > W[i])) return V[i]; const g = Math.min(1, (t - W[i]) / Math.max(1e-9, W[i + 1] - W[i])); return V[i] + (V[i + 1] - V[i]) * g; }
  function position(f, t) { const j = search(PT, PN, t); return [lerp(PX, PT, j, PN, t), lerp(PY, PT, j, PN, t), lerp(E, T, f, N, t), j]; }
  function draw(clock) {
    const f = frameAt(now), p = position(f, now), charging = f + 1 < N && A[f + 1] === "recharge" && now > T[f];
    ctx.setTransform(1, 0, 0, 1, 0, 0); ctx.drawImage(background, 0, 0); ctx.scale(dpr, dpr);
    drawRelays(ctx, f, now, clock);
    ctx.lineCap = "round";  // the trail: the last TRAIL_S seconds, older segments fainter
    let j = p[3], prevX = px(p[0]), prevY = py(p[1]);
    while (j >= 0 && now - PT[j] <= TRAIL_S) {
      const age = (now - PT[j]) / TRAIL_S;
      ctx.strokeStyle = "rgba(37, 99, 235, " + (0.85 * (1 - age) + 0.05).toFixed(3) + ")"; ctx.lineWidth = Math.max(1.5, cell * 0.16 * (1 - age * 0.7));
      ctx.beginPath(); ctx.moveTo(prevX, prevY); prevX = px(PX[j]); prevY = py(PY[j]); ctx.lineTo(prevX, prevY); ctx.stroke(); j--;
    }
    const nx = px(p[0]), ny = py(p[1]);
    if (served[f] >= 0 && !charging) {
      const r = D.relays[served[f]]; ctx.strokeStyle = "#f59e0b"; ctx.lineWidth = 2; ctx.setLineDash([4, 3]);
      ctx.beginPath(); ctx.moveTo(nx, ny); ctx.lineTo(px(r.x), py(r.y)); ctx.stroke(); ctx.setLineDash([]);
    }
    const tf = Math.min(N - 1, f + 1), tx = TX[tf] >= 0 ? TX[tf] : TX[f], ty = TX[tf] >= 0 ? TY[tf] : TY[f];
    if (tx >= 0) {
      ctx.strokeStyle = "#7c3aed"; ctx.lineWidth = 1.5; ctx.setLineDash([2, 4]); ctx.beginPath(); ctx.moveTo(nx, ny); ctx.lineTo(px(tx), py(ty)); ctx.stroke(); ctx.setLineDash([]);
      const q = cell * 0.35; ctx.beginPath(); ctx.arc(px(tx), py(ty), q, 0, 2 * Math.PI); ctx.moveTo(px(tx) - q * 1.4, py(ty)); ctx.lineTo(px(tx) + q * 1.4, py(ty)); ctx.moveTo(px(tx), py(ty) - q * 1.4); ctx.lineTo(px(tx), py(ty) + q * 1.4); ctx.stroke();
    }
    if (f === N - 1) drawEnd(ctx, nx, ny);
    const rad = Math.max(4, cell * 0.27);
    if (charging) { ctx.strokeStyle = "#f59e0b"; ctx.lineWidth = 3; ctx.beginPath(); ctx.arc(nx, ny, rad + 3 + 2 * Math.sin(clock / 150), 0, 2 * Math.PI); ctx.stroke(); }
    ctx.beginPath(); ctx.arc(nx, ny, rad, 0, 2 * Math.PI); ctx.fillStyle = charging ? "#f59e0b" : "#1d4ed8"; ctx.fill(); ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5; ctx.stroke();
    panel(f, p[2], charging);
  }
  function drawEnd(c, x, y) { const q = Math.max(5, cell * 0.35); c.strokeStyle = "#111"; c.lineWidth = 3; c.beginPath(); c.moveTo(x - q, y - q); c.lineTo(x + q, y + q); c.moveTo(x + q, y - q); c.lineTo(x - q, y + q); c.stroke(); }
  function setCounter(id, bits, text) { const el = $(id); el.dataset.value = String(bits); el.textContent = text; }
  function panel(f, energy, charging) {
    const frac = Math.max(0, Math.min(1, energy / D.battery_j));
    $("gauge-fill").style.width = (100 * frac).toFixed(1) + "%";
    $("gauge-fill").style.background = frac > 0.5 ? "#16a34a" : frac > 0.2 ? "#eab308" : "#dc2626";
    $("gauge-text").textContent = (100 * frac).toFixed(1) + " %  \u00b7  " + (energy / 1000).toFixed(1) + " kJ";
    $("gauge").dataset.value = String(Math.round(energy));
    const act = A[f], st = $("status");
    st.className = charging ? "charging" : "";
    st.textContent = charging ? "\u26a1 recharging on the pad" : act === "start" ? "start" : act === "end" ? (D.metrics.depleted ? "end: battery depleted" : "end of the episode")
      : "last slot: " + act + (refused[f] ? " (refused: off the grid)" : "") + (served[f] >= 0 ? ", collected from relay " + served[f] : "");
    setCounter("c-collected", COL[f], fmtBits(COL[f])); setCounter("c-dropped", DROP[f], fmtBits(DROP[f]));
    setCounter("c-buffered", BUF[f], fmtBits(BUF[f])); setCounter("c-generated", COL[f] + DROP[f] + BUF[f], fmtBits(COL[f] + DROP[f] + BUF[f]));
    setCounter("c-recharges", REC[f], String(REC[f]));
    if (Number(slider.value) !== f) slider.value = String(f);
    $("clock").textContent = fmtTime(now) + "  (" + (f + 1) + "/" + N + ")";
  }
  function seekFrame(f) { now = T[Math.max(0, Math.min(N - 1, f))]; draw(performance.now()); }
  function setPlaying(on) { playing = on && now < END; if (on && now >= END) { now = 0; playing = true; } $("play").innerHTML = playing ? "&#10074;&#10074;" : "&#9654;"; $("play").setAttribute("aria-label", playing ? "pause" : "play"); last = null; }
  function advance(seconds) { now = Math.min(END, now + seconds); if (now >= END) setPlaying(false); }
  function loop(clock) {
    if (playing) { if (last !== null) advance(Math.min(0.1, (clock - last) / 1000) * speed); last = clock; }
    draw(clock); window.requestAnimationFrame(loop);
  }
  function legend() {
    const items = [["relay", "relay: the fill is buffered / capacity (green empty \u2192 red full)"], ["flash", "red frame: the relay dropped data (overflow) in the last " + (FLASH_S / SLOT) + " slots"],
      ["safe", "safe spot (charging pad)"], ["node", "mobile node (amber ring: recharging)"], ["trail", "trail: the last " + TRAIL_S / SLOT + " slots, older fainter"],
      ["link", "collecting from this relay"], ["start", "start cell"], ["end", "where the episode ended"]];
    if (D.target) items.push(["target", "the planner's chosen target"]);
    const box = $("legend");
    items.forEach(function (it) {
      const c = document.createElement("canvas"); c.width = c.height = 26 * dpr; c.style.width = c.style.height = "26px";
      const g = c.getContext("2d"); g.scale(dpr, dpr); const w = 18;
      if (it[0] === "relay") { g.fillStyle = fillColour(0.6); g.fillRect(4, 4 + w * 0.4, w, w * 0.6); g.strokeStyle = "#344054"; g.strokeRect(4, 4, w, w); }
      else if (it[0] === "flash") { g.strokeStyle = "#dc2626"; g.lineWidth = 3; g.strokeRect(3, 3, 20, 20); }
      else if (it[0] === "safe") drawSafe(g, 13, 13, 22);
      else if (it[0] === "node") { g.strokeStyle = "#f59e0b"; g.lineWidth = 3; g.beginPath(); g.arc(13, 13, 10, 0, 7); g.stroke(); g.fillStyle = "#1d4ed8"; g.beginPath(); g.arc(13, 13, 6, 0, 7); g.fill(); }
      else if (it[0] === "trail") { for (let i = 0; i < 4; i++) { g.strokeStyle = "rgba(37,99,235," + (0.2 + 0.2 * i) + ")"; g.lineWidth = 3; g.beginPath(); g.moveTo(2 + 5.5 * i, 18); g.lineTo(7.5 + 5.5 * i, 8); g.stroke(); } }
      else if (it[0] === "link") { g.strokeStyle = "#f59e0b"; g.lineWidth = 2; g.setLineDash([4, 3]); g.beginPath(); g.moveTo(2, 13); g.lineTo(24, 13); g.stroke(); }
      else if (it[0] === "start") drawStar(g, 13, 13, 9, "#fff", "#111");
      else if (it[0] === "end") drawEnd(g, 13, 13);
      else { g.strokeStyle = "#7c3aed"; g.lineWidth = 1.5; g.beginPath(); g.arc(13, 13, 7, 0, 7); g.moveTo(2, 13); g.lineTo(24, 13); g.moveTo(13, 2); g.lineTo(13, 24); g.stroke(); }
      const label = document.createElement("span"); label.textContent = it[1]; box.appendChild(c); box.appendChild(label);
    });
    const dec = D.decimation;
    $("framesnote").textContent = dec.stride === 1 ? N + " frames: the start, every one of the " + dec.rows + " trace rows, the end."
      : N + " frames from " + dec.rows + " trace rows: one row in " + dec.stride + ", every recharge and the row before it, the last row (counters exact at every frame; the path keeps every row).";
    if (D.warnings.length) { const w = document.createElement("p"); w.className = "note warn"; w.textContent = "\u26a0 " + D.warnings.join("; "); $("framesnote").after(w); }
    $("subtitle").textContent = D.scenario + " \u00b7 seed " + D.seed + " \u00b7 " + M + "\u00d7" + M + " grid of " + D.cell_m + " m \u00b7 slot " + SLOT + " s \u00b7 " + K + " relays";
  }

  window.__replaySelftest = function (mode) {
    const out = {frames: N, rows: D.decimation.rows, mode: mode};
    if (mode === "play") {  // the real playback path, driven by a fake clock: the whole episode
      const t0 = performance.now(), ms = []; let clock = 0;
      now = 0; setPlaying(true);
      while (playing && ms.length < 1e6) { const a = performance.now(); clock += 1000 / 60; loop.step(clock); ms.push(performance.now() - a); }
      const sorted = ms.slice().sort(function (p, q) { return p - q; }), pct = function (p) { return +sorted[Math.min(sorted.length - 1, Math.floor(p * sorted.length))].toFixed(2); };
      out.played = {draws: ms.length, reached_s: now, ms_total: Math.round(performance.now() - t0), ms_median: pct(0.5), ms_p99: pct(0.99), ms_worst: pct(1)};
    }
    slider.value = String(N - 1); slider.dispatchEvent(new Event("input"));  // scrub to the end
    const v = function (id) { return Number($(id).dataset.value); };
    out.final = {frame: Number(slider.value), time_s: now, collected_bits: v("c-collected"), dropped_bits: v("c-dropped"),
      buffered_bits: v("c-buffered"), generated_bits: v("c-generated"), recharges: v("c-recharges"), energy_j: v("gauge"), status: $("status").textContent,
      cell: position(N - 1, now).slice(0, 2), path_rows: PN - 2};
    return out;
  };
  loop.step = function (clock) { if (playing) { if (last !== null) advance(Math.min(0.1, (clock - last) / 1000) * speed); last = clock; } draw(clock); };

  slider.max = String(N - 1);
  slider.addEventListener("input", function () { setPlaying(false); seekFrame(Number(slider.value)); });
  $("play").addEventListener("click", function () { setPlaying(!playing); });
  $("back").addEventListener("click", function () { setPlaying(false); seekFrame(frameAt(now) - (now > T[frameAt(now)] ? 0 : 1)); });
  $("fwd").addEventListener("click", function () { setPlaying(false); seekFrame(frameAt(now) + 1); });
  $("speed").addEventListener("change", function () { speed = Number($("speed").value); });
  document.addEventListener("keydown", function (e) {
    if (e.target && e.target.tagName === "SELECT") return;
    if (e.key === " ") { e.preventDefault(); setPlaying(!playing); }
    else if (e.key === "ArrowLeft") { e.preventDefault(); $("back").click(); } else if (e.key === "ArrowRight") { e.preventDefault(); $("fwd").click(); }
    else if (e.key === "Home") seekFrame(0); else if (e.key === "End") seekFrame(N - 1);
  });
  window.addEventListener("resize", function () { layout(); draw(performance.now()); });
  const q = new URLSearchParams(location.search);
  if (q.get("speed") && Number(q.get("speed")) > 0) speed = Number(q.get("speed"));
  layout(); legend();
  now = q.get("t") ? Math.max(0, Math.min(END, Number(q.get("t")) || 0)) : 0;
  draw(0);
  if (q.get("play") === "1") setPlaying(true);
  if (!q.get("selftest")) window.requestAnimationFrame(loop);
})();
"""
