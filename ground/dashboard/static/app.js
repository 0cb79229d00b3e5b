// uavcov dashboard: the map, the fleet, GA convergence and the event log, fed by
// server-sent frames (see ground/dashboard/server.py). No external scripts.
"use strict";

(() => {
  const token = new URLSearchParams(location.search).get("token");
  const withToken = (url) => token ? url + (url.includes("?") ? "&" : "?") +
    "token=" + encodeURIComponent(token) : url;
  const $ = (id) => document.getElementById(id);

  // ---- the model: frames folded (the same fold as DashboardModel in frames.py) -------
  // photos: [uav, image_index, poi, e_m, n_m, distance_m, status] (frames.py PHOTO_FIELDS)
  const model = { map: null, view: null, events: [], visits: [], photos: [], tracks: {},
                  tours: {}, t: 0 };
  // what the page exposes for tests and benchmarks
  const stats = { applyMs: [], resetMs: [], frames: 0, lastFrameAt: 0, stepMs: {} };
  window.uavcov = { model, stats,
                    // ENU m -> page pixels of the map (for tests)
                    toScreen: (e, n) => {
                      const r = $("map").getBoundingClientRect();
                      return [r.left + state.tf.x(e), r.top + state.tf.y(n)];
                    } };

  const state = { mode: "live", commands: false, colour: {}, owners: null, tf: null,
                  view: { zoom: 1, dx: 0, dy: 0 },
                  drawnCover: 0, drawnTrack: {}, eventsShown: 0, gaSerial: "",
                  // a camera mission: the PoIs visited, and those a photo confirmed (-> its UAV)
                  camera: false, visitedPois: new Set(), photographed: new Map() };
  const WARN = "#e69f00";  // a PoI visited but without a confirmed photo

  // ---- geometry -------------------------------------------------------------------
  function fit() {
    const el = $("map");
    const w = el.clientWidth, h = el.clientHeight, dpr = window.devicePixelRatio || 1;
    for (const c of el.querySelectorAll("canvas")) {
      c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
      c.getContext("2d").setTransform(dpr, 0, 0, dpr, 0, 0);
    }
    const [x0, y0, x1, y1] = model.map.bounds;
    const pad = 24;
    const fitS = Math.min((w - 2 * pad) / Math.max(1, x1 - x0), (h - 2 * pad) / Math.max(1, y1 - y0));
    // the view: zoomed (wheel) about, and panned (drag) from, the fitted map
    const { zoom, dx, dy } = state.view;
    const s = fitS * zoom;
    const ox = (w - fitS * (x1 - x0)) / 2, oy = (h - fitS * (y1 - y0)) / 2;
    const cx = w / 2, cy = h / 2;
    const x = (e) => cx + zoom * (ox + fitS * (e - x0) - cx) + dx;
    const y = (n) => cy + zoom * (h - oy - fitS * (n - y0) - cy) + dy;
    state.tf = { s, x, y, w, h };
  }

  // ---- zoom and pan: wheel zooms about the pointer, drag pans, double-click refits ------
  function zoomPan() {
    const el = $("map");
    el.addEventListener("wheel", (ev) => {
      ev.preventDefault();
      const r = el.getBoundingClientRect();
      const px = ev.clientX - r.left - r.width / 2, py = ev.clientY - r.top - r.height / 2;
      const v = state.view;
      const k = Math.min(40, Math.max(1, v.zoom * Math.exp(-ev.deltaY * 0.0015))) / v.zoom;
      v.dx = px - k * (px - v.dx); v.dy = py - k * (py - v.dy); v.zoom *= k;
      redrawAll();
    }, { passive: false });
    let drag = null;
    el.addEventListener("mousedown", (ev) => { drag = { x: ev.clientX, y: ev.clientY }; });
    window.addEventListener("mouseup", () => { drag = null; });
    window.addEventListener("mousemove", (ev) => {
      if (!drag) return;
      state.view.dx += ev.clientX - drag.x; state.view.dy += ev.clientY - drag.y;
      drag = { x: ev.clientX, y: ev.clientY };
      redrawAll();
    });
    el.addEventListener("dblclick", () => { state.view = { zoom: 1, dx: 0, dy: 0 }; redrawAll(); });
    // hovering a UAV: its details
    const tip = $("uav-tip");
    el.addEventListener("mousemove", (ev) => {
      if (drag || !model.view || !state.tf) { tip.hidden = true; return; }
      const r = el.getBoundingClientRect();
      const mx = ev.clientX - r.left, my = ev.clientY - r.top;
      let best = null, bestD = 14;
      for (const u of model.view.uavs) {
        if (!u.pos) continue;
        const d = Math.hypot(state.tf.x(u.pos[0]) - mx, state.tf.y(u.pos[1]) - my);
        if (d < bestD) { best = u; bestD = d; }
      }
      const f = (v, unit, k = 1) => v == null ? "–" : `${v.toFixed(k)} ${unit}`;
      if (best) {
        const lines = [`UAV ${best.id}: ${best.state} (${best.mode || "–"})`,
          `alt ${f(best.alt_m, "m")}, ${f(best.speed_mps, "m/s")}, heading ${f(best.heading_deg, "°", 0)}`,
          `battery ${f(best.battery_pct, "%", 0)}, position σ ${f(best.pos_std_m, "m", 2)}`,
          `PoIs ${best.visited}/${best.assigned}, ${best.flown_km.toFixed(2)} km flown`];
        if (best.photos != null) lines.push(`photos ${best.photos}, ${best.photographed} PoIs confirmed`);
        tip.textContent = lines.join("\n");
      } else {
        const p = state.camera && $("show-photos").checked ? nearestPhoto(mx, my, 7) : null;
        if (!p) { tip.hidden = true; return; }
        tip.textContent = photoText(p);
      }
      tip.hidden = false;
      // beside the pointer, flipped to stay inside the map
      const tw = tip.offsetWidth, th = tip.offsetHeight;
      tip.style.left = `${mx + 14 + tw > r.width ? Math.max(0, mx - 14 - tw) : mx + 14}px`;
      tip.style.top = `${my + 14 + th > r.height ? Math.max(0, my - 14 - th) : my + 14}px`;
    });
    el.addEventListener("mouseleave", () => { tip.hidden = true; });
  }
  function nearestPhoto(mx, my, within) {
    let best = null, bestD = within;
    for (const p of model.photos) {
      const d = Math.hypot(state.tf.x(p[3]) - mx, state.tf.y(p[4]) - my);
      if (d <= bestD) { best = p; bestD = d; }
    }
    return best;
  }
  // the tooltip of a photo (the image name as in geo.txt and photos.geojson)
  function photoText([uav, index, poi, , , dist, status]) {
    const name = `uav${uav}_${String(index).padStart(4, "0")}.jpg`;
    const d = dist == null ? "?" : `${dist.toFixed(1)} m`;
    const what = {
      c: `PoI ${poi}, ${d} from it: confirms it`,
      r: `PoI ${poi}, ${d} from it (an earlier photo confirmed it)`,
      f: `PoI ${poi} named, but ${d} from it: confirms nothing`,
      n: `at no PoI (nearest ${d})`,
    }[status] || `PoI ${poi}, ${d}`;
    return [`photo: UAV ${uav}, image ${index} (${name})`, what].join("\n");
  }
  const ctx = (id) => $(id).getContext("2d");
  function path(c, ring) {
    const { x, y } = state.tf;
    ring.forEach(([e, n], k) => k ? c.lineTo(x(e), y(n)) : c.moveTo(x(e), y(n)));
    c.closePath();
  }
  function tint(hex, a) {
    const v = parseInt(hex.slice(1), 16);
    return `rgba(${v >> 16},${(v >> 8) & 255},${v & 255},${a})`;
  }
  const colourOf = (uav) => state.colour[uav] || "#888";

  // ---- layers ---------------------------------------------------------------------
  function drawBase() {
    const c = ctx("layer-base"), m = model.map, { w, h } = state.tf;
    c.clearRect(0, 0, w, h);
    c.fillStyle = "#fbfbfc";
    for (const poly of m.area) { c.beginPath(); poly.forEach((r) => path(c, r)); c.fill("evenodd"); }
    const owners = state.owners || [];
    if ($("show-cells").checked) {
      m.cells.forEach((ring, i) => {
        if (!ring.length) return;
        c.beginPath(); path(c, ring);
        c.fillStyle = owners[i] ? tint(colourOf(owners[i]), 0.13) : "#f0f0f0";
        c.fill();
        c.strokeStyle = "rgba(120,120,130,0.35)"; c.lineWidth = 0.6; c.stroke();
      });
    }
    c.strokeStyle = "#1d2330"; c.lineWidth = 1.6;
    for (const poly of m.area) { c.beginPath(); poly.forEach((r) => path(c, r)); c.stroke(); }
    for (const z of m.no_fly) {
      for (const poly of z.polygons) {
        c.save(); c.beginPath(); poly.forEach((r) => path(c, r));
        c.fillStyle = "rgba(229,115,115,0.28)"; c.fill("evenodd");
        c.clip("evenodd"); c.strokeStyle = "rgba(198,40,40,0.5)"; c.lineWidth = 1;
        for (let d = -h; d < w + h; d += 8) { c.beginPath(); c.moveTo(d, 0); c.lineTo(d + h, h); c.stroke(); }
        c.restore();
        c.beginPath(); poly.forEach((r) => path(c, r));
        c.strokeStyle = "#c62828"; c.lineWidth = 1.4; c.stroke();
        const [e, n] = poly[0][0];
        c.fillStyle = "#c62828"; c.font = "11px system-ui"; c.fillText(z.name, state.tf.x(e) + 3, state.tf.y(n) - 3);
      }
    }
    const { x, y } = state.tf;
    c.fillStyle = "#6b7385";
    for (const u of m.uavs) { c.fillRect(x(u.pad[0]) - 2, y(u.pad[1]) - 2, 4, 4); }
    c.beginPath(); c.arc(x(m.base[0]), y(m.base[1]), 5, 0, 2 * Math.PI);
    c.fillStyle = "#000"; c.fill();
  }

  // the coverage layer: each PoI's footprint in the colour of its visitor or, on a camera
  // mission, of the UAV whose photo confirmed it (a visit alone covers nothing there)
  const coverList = () => state.camera ? model.photos : model.visits;
  function drawCoverage(from) {
    const c = ctx("layer-coverage"), m = model.map;
    if (from === 0) c.clearRect(0, 0, state.tf.w, state.tf.h);
    if (!$("show-coverage").checked) return;
    const list = coverList();
    for (let k = from; k < list.length; k++) {
      let poi, uav;
      if (state.camera) {
        if (list[k][6] !== "c") continue;
        [uav, , poi] = list[k];
      } else {
        [poi, uav] = list[k];
      }
      const ring = m.footprints[poi];
      if (!ring) continue;
      c.beginPath(); path(c, ring);
      c.fillStyle = tint(colourOf(uav), 0.22); c.fill();
      c.strokeStyle = tint(colourOf(uav), 0.6); c.lineWidth = 0.7; c.stroke();
    }
  }

  // the photos layer (camera missions): the visited PoIs still without a photo outlined in
  // the warning colour, then every photo as a small diamond (filled: at its PoI; hollow:
  // it confirms nothing). Redrawn whole when a visit or a photo arrives.
  function drawPhotos() {
    const c = ctx("layer-photos"), { x, y, w, h } = state.tf, m = model.map;
    c.clearRect(0, 0, w, h);
    if (!state.camera || !$("show-photos").checked) return;
    c.setLineDash([4, 3]); c.lineWidth = 1.6; c.strokeStyle = WARN;
    c.fillStyle = "rgba(230,159,0,0.14)";
    for (const poi of state.visitedPois) {
      if (state.photographed.has(poi)) continue;
      const ring = m.footprints[poi];
      if (ring && ring.length) { c.beginPath(); path(c, ring); c.fill(); c.stroke(); }
      const [e, n] = m.pois[poi] || [];
      if (e != null) { c.beginPath(); c.arc(x(e), y(n), 4, 0, 2 * Math.PI); c.stroke(); }
    }
    c.setLineDash([]); c.lineWidth = 1;
    for (const [uav, , , e, n, , status] of model.photos) {
      const px = x(e), py = y(n), col = colourOf(uav);
      c.beginPath();
      c.moveTo(px, py - 4); c.lineTo(px + 4, py); c.lineTo(px, py + 4); c.lineTo(px - 4, py);
      c.closePath();
      const counted = status === "c" || status === "r";
      c.fillStyle = counted ? col : "#fff"; c.fill();
      c.strokeStyle = counted ? "#fff" : col; c.stroke();
    }
  }

  function drawTours() {
    const c = ctx("layer-tours"), { x, y, w, h } = state.tf;
    c.clearRect(0, 0, w, h);
    const m = model.map;
    // PoIs: small dots in their owner's colour
    const owners = state.owners || [];
    m.pois.forEach(([e, n], i) => {
      c.fillStyle = owners[i] ? colourOf(owners[i]) : "#999";
      c.fillRect(x(e) - 1.5, y(n) - 1.5, 3, 3);
    });
    if (!$("show-tours").checked) return;
    c.setLineDash([5, 4]); c.lineWidth = 1.2;
    for (const [uav, t] of Object.entries(model.tours)) {
      if (!t.path || t.path.length < 2) continue;
      c.beginPath();
      t.path.forEach(([e, n], k) => k ? c.lineTo(x(e), y(n)) : c.moveTo(x(e), y(n)));
      c.strokeStyle = tint(colourOf(uav), 0.75); c.stroke();
    }
    c.setLineDash([]);
  }

  function drawTracks(full) {
    const c = ctx("layer-tracks"), { x, y } = state.tf;
    if (full) { c.clearRect(0, 0, state.tf.w, state.tf.h); state.drawnTrack = {}; }
    if (!$("show-tracks").checked) return;
    c.lineWidth = 2; c.lineJoin = "round";
    for (const [uav, pts] of Object.entries(model.tracks)) {
      const from = Math.max(0, (state.drawnTrack[uav] || 0) - 1);
      if (pts.length - from < 2) continue;
      c.beginPath();
      for (let k = from; k < pts.length; k++) {
        const [e, n] = pts[k];
        k === from ? c.moveTo(x(e), y(n)) : c.lineTo(x(e), y(n));
      }
      c.strokeStyle = colourOf(uav); c.stroke();
      state.drawnTrack[uav] = pts.length;
    }
  }

  function drawUavs() {
    const c = ctx("layer-uavs"), { x, y, s, w, h } = state.tf;
    c.clearRect(0, 0, w, h);
    if (!model.view) return;
    c.font = "bold 11px system-ui";
    for (const u of model.view.uavs) {
      if (!u.pos) continue;
      const px = x(u.pos[0]), py = y(u.pos[1]);
      const col = colourOf(u.id);
      const r = Math.max(4, 2 * (u.pos_std_m || 0) * 10 * s);
      c.beginPath(); c.arc(px, py, r, 0, 2 * Math.PI);
      c.strokeStyle = tint(col, 0.55); c.lineWidth = 1; c.stroke();
      c.save(); c.translate(px, py);
      c.rotate(((u.heading_deg ?? 0) * Math.PI) / 180);
      c.beginPath();
      if (u.heading_deg == null) { c.arc(0, 0, 5, 0, 2 * Math.PI); }
      else { c.moveTo(0, -9); c.lineTo(6, 7); c.lineTo(0, 3); c.lineTo(-6, 7); c.closePath(); }
      c.fillStyle = u.alive ? col : "#999"; c.fill();
      c.strokeStyle = "#fff"; c.lineWidth = 1.2; c.stroke();
      c.restore();
      c.fillStyle = "#1d2330";
      c.fillText(`${u.id}${u.state === "paused" ? " (paused)" : ""}`, px + 9, py - 7);
    }
  }

  // ---- side panels ----------------------------------------------------------------
  const fmtS = (s) => s == null ? "–" : s >= 3600 ? `${(s / 3600).toFixed(1)} h` :
    s >= 90 ? `${Math.round(s / 60)} min` : `${Math.round(s)} s`;

  function drawSummary() {
    const v = model.view;
    if (!v) return;
    const pct = 100 * v.coverage;
    $("coverage-pct").textContent = `${pct.toFixed(1)} %`;
    $("coverage-bar").style.width = `${pct}%`;
    $("visited-count").textContent = `${v.visited}/${v.pois}`;
    $("eta").textContent = v.paused ? "paused" : v.state === "complete" ? "done" : fmtS(v.eta_s);
    $("elapsed").textContent = fmtS(v.elapsed_s);
    $("mission-state").textContent = v.paused ? `${v.state} (paused)` : v.state;
    if (state.camera && v.photographed != null) {
      $("photographed-count").textContent = `${v.photographed}/${v.pois}`;
      const none = $("no-photo-count");
      none.textContent = `${v.no_photo}`;
      none.className = v.no_photo && v.visited_no_photo ? "some" : "";
      $("no-photo-visited").textContent = v.visited_no_photo ? `(${v.visited_no_photo} visited)` : "";
    }
  }

  // one row per UAV, its cells kept; a cell is written only when its text changes
  const rows = {};
  function fleetRow(u) {
    let row = rows[u.id];
    if (!row) {
      const tr = document.createElement("tr");
      tr.dataset.uav = u.id;
      tr.innerHTML = `<td class="swatch"><i style="background:${colourOf(u.id)}"></i></td>` +
        `<td>${u.id}</td><td class="state"></td><td class="mode"></td><td class="batt"></td>` +
        `<td class="pois"></td><td class="photos camera-only"></td><td class="km"></td><td class="eta"></td>` +
        `<td><button type="button" class="rtl danger" data-uav="${u.id}">RTL</button>` +
        `<button type="button" class="swap" data-uav="${u.id}" hidden>Battery swapped</button></td>`;
      const button = tr.querySelector("button.rtl");
      button.addEventListener("click", () => send({ command: "rtl", uavs: [u.id] }, `RTL UAV ${u.id}`));
      const swap = tr.querySelector("button.swap");
      swap.addEventListener("click", () => send({ command: "battery_swapped", uavs: [u.id] },
                                                `Battery swapped UAV ${u.id}`));
      $("fleet").tBodies[0].appendChild(tr);
      row = rows[u.id] = { tr, button, swap, swapping: null, offline: null, disabled: null, cells: {} };
      for (const k of ["state", "mode", "batt", "pois", "photos", "km", "eta"]) {
        row.cells[k] = { el: tr.querySelector(`.${k}`), text: null };
      }
    }
    return row;
  }
  function setCell(row, key, text, cls) {
    const cell = row.cells[key];
    if (cell.text === text) return;
    cell.text = text; cell.el.textContent = text;
    if (cls !== undefined) cell.el.className = cls;
  }

  function drawFleet() {
    if (!model.view) return;
    const ended = ["done", "failed", "lost", "recalled"];
    for (const u of model.view.uavs) {
      const row = fleetRow(u);
      const label = u.contact_s != null ? `${u.state}, out of contact ${Math.round(u.contact_s)} s`
        : u.alive || ended.includes(u.state) ? u.state : `${u.state} (offline)`;
      setCell(row, "state", u.sortie ? `${label} · ${u.sortie}` : label, `state ${u.state}`);
      const swapping = u.state === "swapping" && !!state.commands && u.alive;
      if (row.swapping !== swapping) { row.swapping = swapping; row.swap.hidden = !swapping; }
      if (row.offline !== !u.alive) { row.offline = !u.alive; row.tr.classList.toggle("offline", row.offline); }
      setCell(row, "mode", u.mode || "");
      setCell(row, "batt", u.battery_pct == null ? "–" : `${Math.round(u.battery_pct)}%`);
      setCell(row, "pois", `${u.visited}/${u.assigned}`);
      if (u.photos != null) {
        setCell(row, "photos", `${u.photos}`,
                u.photographed < u.visited ? "photos camera-only missing" : "photos camera-only");
      }
      setCell(row, "km", u.flown_km.toFixed(2));
      setCell(row, "eta", fmtS(u.eta_s));
      const disabled = !state.commands || !u.alive || u.recalled ||
        [...ended, "landing", "landed"].includes(u.state);
      if (row.disabled !== disabled) { row.disabled = disabled; row.button.disabled = disabled; }
    }
  }

  function drawGa() {
    const key = Object.values(model.tours).map((t) => t.serial).join(",");
    if (key === state.gaSerial) return;
    state.gaSerial = key;
    const cv = $("ga-chart"), dpr = window.devicePixelRatio || 1;
    const w = cv.clientWidth, h = cv.clientHeight;
    cv.width = w * dpr; cv.height = h * dpr;
    const c = cv.getContext("2d"); c.setTransform(dpr, 0, 0, dpr, 0, 0);
    c.clearRect(0, 0, w, h);
    const curves = Object.entries(model.tours).filter(([, t]) => t.history_m && t.history_m.length > 1);
    c.fillStyle = "#6b7385"; c.font = "11px system-ui";
    if (!curves.length) { c.fillText("waiting for the agents' tours…", 8, 20); return; }
    // each curve relative to its own final length, so tours of any size share the axes
    let top = 1.05;
    for (const [, t] of curves) top = Math.max(top, t.history_m[0] / t.history_m[t.history_m.length - 1]);
    const L = 34, B = 18;
    c.strokeStyle = "#dde1e8"; c.beginPath(); c.moveTo(L, 4); c.lineTo(L, h - B); c.lineTo(w - 4, h - B); c.stroke();
    c.fillText(`×${top.toFixed(2)}`, 2, 12); c.fillText("×1.00", 2, h - B);
    c.fillText("generations →", w - 90, h - 4);
    for (const [uav, t] of curves) {
      const hist = t.history_m, last = hist[hist.length - 1];
      c.beginPath();
      hist.forEach((v, k) => {
        const px = L + (w - L - 6) * k / (hist.length - 1);
        const py = (h - B) - (h - B - 6) * (v / last - 1) / (top - 1);
        k ? c.lineTo(px, py) : c.moveTo(px, py);
      });
      c.strokeStyle = colourOf(uav); c.lineWidth = 1.5; c.stroke();
    }
  }

  function eventClass(kind) {
    if (["uav_lost", "agent_lost", "failed", "dropped", "bad_tour", "timeout"].includes(kind)) return "bad";
    if (kind === "warning") return "warn";
    if (kind === "replan") return "replan";
    if (kind.startsWith("command") || kind === "recalled") return "command";
    return "";
  }

  function drawEvents(full) {
    const ol = $("event-log");
    if (full) { ol.textContent = ""; state.eventsShown = 0; }
    const v = model.view;
    const t0 = v ? v.t - v.elapsed_s : 0;
    const frag = document.createDocumentFragment();
    for (let k = state.eventsShown; k < model.events.length; k++) {
      const ev = model.events[k];
      const li = document.createElement("li");
      li.className = eventClass(ev.kind);
      li.dataset.kind = ev.kind;
      const time = document.createElement("time");
      time.textContent = `${(ev.t_s - t0).toFixed(1)} s`;
      li.append(time, document.createTextNode(" " + ev.text));
      frag.prepend(li);
    }
    state.eventsShown = model.events.length;
    ol.prepend(frag);
    while (ol.childElementCount > 500) ol.lastElementChild.remove();
  }

  // ---- frames -----------------------------------------------------------------------
  function sameOwners(a, b) {
    if (!a || !b || a.length !== b.length) return false;
    for (let i = 0; i < a.length; i++) if (a[i] !== b[i]) return false;
    return true;
  }

  function apply(frame) {
    const t0 = performance.now();
    const reset = !!frame.reset;
    if (reset) {
      model.visits = []; model.photos = []; model.tracks = {}; model.tours = {};
      if (state.mode === "replay") model.events = [];
      state.drawnCover = 0; state.visitedPois = new Set(); state.photographed = new Map();
    }
    model.t = frame.t;
    if (frame.view) model.view = frame.view;
    if (frame.events) model.events.push(...frame.events);
    const visits = frame.visits || [], photos = frame.photos || [];
    model.visits.push(...visits);
    model.photos.push(...photos);
    for (const [poi] of visits) state.visitedPois.add(poi);
    for (const [uav, , poi, , , , status] of photos) {
      if (status === "c") state.photographed.set(poi, uav);
    }
    let toursChanged = false;
    for (const [uav, pts] of Object.entries(frame.tracks || {})) {
      (model.tracks[uav] = model.tracks[uav] || []).push(...pts);
    }
    for (const [uav, t] of Object.entries(frame.tours || {})) { model.tours[uav] = t; toursChanged = true; }
    const owners = model.view ? model.view.owners : null;
    const ownersChanged = !sameOwners(owners, state.owners);
    if (ownersChanged) state.owners = owners;
    // each step's slowest time so far (ms), for the benchmark's diagnosis
    const step = (name, fn) => {
      const s0 = performance.now();
      fn();
      const ms = performance.now() - s0;
      if (!(stats.stepMs[name] >= ms)) stats.stepMs[name] = ms;
    };
    if (reset || ownersChanged) step("base", drawBase);
    if (reset || ownersChanged || toursChanged) step("tours", drawTours);
    step("coverage", () => drawCoverage(reset ? 0 : state.drawnCover));
    state.drawnCover = coverList().length;
    step("tracks", () => drawTracks(reset));
    if (state.camera && (reset || visits.length || photos.length)) step("photos", drawPhotos);
    step("uavs", drawUavs);
    step("summary", drawSummary);
    step("fleet", drawFleet);
    step("ga", drawGa);
    step("events", () => drawEvents(reset && state.mode === "replay"));
    stats.frames += 1;
    stats.lastFrameAt = Date.now();
    // a reset (the page's first frame, a replay's seek) draws everything from nothing: a
    // load, kept apart from the updates
    if (reset) stats.resetMs.push(performance.now() - t0);
    else stats.applyMs.push(performance.now() - t0);
    if (stats.applyMs.length > 5000) stats.applyMs.splice(0, 1000);
    if (state.mode === "replay") showReplayTime();
  }

  let redrawPending = false;
  function redrawAll() {  // at most once per animation frame
    if (!model.map || redrawPending) return;
    redrawPending = true;
    requestAnimationFrame(() => {
      redrawPending = false;
      fit();
      drawBase(); drawTours(); drawCoverage(0); drawTracks(true); drawPhotos(); drawUavs();
      state.gaSerial = ""; drawGa();
    });
  }

  // ---- commands -------------------------------------------------------------------
  async function send(body, what) {
    const status = $("command-status");
    status.className = ""; status.textContent = `${what}: sending…`;
    try {
      const r = await fetch(withToken("api/command"), {
        method: "POST", headers: { "Content-Type": "application/json" },
        body: JSON.stringify(body), credentials: "same-origin" });
      const doc = await r.json();
      if (!r.ok) throw new Error(doc.error || r.statusText);
      const parts = doc.answers.map((a) => `UAV ${a.uav} ${a.accepted ? "✓" : "✗"} ${a.message}`);
      status.className = doc.ok ? "" : "error";
      status.textContent = `${what}: ${parts.join("; ") || "no UAV to send it to"}`;
    } catch (err) {
      status.className = "error"; status.textContent = `${what} failed: ${err.message}`;
    }
  }
  $("pause-all").addEventListener("click", () => send({ command: "pause", all: true }, "Pause"));
  $("resume-all").addEventListener("click", () => send({ command: "resume", all: true }, "Resume"));
  $("rtl-all").addEventListener("click", () => {
    if (confirm("Send every UAV home now? Their PoIs left will not be covered.")) {
      send({ command: "rtl", all: true }, "RTL all");
    }
  });

  // ---- the stream -----------------------------------------------------------------
  let source = null;
  function connect(url) {
    if (source) source.close();
    const conn = $("connection");
    source = new EventSource(withToken(url));
    source.onopen = () => { conn.textContent = state.mode === "live" ? "live" : "replay"; conn.className = "conn live"; };
    source.onerror = () => { conn.textContent = "disconnected (retrying)"; conn.className = "conn lost"; };
    source.onmessage = (msg) => {
      const frame = JSON.parse(msg.data);
      if (frame.end) { source.close(); playing(false); conn.textContent = "replay: end"; return; }
      if (frame.error) { conn.textContent = frame.error; return; }
      apply(frame);
    };
  }

  // ---- replay controls ----------------------------------------------------------------
  const replay = { t0: 0, t1: 0, playing: false };
  const sliderT = () => replay.t0 + (replay.t1 - replay.t0) * $("slider").value / 1000;
  function showReplayTime() {
    $("replay-time").textContent = `${(model.t - replay.t0).toFixed(1)} / ${(replay.t1 - replay.t0).toFixed(0)} s`;
    if (replay.playing && replay.t1 > replay.t0) {
      $("slider").value = Math.round(1000 * (model.t - replay.t0) / (replay.t1 - replay.t0));
    }
  }
  function playing(on) {
    replay.playing = on;
    $("play").textContent = on ? "Pause" : "Play";
  }
  function seek(play) {
    playing(play);
    connect(`api/stream?t=${sliderT()}&speed=${play ? $("speed").value : 0}`);
  }

  async function start() {
    const r = await fetch(withToken("api/info"), { credentials: "same-origin" });
    const info = await r.json();
    model.map = info.map;
    state.mode = info.mode;
    state.commands = info.commands;
    info.map.uavs.forEach((u) => { state.colour[u.id] = u.colour; });
    $("mission-name").textContent = info.map.mission;
    $("mission-mode").textContent = `${info.map.mission_id} · ${info.mode}`;
    const cam = info.map.camera;  // absent from recordings made before the camera existed
    if (cam) {
      state.camera = true;
      document.body.classList.add("camera");
      const [fe, fn] = cam.footprint_m;
      $("camera-info").textContent = `${cam.name} · GSD ${cam.gsd_cm.toFixed(2)} cm/px · ` +
        `${cam.altitude_m.toFixed(0)} m · footprint ${fe.toFixed(1)} × ${fn.toFixed(1)} m`;
      $("camera-info").title = `${cam.name}${cam.preset ? ` (preset ${cam.preset})` : ""}: ` +
        `GSD ${cam.gsd_cm.toFixed(2)} cm/px at ${cam.altitude_m.toFixed(1)} m above the base; ` +
        `each photo sees ${cam.image_footprint_m[0].toFixed(1)} × ${cam.image_footprint_m[1].toFixed(1)} m ` +
        `(east × north), ${cam.front_overlap_pct.toFixed(0)} % front and ${cam.side_overlap_pct.toFixed(0)} % ` +
        `side overlap leave ${fe.toFixed(1)} × ${fn.toFixed(1)} m`;
    }
    if (!info.commands) { $("fleet-buttons").hidden = true; document.body.classList.add("no-commands"); }
    fit();
    drawBase(); drawTours();
    if (info.mode === "replay") {
      replay.t0 = info.t_start; replay.t1 = info.t_end;
      $("replay").hidden = false;
      let seekTimer = null;  // a dragged slider fires many inputs: seek once it rests
      $("slider").addEventListener("input", () => {
        clearTimeout(seekTimer);
        seekTimer = setTimeout(() => seek(false), 120);
      });
      $("play").addEventListener("click", () => {
        if (!replay.playing && $("slider").value >= 1000) $("slider").value = 0;
        seek(!replay.playing);
      });
      $("speed").addEventListener("change", () => { if (replay.playing) seek(true); });
      seek(true);
    } else {
      connect("api/stream");
    }
    for (const id of ["show-cells", "show-coverage", "show-tours", "show-tracks", "show-photos"]) {
      $(id).addEventListener("change", redrawAll);
    }
    window.addEventListener("resize", redrawAll);
    zoomPan();
  }
  start().catch((err) => { $("connection").textContent = `failed: ${err.message}`; });
})();
