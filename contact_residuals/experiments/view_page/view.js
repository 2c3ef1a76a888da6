// The page script of contact_residuals' 3-D view: it loads the MeshCat scene embedded in the
// page, poses its nodes from the embedded frame data and draws the plots under the view.
// Coordinates of the data are the robot's world (z up); MeshCat's scene root turns them
// into three.js's y-up world.
(function () {
  "use strict";

  const status = document.getElementById("status");

  function bytesOf(id) {
    const text = document.getElementById(id).textContent.trim();
    const bin = atob(text);
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }

  const meta = JSON.parse(document.getElementById("view-meta").textContent);
  const raw = bytesOf("view-data");
  const all = new Float32Array(raw.buffer, raw.byteOffset, raw.byteLength / 4);
  function arr(name) {
    const [offset, size] = meta.index[name];
    return all.subarray(offset, offset + size);
  }

  // ------------------------------------------------------------------ the MeshCat viewer
  const paneEl = document.getElementById("meshcat-pane");
  // A software renderer (SwiftShader, llvmpipe: no GPU) draws about 10 frames/s with
  // multisampling and MeshCat's full-screen gradient background; without them, 60.
  function softwareGL() {
    try {
      const gl = document.createElement("canvas").getContext("webgl2");
      const info = gl && gl.getExtension("WEBGL_debug_renderer_info");
      const name = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : "";
      return /swiftshader|llvmpipe|softpipe|software/i.test(name);
    } catch (err) {
      return true;
    }
  }
  const software = softwareGL();
  let viewer;
  try {
    const renderer = new MeshCat.THREE.WebGLRenderer({ antialias: !software, alpha: false });
    paneEl.appendChild(renderer.domElement);
    viewer = new MeshCat.Viewer(paneEl, false, renderer); // no animation loop: ours below
    viewer.hide_background(); // no full-screen background quad: a clear colour
    renderer.setClearColor(0xe6e8ec);
  } catch (err) {
    status.textContent = "3-D view unavailable (WebGL): " + err;
    throw err;
  }
  // MeshCat sizes its canvas to the window height; this page gives it the pane's size.
  const baseSize = viewer.set_3d_pane_size.bind(viewer);
  viewer.set_3d_pane_size = function (w, h) {
    baseSize(w === undefined ? paneEl.clientWidth : w, h === undefined ? paneEl.clientHeight : h);
  };

  const scene = bytesOf("view-scene");
  const sceneView = new DataView(scene.buffer, scene.byteOffset, scene.byteLength);
  for (let pos = 0; pos < scene.length; ) {
    const size = sceneView.getUint32(pos, true);
    viewer.handle_command_bytearray(scene.slice(pos + 4, pos + 4 + size));
    pos += 4 + size;
  }
  function node(path) {
    return viewer.scene_tree.find(path).object;
  }

  const F = meta.frames;
  const NB = meta.nbodies;
  const frameTime = arr(meta.frame_time);
  const frameSample = arr(meta.frame_sample);
  const pose = arr("pose");
  const heat = arr("heat");
  const bodies = meta.bodies.map(function (b) {
    return {
      b: b,
      node: node(["meshcat", "robot", "b" + b]),
      material: node(["meshcat", "robot", "b" + b, "<object>"]).material,
    };
  });
  if (software) {
    // a matcap (shading looked up from the view-space normal, no lights) costs the software
    // renderer about a sixth less per frame than MeshCat's lit Lambert material
    const c = document.createElement("canvas");
    c.width = c.height = 128;
    const g = c.getContext("2d");
    const gr = g.createRadialGradient(50, 44, 4, 64, 64, 66);
    gr.addColorStop(0, "#ffffff");
    gr.addColorStop(0.55, "#c4c4c4");
    gr.addColorStop(1, "#585858");
    g.fillStyle = gr;
    g.fillRect(0, 0, 128, 128);
    const matcap = new MeshCat.THREE.CanvasTexture(c);
    for (const body of bodies) {
      const mesh = node(["meshcat", "robot", "b" + body.b, "<object>"]);
      body.material = new MeshCat.THREE.MeshMatcapMaterial({ matcap: matcap });
      mesh.material = body.material;
    }
  }
  const points = meta.points.map(function (p) {
    return { node: node(["meshcat", "markers", p.name]), at: arr(p.at) };
  });
  const arrows = meta.arrows.map(function (a) {
    return {
      node: node(["meshcat", "markers", a.name]),
      shaft: node(["meshcat", "markers", a.name, "shaft"]),
      head: node(["meshcat", "markers", a.name, "head"]),
      at: arr(a.at),
      vec: arr(a.vec),
      tip: a.tip,
      scale: meta.scales[a.unit],
    };
  });
  const estLink = meta.has_localization ? arr("est_link") : null;
  const estDetected = meta.has_localization ? arr("est_detected") : null;
  const c0 = meta.robot_rgb;
  const c1 = meta.hot_rgb;

  // camera: orbit about the base, looking at it from the front right
  (function () {
    const t = meta.camera_target;
    const d = 1.25 * Math.max(0.6, meta.height);
    const toThree = (x, y, z) => [x, z, -y]; // z-up world -> three.js y-up world
    viewer.controls.target.set(...toThree(t[0], t[1], t[2]));
    viewer.camera.position.set(...toThree(t[0] + 0.8 * d, t[1] - 1.0 * d, t[2] + 0.3 * d));
    viewer.controls.update();
    // a 6 m floor grid (MeshCat's is 20 m with 40 lines each way: lines are slow to draw in
    // software) around the robot
    const grid = new MeshCat.THREE.GridHelper(6, 24, 0x9a9a9a, 0xc4c4c4);
    grid.rotateX(Math.PI / 2);
    grid.position.set(Math.round(t[0]), Math.round(t[1]), 0);
    viewer.set_object(["Grid"], grid);
  })();

  // ------------------------------------------------------------------ posing
  function setBodies(f, g, s) {
    // pose at frame f blended towards frame g by s in [0, 1] (lerp, normalized quaternion lerp)
    for (let i = 0; i < bodies.length; i++) {
      const o = (f * NB + bodies[i].b) * 7;
      const p = (g * NB + bodies[i].b) * 7;
      const n = bodies[i].node;
      if (s === 0) {
        n.position.set(pose[o], pose[o + 1], pose[o + 2]);
        n.quaternion.set(pose[o + 3], pose[o + 4], pose[o + 5], pose[o + 6]);
      } else {
        const dot = pose[o + 3] * pose[p + 3] + pose[o + 4] * pose[p + 4] +
          pose[o + 5] * pose[p + 5] + pose[o + 6] * pose[p + 6];
        const sg = dot < 0 ? -s : s;
        const r = 1 - s;
        n.position.set(r * pose[o] + s * pose[p], r * pose[o + 1] + s * pose[p + 1],
          r * pose[o + 2] + s * pose[p + 2]);
        n.quaternion.set(r * pose[o + 3] + sg * pose[p + 3], r * pose[o + 4] + sg * pose[p + 4],
          r * pose[o + 5] + sg * pose[p + 5], r * pose[o + 6] + sg * pose[p + 6]).normalize();
      }
    }
  }

  function setMarkers(f) {
    for (let i = 0; i < bodies.length; i++) {
      const w = heat[f * NB + bodies[i].b];
      bodies[i].material.color.setRGB(c0[0] + w * (c1[0] - c0[0]), c0[1] + w * (c1[1] - c0[1]),
        c0[2] + w * (c1[2] - c0[2]));
    }
    for (const p of points) {
      const x = p.at[3 * f], y = p.at[3 * f + 1], z = p.at[3 * f + 2];
      p.node.visible = Number.isFinite(x) && Number.isFinite(y) && Number.isFinite(z);
      if (p.node.visible) p.node.position.set(x, y, z);
    }
    for (const a of arrows) {
      const vx = a.vec[3 * f], vy = a.vec[3 * f + 1], vz = a.vec[3 * f + 2];
      const norm = Math.hypot(vx, vy, vz);
      const L = norm * a.scale;
      const ok = Number.isFinite(L) && L > 0.004 && Number.isFinite(a.at[3 * f]);
      a.node.visible = ok;
      if (!ok) continue;
      const dx = vx / norm, dy = vy / norm, dz = vz / norm;
      const head = Math.min(0.3 * L, 0.06);
      const shaft = L - head;
      const k = a.tip ? -L : 0;
      a.node.position.set(a.at[3 * f] + k * dx, a.at[3 * f + 1] + k * dy, a.at[3 * f + 2] + k * dz);
      // rotation taking +y to the direction d: axis y × d, half-angle form
      if (dy < -0.999999) a.node.quaternion.set(1, 0, 0, 0);
      else a.node.quaternion.set(dz, 0, -dx, 1 + dy).normalize();
      a.shaft.position.set(0, shaft / 2, 0);
      a.shaft.scale.set(1, Math.max(shaft, 1e-4), 1);
      a.head.position.set(0, shaft + head / 2, 0);
      a.head.scale.set(1, head, 1);
    }
  }

  // ------------------------------------------------------------------ controls
  const slider = document.getElementById("slider");
  const playBtn = document.getElementById("play");
  const speedSel = document.getElementById("speed");
  const clock = document.getElementById("clock");
  const readout = document.getElementById("readout");
  slider.max = String(F - 1);
  const tStart = frameTime[0];
  const tEnd = frameTime[F - 1];

  let current = -1; // frame shown by the markers, plots and slider
  let tNow = tStart;
  let playing = false;
  let last = null;
  let speed = 1;

  function frameAt(t) {
    // last frame at or before t
    let lo = 0, hi = F - 1;
    if (t >= frameTime[hi]) return hi;
    while (hi - lo > 1) {
      const mid = (lo + hi) >> 1;
      if (frameTime[mid] <= t) lo = mid;
      else hi = mid;
    }
    return lo;
  }

  function fmt(x, digits) {
    return Number.isFinite(x) ? x.toFixed(digits) : "–";
  }

  function describe(f) {
    const parts = [];
    const k = 3 * f;
    if (meta.has_localization) {
      const p = points[0].at;
      const v = arrows[0].vec;
      if (Number.isFinite(p[k])) {
        parts.push("estimate: " + meta.est_links[estLink[f]] + ", |f| = " +
          fmt(Math.hypot(v[k], v[k + 1], v[k + 2]), 1) + " N");
      } else {
        parts.push(estDetected[f] ? "estimate: detected, not localized" : "estimate: no contact");
      }
    } else {
      parts.push("estimate without localization (estimate --localize)");
    }
    if (meta.has_truth) {
      meta.truth_links.forEach(function (link, j) {
        const p = points[(meta.has_localization ? 1 : 0) + j].at;
        const v = arrows[(meta.has_localization ? 1 : 0) + j].vec;
        if (Number.isFinite(p[k])) {
          let text = "truth: " + link + ", |f| = " + fmt(Math.hypot(v[k], v[k + 1], v[k + 2]), 1) +
            " N";
          if (meta.has_localization && Number.isFinite(points[0].at[k])) {
            const e = points[0].at;
            text += ", distance " + fmt(100 * Math.hypot(e[k] - p[k], e[k + 1] - p[k + 1],
              e[k + 2] - p[k + 2]), 1) + " cm";
          }
          parts.push(text);
        } else {
          parts.push("truth: no contact");
        }
      });
    }
    return parts.join("  |  ");
  }

  function show(f) {
    if (f !== current) {
      current = f;
      setMarkers(f);
      slider.value = String(f);
      readout.textContent = describe(f);
      drawCursors(frameTime[f]);
    }
    const text = "t = " + fmt(tNow, 2) + " s / " + fmt(tEnd, 2) + " s";
    if (clock.textContent !== text) clock.textContent = text;
  }

  function seek(t) {
    tNow = Math.min(Math.max(t, tStart), tEnd);
    const f = frameAt(tNow);
    setBodies(f, f, 0);
    show(f);
    viewer.set_dirty();
  }

  function setPlaying(on) {
    playing = on;
    last = null;
    intervals = [];
    playBtn.innerHTML = on ? "&#10074;&#10074; pause" : "&#9654; play";
    if (on && tNow >= tEnd) tNow = tStart;
  }

  slider.addEventListener("input", function () {
    seek(frameTime[Number(slider.value)]);
  });
  playBtn.addEventListener("click", function () {
    setPlaying(!playing);
  });
  speedSel.addEventListener("change", function () {
    speed = Number(speedSel.value);
  });
  document.addEventListener("keydown", function (ev) {
    if (ev.target && (ev.target.tagName === "SELECT" || ev.target.tagName === "INPUT") &&
      ev.key !== " ") return;
    if (ev.key === " ") {
      setPlaying(!playing);
      ev.preventDefault();
    } else if (ev.key === "ArrowRight" || ev.key === "ArrowLeft") {
      setPlaying(false);
      const f = Math.min(Math.max(current + (ev.key === "ArrowRight" ? 1 : -1), 0), F - 1);
      seek(frameTime[f]);
      ev.preventDefault();
    }
  });

  // ------------------------------------------------------------------ plots
  const plotTime = arr("plot_time");
  const plotsEl = document.getElementById("plots");
  const plots = meta.plots.map(function (spec) {
    const canvas = document.createElement("canvas");
    canvas.id = "plot-" + spec.id;
    plotsEl.appendChild(canvas);
    const series = spec.series.map(function (s) {
      return Object.assign({}, s, { data: arr(s.y) });
    });
    let lo = Infinity, hi = -Infinity;
    for (const s of series) {
      for (const y of s.data) {
        if (Number.isFinite(y)) {
          lo = Math.min(lo, y);
          hi = Math.max(hi, y);
        }
      }
    }
    if (spec.ymin !== undefined) lo = spec.ymin;
    if (spec.ymax !== undefined) hi = spec.ymax;
    if (!(hi > lo)) {
      lo = Number.isFinite(lo) ? lo - 1 : -1;
      hi = lo + 2;
    }
    const pad = spec.ymin === undefined ? 0.06 * (hi - lo) : 0;
    return { spec: spec, canvas: canvas, series: series, lo: lo - pad, hi: hi + pad,
      height: spec.height || 150, back: document.createElement("canvas") };
  });
  const M = { left: 62, right: 12, top: 20, bottom: 20 };

  function ticks(lo, hi, count) {
    const step0 = (hi - lo) / count;
    const mag = Math.pow(10, Math.floor(Math.log10(step0)));
    const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= step0) || 10 * mag;
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9 * step; v += step) out.push(v);
    return out;
  }

  function xOf(p, t, w) {
    return M.left + (t - tStart) / Math.max(tEnd - tStart, 1e-9) * (w - M.left - M.right);
  }
  function yOf(p, y) {
    return M.top + (p.hi - y) / (p.hi - p.lo) * (p.height - M.top - M.bottom);
  }

  function drawBack(p) {
    const dpr = window.devicePixelRatio || 1;
    const w = p.canvas.clientWidth || plotsEl.clientWidth || 800; // CSS pixels
    p.w = w;
    for (const c of [p.canvas, p.back]) {
      c.width = Math.round(w * dpr);
      c.height = Math.round(p.height * dpr);
    }
    p.canvas.style.height = p.height + "px";
    const g = p.back.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#fff";
    g.fillRect(0, 0, w, p.height);
    g.font = "11px system-ui, sans-serif";
    g.strokeStyle = "#e4e4e4";
    g.fillStyle = "#555";
    g.lineWidth = 1;
    g.textAlign = "right";
    g.textBaseline = "middle";
    const yt = p.spec.id === "flag" ? [0, 1] : ticks(p.lo, p.hi, 4);
    for (const v of yt) {
      const y = yOf(p, v);
      g.beginPath();
      g.moveTo(M.left, y);
      g.lineTo(w - M.right, y);
      g.stroke();
      g.fillText(p.spec.id === "flag" ? (v ? "yes" : "no") : String(+v.toPrecision(6)), M.left - 4, y);
    }
    g.textAlign = "center";
    g.textBaseline = "top";
    for (const v of ticks(tStart, tEnd, 10)) {
      const x = xOf(p, v, w);
      g.beginPath();
      g.moveTo(x, M.top);
      g.lineTo(x, p.height - M.bottom);
      g.stroke();
      g.fillText(String(+v.toPrecision(6)), x, p.height - M.bottom + 3);
    }
    g.save();
    g.beginPath();
    g.rect(M.left, M.top - 2, w - M.left - M.right, p.height - M.top - M.bottom + 4);
    g.clip();
    for (const s of p.series) {
      g.strokeStyle = s.color;
      g.lineWidth = s.width;
      g.setLineDash(s.dash ? [5, 3] : []);
      g.beginPath();
      let pen = false;
      for (let i = 0; i < s.data.length; i++) {
        const y = s.data[i];
        if (!Number.isFinite(y)) {
          pen = false;
          continue;
        }
        const X = xOf(p, plotTime[i], w), Y = yOf(p, y);
        if (pen) g.lineTo(X, Y);
        else g.moveTo(X, Y);
        pen = true;
      }
      g.stroke();
    }
    g.restore();
    g.setLineDash([]);
    g.textAlign = "left";
    g.textBaseline = "alphabetic";
    g.fillStyle = "#222";
    g.font = "bold 12px system-ui, sans-serif";
    const title = p.spec.title + (p.spec.unit ? " (" + p.spec.unit + ")" : "");
    g.fillText(title, M.left, 14);
    let x = M.left + g.measureText(title).width + 30;
    g.font = "11px system-ui, sans-serif";
    for (const s of p.series) {
      if (!s.legend) continue;
      g.strokeStyle = s.color;
      g.lineWidth = 2;
      g.setLineDash(s.dash ? [5, 3] : []);
      g.beginPath();
      g.moveTo(x, 10);
      g.lineTo(x + 18, 10);
      g.stroke();
      g.setLineDash([]);
      g.fillStyle = "#333";
      g.fillText(s.label, x + 22, 14);
      x += 36 + g.measureText(s.label).width;
    }
  }

  // the time cursor is one element over all plots, moved by the compositor (redrawing the
  // plots' canvases at every frame costs a software renderer a few ms per frame)
  const cursor = document.createElement("div");
  cursor.id = "cursor";
  plotsEl.appendChild(cursor);
  function drawCursors(t) {
    if (!plots.length) return;
    const x = plots[0].canvas.offsetLeft + xOf(plots[0], t, plots[0].w);
    cursor.style.transform = "translateX(" + x.toFixed(1) + "px)";
  }

  function layoutPlots() {
    for (const p of plots) {
      drawBack(p);
      const g = p.canvas.getContext("2d");
      g.drawImage(p.back, 0, 0);
    }
    if (plots.length) {
      const first = plots[0].canvas, lastPlot = plots[plots.length - 1].canvas;
      cursor.style.top = first.offsetTop + M.top - 2 + "px";
      cursor.style.height = lastPlot.offsetTop + lastPlot.offsetHeight - M.bottom -
        first.offsetTop - M.top + 4 + "px";
    }
    drawCursors(frameTime[Math.max(current, 0)]);
  }

  for (const p of plots) {
    const seekAt = function (ev) {
      const r = p.canvas.getBoundingClientRect();
      const u = (ev.clientX - r.left - M.left) / (r.width - M.left - M.right);
      setPlaying(false);
      seek(tStart + Math.min(Math.max(u, 0), 1) * (tEnd - tStart));
    };
    p.canvas.addEventListener("mousedown", function (ev) {
      seekAt(ev);
      const move = (e) => seekAt(e);
      const up = () => {
        window.removeEventListener("mousemove", move);
        window.removeEventListener("mouseup", up);
      };
      window.addEventListener("mousemove", move);
      window.addEventListener("mouseup", up);
    });
  }
  window.addEventListener("resize", layoutPlots);

  // ------------------------------------------------------------------ legend
  (function () {
    const col = meta.colors;
    const hex = (c) => "rgb(" + c.map((v) => Math.round(255 * v)).join(",") + ")";
    const per = (scale, unit, ref) =>
      scale > 0 ? " (" + fmt(scale * ref, 2) + " m per " + ref + " " + unit + ")" : "";
    const rows = [
      "links: <span class='grad' style='background:linear-gradient(90deg," + hex(c0) + "," +
        hex(c1) + ")'></span>|r_int| of their joint, 0 to " + fmt(meta.r_int_max, 1) + " N·m",
    ];
    const sw = (c, text) => "<span class='sw' style='background:" + c + "'></span>" + text;
    if (meta.has_localization) rows.push(sw(col.estimate, "estimated contact point and force"));
    if (meta.has_truth) rows.push(sw(col.truth, "true contact point and force"));
    rows.push(sw(col.r_ext_force, "r_ext force at the base" + per(meta.scales.contact, "N", 100)));
    rows.push(sw(col.r_ext_moment, "r_ext moment at the base" + per(meta.scales.moment, "N·m", 10)));
    if (meta.ft_frames.length) rows.push(sw(col.ft, "F/T forces" + per(meta.scales.ft, "N", 1000)));
    if ((meta.foot_frames || []).length)
      rows.push(sw(col.foot, "estimated foot forces" + per(meta.scales.ft, "N", 1000)));
    document.getElementById("legend").innerHTML = rows.join("<br>");
  })();

  // ------------------------------------------------------------------ loop and statistics
  const stats = { renders: 0, playFrames: [], readyMs: null, resolution: () => 1 };
  function render() {
    viewer.render();
    stats.renders++;
  }

  // Adaptive resolution on software renderers: while playing below 30 frames/s the canvas
  // renders at 3/4, then 1/2 of its pixels; a paused view renders at full resolution.
  const fullRatio = window.devicePixelRatio || 1;
  const adaptive = software && !/[?&]full-resolution\b/.test(location.search);
  let playRatio = 1;
  let intervals = [];
  function setRatio(r) {
    if (viewer.renderer.getPixelRatio() !== r) {
      viewer.renderer.setPixelRatio(r);
      viewer.set_3d_pane_size();
    }
  }
  function adapt(now) {
    if (!adaptive || last === null) return;
    intervals.push(now - last);
    if (intervals.length < 20) return;
    const mean = intervals.reduce((a, b) => a + b, 0) / intervals.length;
    intervals = [];
    if (mean > 1000 / 30 && playRatio > 0.5) {
      playRatio -= 0.25;
      setRatio(fullRatio * playRatio);
    }
  }
  stats.resolution = () => viewer.renderer.getPixelRatio() / fullRatio;

  function loop(now) {
    requestAnimationFrame(loop);
    setRatio(playing ? fullRatio * playRatio : fullRatio);
    if (playing) {
      adapt(now);
      if (last !== null) tNow += ((now - last) / 1000) * speed;
      last = now;
      if (tNow > tEnd) tNow = tStart; // loop
      const f = frameAt(tNow);
      const g = Math.min(f + 1, F - 1);
      const s = g > f ? (tNow - frameTime[f]) / (frameTime[g] - frameTime[f]) : 0;
      setBodies(f, g, Math.min(Math.max(s, 0), 1));
      show(f);
      viewer.set_dirty();
      stats.playFrames.push(now);
      if (stats.playFrames.length > 2000) stats.playFrames.shift();
    }
    if (viewer.needs_render) render();
  }

  viewer.set_3d_pane_size();
  layoutPlots();
  seek(tStart);
  render();
  stats.readyMs = performance.now();
  requestAnimationFrame(loop);

  // for tests and measurements (headless browsers)
  window.viewPage = {
    meta: meta,
    viewer: viewer,
    frames: F,
    frame: () => current,
    time: () => tNow,
    sample: (f) => frameSample[f],
    seek: seek,
    setFrame: (f) => seek(frameTime[f]),
    play: () => setPlaying(true),
    pause: () => setPlaying(false),
    playing: () => playing,
    setSpeed: (v) => {
      speed = v;
    },
    bodyPosition: (b) => {
      const o = bodies.find((x) => x.b === b);
      return o ? [o.node.position.x, o.node.position.y, o.node.position.z] : null;
    },
    image: () => viewer.capture_image(),
    stats: function () {
      const t = stats.playFrames;
      const n = t.length;
      const fps = n > 1 ? (1000 * (n - 1)) / (t[n - 1] - t[0]) : null;
      return { readyMs: stats.readyMs, renders: stats.renders, playFrames: n, fps: fps,
        resolution: stats.resolution() };
    },
    resetStats: () => {
      stats.playFrames = [];
    },
  };
  window.viewReady = true;
})();
