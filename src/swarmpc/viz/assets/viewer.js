/* swarmpc viewer: plays one run folder's recording in a three.js scene, with two curve charts.
 *
 * Reads the JSON in #swarmpc-data (written by swarmpc.viz.viewer). Coordinates there are already
 * three.js world axes: X = east (NED y), Y = up (-z), Z = south (-x). Arrays are packed as
 * little-endian int16 (value = offset + scale * q) or uint8, base64-encoded.
 *
 * window.swarmpcViewer exposes the state for tests: positions() returns the agents' centres as
 * drawn, in the run's NED coordinates [x, y, z].
 */
(function () {
  "use strict";
  const data = JSON.parse(document.getElementById("swarmpc-data").textContent);
  const $ = (id) => document.getElementById(id);

  function bytesOf(b64) {
    const bin = atob(b64);
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }
  function unpackFloat(p) {
    const q = new Int16Array(bytesOf(p.b64).buffer);
    const out = new Float32Array(q.length);
    for (let i = 0; i < q.length; i++) out[i] = p.offset + p.scale * q[i];
    return out;
  }
  const unpackU8 = (p) => bytesOf(p.b64);

  const F = data.nFrames, N = data.n, M = data.obstacles.radii.length, H = data.horizon, R = data.nRef;
  const pos = unpackFloat(data.pos);            // (F, N, 3)
  const plans = unpackFloat(data.plans);        // (F, N, H, 3)
  const ref = unpackFloat(data.ref);            // (F, R, 3)
  const obsCenters = M ? unpackFloat(data.obstacles.centers) : new Float32Array(0);  // (F, M, 3)
  const obsFlags = M ? unpackU8(data.obstacles.flags) : new Uint8Array(0);          // (F, M): 1 shown, 2 sensed now
  const curveRef = unpackFloat(data.curves.ref);                                     // (F, N)
  const curveSep = data.curves.sep ? unpackFloat(data.curves.sep) : null;            // (F, N)

  $("title").textContent = data.name + ": " + N + (N === 1 ? " agent" : " agents");
  $("desc").textContent = data.description;
  document.title = "swarmpc viewer: " + data.name;
  if (!M) $("legend-obs").style.display = "none";
  document.querySelector("#legend i.dot").style.background = data.colors[0];
  $("legend-agent").textContent = "agent (sphere, r = " + data.radius + " m)";
  $("agents").innerHTML = data.colors.map((c, i) => '<span style="--c:' + c + '">' + i + "</span>").join("");

  // -- scene ------------------------------------------------------------------------------
  const host = $("scene");
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true });
  } catch (err) {
    $("error").style.display = "block";
    $("error").textContent = "This browser could not start WebGL, which the 3D view needs: " + err.message;
    console.warn(err);
    return;
  }
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  host.insertBefore(renderer.domElement, host.firstChild);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xf4f5f7);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8a8a, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.8);
  sun.position.set(-0.5, 1.0, 0.4);
  scene.add(sun);

  const lo = new THREE.Vector3(...data.bounds.min), hi = new THREE.Vector3(...data.bounds.max);
  const center = lo.clone().add(hi).multiplyScalar(0.5);
  const span = Math.max(hi.x - lo.x, hi.y - lo.y, hi.z - lo.z, 1);
  const camera = new THREE.PerspectiveCamera(40, 1, span / 500, span * 50);
  const controls = new THREE.OrbitControls(camera, renderer.domElement);
  const fit = 0.5 * hi.distanceTo(lo) / Math.sin((camera.fov / 2) * Math.PI / 180);  // bounding sphere in view
  function resetView() {
    camera.position.copy(center).addScaledVector(new THREE.Vector3(0.5, 0.55, 0.67).normalize(), 0.8 * fit);
    controls.target.copy(center);
    controls.update();
  }
  resetView();

  const ground = Math.min(0, lo.y);
  const gridSize = Math.ceil(Math.max(hi.x - lo.x, hi.z - lo.z) / 2 + 1) * 2;
  const grid = new THREE.GridHelper(gridSize, gridSize, 0x9a9a9a, 0xd6d6d6);
  grid.position.set(Math.round(center.x), ground, Math.round(center.z));
  scene.add(grid);
  const arrowAt = new THREE.Vector3(lo.x, ground, hi.z);  // the south-west corner, in front of the camera
  const arrowLen = Math.max(1, span / 8);
  [[new THREE.Vector3(1, 0, 0), 0xd62728], [new THREE.Vector3(0, 0, -1), 0x2ca02c], [new THREE.Vector3(0, 1, 0), 0x1f5fbf]]
    .forEach(([dir, color]) => scene.add(new THREE.ArrowHelper(dir, arrowAt, arrowLen, color, arrowLen / 5, arrowLen / 10)));

  function line(points, material) {
    const geom = new THREE.BufferGeometry();
    geom.setAttribute("position", new THREE.BufferAttribute(points, 3));
    const obj = new THREE.Line(geom, material);
    obj.frustumCulled = false;
    return obj;
  }
  function column(src, stride, offset, count) {  // points src[f * stride + offset .. +3] for f < count
    const out = new Float32Array(count * 3);
    for (let f = 0; f < count; f++) out.set(src.subarray(f * stride + offset, f * stride + offset + 3), f * 3);
    return out;
  }

  const sphere = new THREE.SphereGeometry(1, 32, 20);
  const disc = new THREE.CircleGeometry(1, 28).rotateX(-Math.PI / 2);
  const shadowMaterial = new THREE.MeshBasicMaterial({ color: 0x000000, transparent: true, opacity: 0.18, depthWrite: false });
  const agents = [], shadows = [], trails = [], horizons = [], horizonDots = [];
  for (let i = 0; i < N; i++) {
    const color = new THREE.Color(data.colors[i]);
    const body = new THREE.Mesh(sphere, new THREE.MeshLambertMaterial({ color }));
    body.scale.setScalar(data.radius);
    agents.push(body); scene.add(body);
    const shadow = new THREE.Mesh(disc, shadowMaterial);
    shadow.scale.setScalar(data.radius);
    shadows.push(shadow); scene.add(shadow);
    const trail = line(column(pos, N * 3, i * 3, F), new THREE.LineBasicMaterial({ color, transparent: true, opacity: 0.6 }));
    trails.push(trail); scene.add(trail);
    const plan = line(new Float32Array(H * 3), new THREE.LineBasicMaterial({ color }));
    horizons.push(plan); scene.add(plan);
    const dots = new THREE.Points(plan.geometry, new THREE.PointsMaterial({ color, size: 4, sizeAttenuation: false }));
    dots.frustumCulled = false;
    horizonDots.push(dots); scene.add(dots);
  }
  const refMaterial = new THREE.LineDashedMaterial({ color: 0x333333, dashSize: span / 120, gapSize: span / 160, transparent: true, opacity: 0.7 });
  const refMarkers = [];
  for (let r = 0; r < R; r++) {
    const path = line(column(ref, R * 3, r * 3, F), refMaterial);
    path.computeLineDistances();
    scene.add(path);
    const marker = new THREE.Mesh(new THREE.OctahedronGeometry(data.radius * 0.55), new THREE.MeshBasicMaterial({ color: 0x111111 }));
    refMarkers.push(marker); scene.add(marker);
  }
  const obstacles = [];
  for (let m = 0; m < M; m++) {
    const body = new THREE.Mesh(sphere, new THREE.MeshLambertMaterial({ color: 0x8c8c8c, transparent: true, opacity: 0.5, depthWrite: false }));
    body.scale.setScalar(data.obstacles.radii[m]);
    obstacles.push(body); scene.add(body);
  }

  // -- charts -----------------------------------------------------------------------------
  function makeChart(canvas, values, threshold) {
    const pad = { l: 40, r: 8, t: 8, b: 24 };
    let cache = null, w = 0, h = 0, ymax = threshold || 0;
    for (let k = 0; k < values.length; k++) if (isFinite(values[k])) ymax = Math.max(ymax, values[k]);
    ymax = ymax > 0 ? ymax * 1.05 : 1;
    const tEnd = data.t[F - 1] || 1;
    const xOf = (t) => pad.l + (w - pad.l - pad.r) * t / tEnd;
    const yOf = (v) => h - pad.b - (h - pad.t - pad.b) * Math.min(v, ymax) / ymax;
    function paintStatic() {
      const ratio = window.devicePixelRatio || 1;
      w = canvas.clientWidth; h = canvas.clientHeight;
      cache = document.createElement("canvas");
      cache.width = canvas.width = Math.round(w * ratio);
      cache.height = canvas.height = Math.round(h * ratio);
      const g = cache.getContext("2d");
      g.scale(ratio, ratio);
      g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
      g.strokeStyle = "#e3e3e3"; g.fillStyle = "#555"; g.font = "11px system-ui, sans-serif"; g.lineWidth = 1;
      const step = niceStep(ymax / 4);
      for (let v = 0; v <= ymax; v += step) {
        g.beginPath(); g.moveTo(pad.l, yOf(v)); g.lineTo(w - pad.r, yOf(v)); g.stroke();
        g.textAlign = "right"; g.fillText(v.toFixed(step < 1 ? 1 : 0), pad.l - 4, yOf(v) + 4);
      }
      const tStep = niceStep(tEnd / 6);
      g.textAlign = "center";
      for (let t = 0; t <= tEnd + 1e-9; t += tStep) g.fillText(t.toFixed(tStep < 1 ? 1 : 0), xOf(t), h - 8);
      g.textAlign = "left"; g.fillText("t (s)", 2, h - 8);
      for (let i = 0; i < N; i++) {
        g.strokeStyle = data.colors[i]; g.lineWidth = 1.3; g.beginPath();
        for (let f = 0; f < F; f++) {
          const x = xOf(data.t[f]), y = yOf(values[f * N + i]);
          if (f === 0) g.moveTo(x, y); else g.lineTo(x, y);
        }
        g.stroke();
      }
      if (threshold) {
        g.strokeStyle = "#c00"; g.setLineDash([5, 4]); g.beginPath();
        g.moveTo(pad.l, yOf(threshold)); g.lineTo(w - pad.r, yOf(threshold)); g.stroke(); g.setLineDash([]);
      }
    }
    function draw(f) {
      if (!cache || canvas.clientWidth !== w || canvas.clientHeight !== h) paintStatic();
      const ctx = canvas.getContext("2d"), ratio = canvas.width / w;
      ctx.setTransform(1, 0, 0, 1, 0, 0);
      ctx.drawImage(cache, 0, 0);
      ctx.scale(ratio, ratio);
      const x = xOf(data.t[f]);
      ctx.strokeStyle = "#111"; ctx.lineWidth = 1.2;
      ctx.beginPath(); ctx.moveTo(x, pad.t); ctx.lineTo(x, h - pad.b); ctx.stroke();
      for (let i = 0; i < N; i++) {
        ctx.fillStyle = data.colors[i];
        ctx.beginPath(); ctx.arc(x, yOf(values[f * N + i]), 3, 0, 2 * Math.PI); ctx.fill();
      }
    }
    function seek(ev) {
      const rect = canvas.getBoundingClientRect();
      const t = (ev.clientX - rect.left - pad.l) / (rect.width - pad.l - pad.r) * tEnd;
      setFrame(frameAt(t)); pause();
    }
    canvas.addEventListener("pointerdown", (ev) => { seek(ev); canvas.setPointerCapture(ev.pointerId); });
    canvas.addEventListener("pointermove", (ev) => { if (ev.buttons) seek(ev); });
    return { draw };
  }
  function niceStep(raw) {
    const p = Math.pow(10, Math.floor(Math.log10(raw || 1)));
    const m = raw / p;
    return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
  }
  const charts = [makeChart($("chart-ref"), curveRef, 0)];
  if (curveSep) charts.push(makeChart($("chart-sep"), curveSep, data.sepThreshold));
  else $("chart-sep").previousElementSibling.textContent = "Distance to nearest agent: one agent only";

  // -- state ------------------------------------------------------------------------------
  const slider = $("slider"), playButton = $("play"), speedSelect = $("speed");
  const showPlans = $("show-plans"), showTrails = $("show-trails");
  slider.max = String(F - 1);
  let frame = 0, playing = false, simTime = 0, lastTick = null;
  const frameAt = (t) => {
    let f = Math.round(t / data.frameDt);
    return Math.max(0, Math.min(F - 1, f));
  };

  function setFrame(f) {
    frame = Math.max(0, Math.min(F - 1, f | 0));
    simTime = data.t[frame];
    slider.value = String(frame);
    for (let i = 0; i < N; i++) {
      const o = (frame * N + i) * 3;
      agents[i].position.set(pos[o], pos[o + 1], pos[o + 2]);
      shadows[i].position.set(pos[o], ground + 0.01, pos[o + 2]);
      trails[i].geometry.setDrawRange(0, frame + 1);
      const attr = horizons[i].geometry.getAttribute("position");
      attr.array.set(plans.subarray((frame * N + i) * H * 3, (frame * N + i + 1) * H * 3));
      attr.needsUpdate = true;
    }
    for (let r = 0; r < R; r++) {
      const o = (frame * R + r) * 3;
      refMarkers[r].position.set(ref[o], ref[o + 1], ref[o + 2]);
    }
    for (let m = 0; m < M; m++) {
      const flag = obsFlags[frame * M + m], o = (frame * M + m) * 3;
      obstacles[m].visible = (flag & 1) !== 0;
      obstacles[m].material.opacity = (flag & 2) ? 0.6 : 0.35;
      obstacles[m].position.set(obsCenters[o], obsCenters[o + 1], obsCenters[o + 2]);
    }
    $("clock").textContent = "t = " + data.t[frame].toFixed(2) + " s / " + data.t[F - 1].toFixed(2) + " s";
    charts.forEach((c) => c.draw(frame));
    requestRender();
  }
  function applyToggles() {
    horizons.forEach((o, i) => { o.visible = showPlans.checked; horizonDots[i].visible = showPlans.checked; });
    trails.forEach((o) => { o.visible = showTrails.checked; });
    requestRender();
  }
  function play() {
    if (frame >= F - 1) setFrame(0);
    playing = true; lastTick = null; playButton.textContent = "Pause";
    requestRender();
  }
  function pause() { playing = false; playButton.textContent = "Play"; }

  playButton.addEventListener("click", () => (playing ? pause() : play()));
  slider.addEventListener("input", () => { pause(); setFrame(Number(slider.value)); });
  showPlans.addEventListener("change", applyToggles);
  showTrails.addEventListener("change", applyToggles);
  $("reset-view").addEventListener("click", () => { resetView(); requestRender(); });
  controls.addEventListener("change", requestRender);
  document.addEventListener("keydown", (ev) => {
    if (ev.target.tagName === "INPUT" && ev.target.type !== "checkbox") return;
    if (ev.code === "Space") { ev.preventDefault(); playing ? pause() : play(); }
  });

  // -- rendering loop: draws only when something changed or while playing -------------------
  let renderQueued = false;
  function requestRender() {
    if (!renderQueued) { renderQueued = true; requestAnimationFrame(tick); }
  }
  function resize() {
    const w = host.clientWidth, h = host.clientHeight;
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
    charts.forEach((c) => c.draw(frame));
    requestRender();
  }
  function tick(now) {
    renderQueued = false;
    if (playing) {
      if (lastTick !== null) {
        simTime += (now - lastTick) / 1000 * Number(speedSelect.value);
        const f = frameAt(simTime);
        if (f >= F - 1) { setFrame(F - 1); pause(); } else if (f !== frame) { const t = simTime; setFrame(f); simTime = t; }
      }
      lastTick = now;
      requestRender();
    }
    renderer.render(scene, camera);
  }
  window.addEventListener("resize", resize);

  resize();
  applyToggles();
  setFrame(0);

  window.swarmpcViewer = {
    nFrames: F,
    frame: () => frame,
    time: () => data.t[frame],
    playing: () => playing,
    setFrame: (f) => { pause(); setFrame(f); },
    play, pause,
    positions: () => agents.map((a) => [-a.position.z, a.position.x, -a.position.y]),
  };
})();
