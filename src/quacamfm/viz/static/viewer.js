// QuacamFM offline viewer: cameras as frustums with their photos, the flow from t = 0 to 1.
// Plain canvas 2-D drawing with a small perspective projection; no external code. Cameras with
// facts (cam.info: {prov: "geometry" | "flow" | null, facts: [lines]}) get provenance marks.
// Poses: R_cam_from_world (row-major 9) and camera centres C in world coordinates
// (OpenCV camera axes: +X right, +Y down, +Z forward).
"use strict";
(function () {
  const body = document.body;
  const statusEl = document.getElementById("status");
  function setStatus(s) {
    body.dataset.status = s;
    statusEl.textContent = s;
  }
  function fail(msg) {
    setStatus("error: " + msg);
    document.title = "QuacamFM viewer [error]";
  }
  window.addEventListener("error", (e) => fail(e.message || String(e)));
  window.addEventListener("unhandledrejection", (e) => fail(String(e.reason)));

  const D = JSON.parse(document.getElementById("viewer-data").textContent);
  const NCAM = D.cameras.length;

  // ---------------------------------------------------------------- vector helpers
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
    a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => { const n = Math.hypot(a[0], a[1], a[2]) || 1; return mul(a, 1 / n); };
  const lerp = (a, b, s) => a.map((v, k) => v + (b[k] - v) * s);

  function orthonormal(R) { // Gram-Schmidt on the rows of a row-major 3x3
    const r0 = norm([R[0], R[1], R[2]]);
    let r1 = [R[3], R[4], R[5]];
    r1 = norm(sub(r1, mul(r0, dot(r0, r1))));
    const r2 = cross(r0, r1);
    return [...r0, ...r1, ...r2];
  }
  function camToWorld(R, C, x) { // C + R^T x
    return [C[0] + R[0] * x[0] + R[3] * x[1] + R[6] * x[2],
      C[1] + R[1] * x[0] + R[4] * x[1] + R[7] * x[2],
      C[2] + R[2] * x[0] + R[5] * x[1] + R[8] * x[2]];
  }

  // ---------------------------------------------------------------- state
  const up = norm(D.up);
  let e1 = Math.abs(up[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0];
  e1 = norm(sub(e1, mul(up, dot(e1, up))));
  const e2 = cross(up, e1);
  function defaultView() {
    const m = sub(D.view_from, D.target);
    const yaw = Math.atan2(dot(m, e2), dot(m, e1));
    return { yaw: yaw, pitch: 0.45, dist: 2.0 * D.radius };
  }
  const state = Object.assign(defaultView(), { t: 1.0, gt: true, trail: true, photos: true });
  (function readHash() {
    const h = new URLSearchParams(location.hash.replace(/^#/, ""));
    if (h.has("t")) state.t = Math.min(1, Math.max(0, parseFloat(h.get("t")) || 0));
    if (h.has("yaw")) state.yaw = parseFloat(h.get("yaw"));
    if (h.has("pitch")) state.pitch = parseFloat(h.get("pitch"));
    if (h.has("zoom")) state.dist /= parseFloat(h.get("zoom")) || 1;
    for (const k of ["gt", "trail", "photos"]) if (h.has(k)) state[k] = h.get(k) !== "0";
  })();

  // ---------------------------------------------------------------- poses over time
  function poseAt(m, t) {
    const T = m.times;
    let i = 0;
    while (i < T.length - 2 && T[i + 1] <= t) i++;
    const span = T[i + 1] - T[i];
    const s = T.length < 2 || span <= 0 ? 0 : Math.min(1, Math.max(0, (t - T[i]) / span));
    const j = Math.min(i + 1, T.length - 1);
    const out = [];
    for (let c = 0; c < NCAM; c++) {
      out.push({ R: orthonormal(lerp(m.R[i][c], m.R[j][c], s)), C: lerp(m.C[i][c], m.C[j][c], s) });
    }
    return { poses: out, step: i, frac: s };
  }

  // ---------------------------------------------------------------- projection
  function viewCamera(w, h) {
    const p = Math.max(-1.45, Math.min(1.45, state.pitch));
    const dir = add(add(mul(e1, Math.cos(p) * Math.cos(state.yaw)),
      mul(e2, Math.cos(p) * Math.sin(state.yaw))), mul(up, Math.sin(p)));
    const eye = add(D.target, mul(dir, state.dist));
    const f = norm(sub(D.target, eye));
    const r = norm(cross(f, up));
    const u = cross(r, f);
    return { eye, f, r, u, F: 0.9 * Math.min(w, h), cx: w / 2, cy: h / 2,
      near: 1e-3 * D.radius };
  }
  function project(V, P) {
    const d = sub(P, V.eye);
    const z = dot(d, V.f);
    if (z <= V.near) return null;
    return [V.cx + V.F * dot(d, V.r) / z, V.cy - V.F * dot(d, V.u) / z, z];
  }

  // ---------------------------------------------------------------- drawing
  const images = [];
  function frustumCorners(cam, R, C) {
    const dpt = D.frustum_depth;
    const [H, W] = cam.hw, [fx, fy] = cam.focal, [cx, cy] = cam.principal;
    // image corners TL, TR, BR, BL (u right, v down) at depth dpt in camera coordinates
    return [[0, 0], [W, 0], [W, H], [0, H]].map(([u, v]) =>
      camToWorld(R, C, [(u - cx) / fx * dpt, (v - cy) / fy * dpt, dpt]));
  }
  function drawTriangle(ctx, img, s, d, base) {
    // affine map of source triangle s (image px) onto destination triangle d (canvas px)
    const [x0, y0] = s[0], [x1, y1] = s[1], [x2, y2] = s[2];
    const [u0, v0] = d[0], [u1, v1] = d[1], [u2, v2] = d[2];
    const den = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0);
    if (Math.abs(den) < 1e-12) return;
    const a = ((u1 - u0) * (y2 - y0) - (u2 - u0) * (y1 - y0)) / den;
    const c = ((u2 - u0) * (x1 - x0) - (u1 - u0) * (x2 - x0)) / den;
    const b = ((v1 - v0) * (y2 - y0) - (v2 - v0) * (y1 - y0)) / den;
    const dd = ((v2 - v0) * (x1 - x0) - (v1 - v0) * (x2 - x0)) / den;
    const e = u0 - a * x0 - c * y0, f = v0 - b * x0 - dd * y0;
    ctx.save();
    ctx.beginPath();
    ctx.moveTo(u0, v0); ctx.lineTo(u1, v1); ctx.lineTo(u2, v2); ctx.closePath();
    ctx.clip();
    ctx.setTransform(base * a, base * b, base * c, base * dd, base * e, base * f);
    ctx.drawImage(img, 0, 0);
    ctx.restore();
  }
  function drawMarker(ctx, p, prov, color) { // provenance at the centre: filled / hollow disc
    ctx.setLineDash([]);
    ctx.beginPath();
    ctx.arc(p[0], p[1], 4.2, 0, 2 * Math.PI);
    ctx.fillStyle = prov === "geometry" ? color : "#ffffff";
    ctx.fill();
    ctx.lineWidth = 1.8;
    ctx.strokeStyle = color;
    ctx.stroke();
  }
  // draws camera i; returns its projected centre and image-plane centre (null if not drawn)
  function drawFrustum(ctx, V, i, R, C, dashed, photo, base) {
    const cam = D.cameras[i];
    const prov = !dashed && cam.info ? cam.info.prov : null;
    const apex = project(V, C);
    const cs = frustumCorners(cam, R, C).map((P) => project(V, P));
    if (!apex || cs.some((p) => !p)) return null;
    const img = images[i];
    if (photo && img) {
      const w = img.naturalWidth, h = img.naturalHeight;
      ctx.globalAlpha = prov === "flow" ? 0.55 : 0.92;
      drawTriangle(ctx, img, [[0, 0], [w, 0], [0, h]], [cs[0], cs[1], cs[3]], base);
      drawTriangle(ctx, img, [[w, 0], [w, h], [0, h]], [cs[1], cs[2], cs[3]], base);
      ctx.globalAlpha = 1;
    }
    ctx.strokeStyle = cam.color;
    ctx.lineWidth = dashed ? 1.4 : 2;
    ctx.setLineDash(dashed ? [5, 4] : prov === "flow" ? [2, 3] : []);
    ctx.beginPath();
    for (const p of cs) { ctx.moveTo(apex[0], apex[1]); ctx.lineTo(p[0], p[1]); }
    ctx.moveTo(cs[0][0], cs[0][1]);
    for (const k of [1, 2, 3, 0]) ctx.lineTo(cs[k][0], cs[k][1]);
    ctx.stroke();
    if (!dashed) { // small triangle on the top edge: the camera's up (-Y) direction
      const mid = [(cs[0][0] + cs[1][0]) / 2, (cs[0][1] + cs[1][1]) / 2];
      const o = [(cs[0][0] + cs[1][0] + cs[2][0] + cs[3][0]) / 4,
        (cs[0][1] + cs[1][1] + cs[2][1] + cs[3][1]) / 4];
      const tip = [mid[0] + (mid[0] - o[0]) * 0.35, mid[1] + (mid[1] - o[1]) * 0.35];
      ctx.fillStyle = cam.color;
      ctx.beginPath();
      ctx.moveTo(lerp(cs[0], cs[1], 0.35)[0], lerp(cs[0], cs[1], 0.35)[1]);
      ctx.lineTo(lerp(cs[0], cs[1], 0.65)[0], lerp(cs[0], cs[1], 0.65)[1]);
      ctx.lineTo(tip[0], tip[1]);
      ctx.closePath();
      ctx.fill();
    }
    if (prov) drawMarker(ctx, apex, prov, cam.color);
    ctx.setLineDash([]);
    const o = cs.reduce((a, p) => [a[0] + p[0] / 4, a[1] + p[1] / 4], [0, 0]);
    return [apex, o];
  }

  const views = [];
  function render(view) {
    const canvas = view.canvas, ctx = canvas.getContext("2d");
    const base = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * base) || canvas.height !== Math.round(h * base)) {
      canvas.width = Math.round(w * base); canvas.height = Math.round(h * base);
    }
    ctx.setTransform(base, 0, 0, base, 0, 0);
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, w, h);
    const V = viewCamera(w, h);
    const m = D.methods[view.method];
    const now = poseAt(m, state.t);
    const items = [];
    if (state.trail) { // camera-centre paths from t = 0 to the current t
      ctx.lineWidth = 1;
      for (let c = 0; c < NCAM; c++) {
        const pts = [];
        for (let k = 0; k <= now.step; k++) pts.push(project(V, m.C[k][c]));
        pts.push(project(V, now.poses[c].C));
        ctx.strokeStyle = D.cameras[c].color;
        ctx.globalAlpha = 0.5;
        ctx.beginPath();
        let pen = false;
        for (const p of pts) {
          if (!p) { pen = false; continue; }
          if (pen) ctx.lineTo(p[0], p[1]); else ctx.moveTo(p[0], p[1]);
          pen = true;
        }
        ctx.stroke();
        ctx.globalAlpha = 1;
      }
    }
    const depthOf = (C) => dot(sub(C, V.eye), V.f);
    const G = m.gt || D.gt;
    if (state.gt && G) {
      for (let c = 0; c < NCAM; c++) {
        items.push({ z: depthOf(G.C[c]), gt: true, c, R: G.R[c], C: G.C[c] });
      }
    }
    for (let c = 0; c < NCAM; c++) {
      items.push({ z: depthOf(now.poses[c].C), gt: false, c, R: now.poses[c].R,
        C: now.poses[c].C });
    }
    items.sort((a, b) => b.z - a.z); // painter's order: far first
    let drawn = 0;
    view.spots = [];
    for (const it of items) {
      const spots = drawFrustum(ctx, V, it.c, it.R, it.C, it.gt, !it.gt && state.photos, base);
      if (spots && !it.gt) {
        drawn++;
        view.spots.push([it.c, ...spots]);
      }
    }
    view.drawn = drawn;
  }
  function renderAll() {
    for (const v of views) render(v);
    document.getElementById("tval").textContent = state.t.toFixed(3);
    body.dataset.t = state.t.toFixed(3);
    body.dataset.drawn = views.map((v) => v.drawn).join(",");
  }

  // ---------------------------------------------------------------- camera facts
  function camText(cam) { // name, uncertainty and the method's facts, one per line
    const lines = [cam.name];
    if (cam.unc !== null && cam.unc !== undefined) lines.push(`\u00b1${cam.unc.toFixed(1)}\u00b0`);
    return lines.concat(cam.info ? cam.info.facts : []).join("\n");
  }
  function hover(view, e) { // tooltip of the camera whose centre or photo is nearest
    const r = view.canvas.getBoundingClientRect();
    const x = e.clientX - r.left, y = e.clientY - r.top;
    let best = -1, bd = 16 * 16;
    for (const [c, ...pts] of view.spots || []) {
      for (const p of pts) {
        const d = (p[0] - x) ** 2 + (p[1] - y) ** 2;
        if (d < bd) { bd = d; best = c; }
      }
    }
    view.tip.hidden = best < 0;
    if (best < 0) return;
    view.tip.textContent = camText(D.cameras[best]);
    view.tip.style.left = Math.min(x + 14, r.width - 160) + "px";
    view.tip.style.top = (y + 10) + "px";
  }
  const PROV = { geometry: "registered by geometry", flow: "placed by the flow" };
  function buildLegend() {
    const counts = { geometry: 0, flow: 0 };
    for (const cam of D.cameras) if (cam.info && cam.info.prov) counts[cam.info.prov]++;
    if (!D.cameras.some((cam) => cam.info)) return;
    body.dataset.provenance = `geometry:${counts.geometry},flow:${counts.flow}`;
    const el = document.getElementById("legend");
    const add = (cls, text) => {
      const m = document.createElement("span");
      m.className = "mark " + cls;
      el.appendChild(m);
      el.appendChild(document.createTextNode(text));
    };
    add("geometry", `solid, \u25cf filled centre: ${PROV.geometry} (${counts.geometry})`);
    add("flow", `dotted, \u25cb hollow centre, faded photo: ${PROV.flow} (${counts.flow})`);
    if (D.gt) add("gt", "dashed: ground truth");
    el.appendChild(document.createTextNode(` \u2014 point at a camera for its facts (${D.glossary}).`));
    el.hidden = false;
  }
  function stripEntry(cam) {
    const fig = document.createElement("div");
    fig.className = "thumb" + (cam.info && cam.info.prov ? " " + cam.info.prov : "");
    if (cam.info) fig.title = camText(cam);
    if (cam.thumb) {
      const im = document.createElement("img");
      im.src = cam.thumb; im.alt = cam.name; im.style.borderColor = cam.color;
      fig.appendChild(im);
    } else {
      const sw = document.createElement("div");
      sw.style.cssText = `width:40px;height:30px;margin:auto;border:4px solid ${cam.color}`;
      fig.appendChild(sw);
    }
    let txt = cam.name;
    if (cam.unc !== null && cam.unc !== undefined) txt += ` (\u00b1${cam.unc.toFixed(1)}\u00b0)`;
    fig.appendChild(document.createTextNode(txt));
    if (cam.info) {
      if (cam.info.prov) {
        const b = document.createElement("div");
        b.className = "badge " + cam.info.prov;
        b.textContent = cam.info.prov;
        fig.appendChild(b);
      }
      const facts = cam.info.facts.filter((f) => f !== PROV[cam.info.prov]);
      if (facts.length) {
        const f = document.createElement("div");
        f.className = "facts";
        f.textContent = facts.join("\n");
        fig.appendChild(f);
      }
    }
    return fig;
  }

  // ---------------------------------------------------------------- page
  function build() {
    document.getElementById("title").textContent = D.title;
    document.title = D.title;
    const main = document.getElementById("views");
    const hgt = Math.max(300, Math.min(560, Math.round(window.innerHeight * 0.62)));
    D.methods.forEach((m, k) => {
      const div = document.createElement("div");
      div.className = "view";
      div.style.height = hgt + "px";
      const canvas = document.createElement("canvas");
      const label = document.createElement("div");
      label.className = "label";
      label.textContent = m.name;
      const tip = document.createElement("div");
      tip.className = "tip"; tip.hidden = true;
      div.appendChild(canvas); div.appendChild(label); div.appendChild(tip);
      main.appendChild(div);
      const view = { canvas, tip, method: k, drawn: 0, spots: [] };
      views.push(view);
      let drag = null;
      canvas.addEventListener("pointerdown", (e) => {
        drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId);
      });
      canvas.addEventListener("pointermove", (e) => {
        if (!drag) { hover(view, e); return; }
        tip.hidden = true;
        state.yaw -= (e.clientX - drag[0]) * 0.01;
        state.pitch = Math.max(-1.45, Math.min(1.45, state.pitch + (e.clientY - drag[1]) * 0.01));
        drag = [e.clientX, e.clientY];
        renderAll();
      });
      canvas.addEventListener("pointerup", () => { drag = null; });
      canvas.addEventListener("pointerleave", () => { tip.hidden = true; });
      canvas.addEventListener("wheel", (e) => {
        e.preventDefault();
        state.dist *= Math.exp(e.deltaY * 0.001);
        renderAll();
      }, { passive: false });
    });
    const strip = document.getElementById("strip");
    D.cameras.forEach((cam) => strip.appendChild(stripEntry(cam)));
    buildLegend();
    document.getElementById("notes").textContent = (D.notes || []).join(" ");
    const slider = document.getElementById("time");
    slider.value = Math.round(state.t * 1000);
    slider.addEventListener("input", () => { state.t = slider.value / 1000; renderAll(); });
    for (const k of ["gt", "trail", "photos"]) {
      const box = document.getElementById("show" + k);
      box.checked = state[k];
      if (k === "gt" && !D.gt) { box.disabled = true; box.checked = false; }
      box.addEventListener("change", () => { state[k] = box.checked; renderAll(); });
    }
    document.getElementById("reset").addEventListener("click", () => {
      Object.assign(state, defaultView()); renderAll();
    });
    let playing = false;
    document.getElementById("play").addEventListener("click", () => {
      if (playing) { playing = false; return; }
      playing = true;
      if (state.t >= 1) state.t = 0;
      const start = performance.now(), t0 = state.t, dur = 3000 * (1 - t0);
      const tick = (now) => {
        if (!playing) return;
        state.t = Math.min(1, t0 + (1 - t0) * (now - start) / Math.max(dur, 1));
        slider.value = Math.round(state.t * 1000);
        renderAll();
        if (state.t < 1) requestAnimationFrame(tick); else playing = false;
      };
      requestAnimationFrame(tick);
    });
    window.addEventListener("resize", renderAll);
    window.addEventListener("hashchange", () => {
      const h = new URLSearchParams(location.hash.replace(/^#/, ""));
      if (h.has("t")) { state.t = Math.min(1, Math.max(0, parseFloat(h.get("t")) || 0)); }
      slider.value = Math.round(state.t * 1000);
      renderAll();
    });
  }

  function loadImages() {
    return Promise.all(D.cameras.map((cam, i) => new Promise((resolve, reject) => {
      if (!cam.thumb) { images[i] = null; resolve(); return; }
      const im = new Image();
      im.onload = () => { images[i] = im; resolve(); };
      im.onerror = () => reject(new Error("cannot decode the thumbnail of " + cam.name));
      im.src = cam.thumb;
    })));
  }

  try {
    build();
    loadImages().then(() => {
      renderAll();
      setStatus("ok");
      document.title = D.title + " [ok]";
    }).catch((e) => fail(e.message || String(e)));
  } catch (e) {
    fail(e.message || String(e));
  }
})();
