// elmp trajectory viewer: a small WebGL2 renderer for the page written by elmp.viz.html.
// It reads the JSON document in <script id="elmp-data">, draws the robot's link meshes at the
// per-waypoint poses computed in Python (elmp's FK), the scene and tool primitives, the target
// ghost and axes, and optionally the collision spheres. No network access, no dependencies.
// Mouse: left drag orbits, right drag (or shift + left) pans, wheel zooms. Keys: space plays or
// pauses, left / right arrows step, [ / ] switch problem. URL hash options: #view=I&frame=N
// (shown paused at waypoint N, or "last"), #spheres=1, #ui=0 (hide the controls), #az=DEG&el=DEG
// (camera azimuth from +x towards +y, elevation).
(function () {
  'use strict';
  const DATA = JSON.parse(document.getElementById('elmp-data').textContent);
  const COL = DATA.colours;
  const canvas = document.getElementById('elmp-canvas');
  const gl = canvas.getContext('webgl2', { alpha: false, antialias: true, preserveDrawingBuffer: true });
  if (!gl) {
    document.getElementById('elmp-error').textContent = 'This browser has no WebGL2: the viewer cannot draw.';
    return;
  }

  // ------------------------------------------------------------------ data decoding
  function b64(s, Type) {
    const bin = atob(s);
    const u8 = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) u8[i] = bin.charCodeAt(i);
    return new Type(u8.buffer);
  }
  // 12 floats (rows of [R | t]) at offset o -> column-major 4x4
  function rows12(a, o) {
    return new Float32Array([
      a[o], a[o + 4], a[o + 8], 0, a[o + 1], a[o + 5], a[o + 9], 0,
      a[o + 2], a[o + 6], a[o + 10], 0, a[o + 3], a[o + 7], a[o + 11], 1]);
  }

  // ------------------------------------------------------------------ 4x4 maths (column-major)
  function mul(a, b) {
    const o = new Float32Array(16);
    for (let c = 0; c < 4; c++) {
      for (let r = 0; r < 4; r++) {
        let s = 0;
        for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
    }
    return o;
  }
  function perspective(fovy, aspect, near, far) {
    const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
  }
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function lookAt(eye, target, up) {
    const z = norm(sub(eye, target)), x = norm(cross(up, z)), y = cross(z, x);
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
      -dot(x, eye), -dot(y, eye), -dot(z, eye), 1]);
  }
  const IDENTITY = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);

  // ------------------------------------------------------------------ shaders
  const VS = `#version 300 es
  uniform mat4 uMVP; uniform mat4 uMV;
  in vec3 aPos; out vec3 vView;
  void main() { vec4 p = vec4(aPos, 1.0); vView = (uMV * p).xyz; gl_Position = uMVP * p; gl_PointSize = 3.0; }`;
  // flat shading from screen-space derivatives: no normals needed, any scale works
  const FS = `#version 300 es
  precision highp float;
  uniform vec4 uColour; uniform float uLit;
  in vec3 vView; out vec4 outColour;
  void main() {
    if (uLit < 0.5) { outColour = uColour; return; }
    vec3 n = normalize(cross(dFdx(vView), dFdy(vView)));
    float key = abs(dot(n, normalize(vec3(0.35, 0.55, 0.75))));
    float fill = abs(dot(n, normalize(vec3(-0.6, -0.2, 0.75))));
    outColour = vec4(uColour.rgb * (0.32 + 0.5 * key + 0.18 * fill), uColour.a);
  }`;
  function shader(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  const prog = gl.createProgram();
  gl.attachShader(prog, shader(gl.VERTEX_SHADER, VS));
  gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, FS));
  gl.bindAttribLocation(prog, 0, 'aPos');
  gl.linkProgram(prog);
  if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
  const U = {
    mvp: gl.getUniformLocation(prog, 'uMVP'), mv: gl.getUniformLocation(prog, 'uMV'),
    colour: gl.getUniformLocation(prog, 'uColour'), lit: gl.getUniformLocation(prog, 'uLit'),
  };

  // ------------------------------------------------------------------ geometry
  function geometry(positions, indices, mode) {
    const wide = indices instanceof Uint32Array;
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    const vb = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, vb);
    gl.bufferData(gl.ARRAY_BUFFER, positions, gl.STATIC_DRAW);
    gl.enableVertexAttribArray(0);
    gl.vertexAttribPointer(0, 3, gl.FLOAT, false, 0, 0);
    const ib = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, indices, gl.STATIC_DRAW);
    gl.bindVertexArray(null);
    return { vao: vao, count: indices.length, mode: mode === undefined ? gl.TRIANGLES : mode,
      type: wide ? gl.UNSIGNED_INT : gl.UNSIGNED_SHORT };
  }
  function unitBox() {
    const p = [], idx = [];
    for (let i = 0; i < 8; i++) p.push(i & 1 ? 1 : -1, i & 2 ? 1 : -1, i & 4 ? 1 : -1);
    const quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    for (const q of quads) idx.push(q[0], q[1], q[2], q[0], q[2], q[3]);
    return geometry(new Float32Array(p), new Uint32Array(idx));
  }
  function unitCylinder(n) {
    const p = [0, 0, -1, 0, 0, 1], idx = [];
    for (let i = 0; i < n; i++) {
      const a = 2 * Math.PI * i / n;
      p.push(Math.cos(a), Math.sin(a), -1, Math.cos(a), Math.sin(a), 1);
    }
    for (let i = 0; i < n; i++) {
      const j = (i + 1) % n, b0 = 2 + 2 * i, t0 = b0 + 1, b1 = 2 + 2 * j, t1 = b1 + 1;
      idx.push(b0, b1, t1, b0, t1, t0, 0, b1, b0, 1, t0, t1);
    }
    return geometry(new Float32Array(p), new Uint32Array(idx));
  }
  function unitSphere(nu, nv) {
    const p = [], idx = [];
    for (let v = 0; v <= nv; v++) {
      const th = Math.PI * v / nv;
      for (let u = 0; u <= nu; u++) {
        const ph = 2 * Math.PI * u / nu;
        p.push(Math.sin(th) * Math.cos(ph), Math.sin(th) * Math.sin(ph), Math.cos(th));
      }
    }
    for (let v = 0; v < nv; v++) {
      for (let u = 0; u < nu; u++) {
        const a = v * (nu + 1) + u, b = a + nu + 1;
        idx.push(a, b, a + 1, a + 1, b, b + 1);
      }
    }
    return geometry(new Float32Array(p), new Uint32Array(idx));
  }
  function lines(segments) {  // [[x0,y0,z0,x1,y1,z1], ...]
    const p = new Float32Array(segments.flat()), idx = new Uint32Array(p.length / 3);
    for (let i = 0; i < idx.length; i++) idx[i] = i;
    return geometry(p, idx, gl.LINES);
  }
  function points(p) {  // Float32Array of x, y, z
    const idx = new Uint32Array(p.length / 3);
    for (let i = 0; i < idx.length; i++) idx[i] = i;
    return geometry(p, idx, gl.POINTS);
  }
  const UNIT = { box: unitBox(), cylinder: unitCylinder(40), sphere: unitSphere(28, 16) };
  const LOW_SPHERE = unitSphere(16, 10);
  function gridGeometry(lo, hi, step) {
    const segs = [];
    for (let x = Math.ceil(lo[0] / step) * step; x <= hi[0] + 1e-9; x += step) segs.push([x, lo[1], 0, x, hi[1], 0]);
    for (let y = Math.ceil(lo[1] / step) * step; y <= hi[1] + 1e-9; y += step) segs.push([lo[0], y, 0, hi[0], y, 0]);
    return lines(segs);
  }
  // the target's axes start a little off its origin: where they met, antialiasing would mix red, green and
  // blue into every other hue (the scene's included)
  const AXES = [lines([[0.12, 0, 0, 1, 0, 0]]), lines([[0, 0.12, 0, 0, 1, 0]]), lines([[0, 0, 0.12, 0, 0, 1]])];

  const LINKS = DATA.robot.links.map(function (l) {
    if (!l.vertices) return null;
    return geometry(b64(l.vertices, Float32Array), b64(l.faces, l.index_bytes === 2 ? Uint16Array : Uint32Array));
  });
  const TCP = DATA.robot.links.length - 1;
  const ROBOT_SPHERES = DATA.robot.spheres;  // [[frame, x, y, z, r], ...]

  function scaledPose(m12, s) {
    const m = rows12(m12, 0);
    for (let r = 0; r < 3; r++) { m[r] *= s[0]; m[4 + r] *= s[1]; m[8 + r] *= s[2]; }
    return m;
  }
  function sphereAt(x, y, z, r) {
    return new Float32Array([r, 0, 0, 0, 0, r, 0, 0, 0, 0, r, 0, x, y, z, 1]);
  }

  // ------------------------------------------------------------------ one view = one trajectory
  // items: {geom, colour: [r,g,b,a], frame: shown-frame index or -1 (world), local: mat4, lit, group}
  function buildView(v) {
    const items = [];
    const frames = b64(v.frames, Float32Array);  // T * K * 12
    const K = DATA.robot.links.length;
    const rgba = function (c, a) { return [c[0], c[1], c[2], a === undefined ? 1 : a]; };
    LINKS.forEach(function (g, k) {
      if (g) items.push({ geom: g, colour: rgba(COL.robot), frame: k, local: IDENTITY, lit: 1, group: 'robot' });
    });
    for (const s of v.tool) {
      items.push({ geom: UNIT[s.type], colour: rgba(COL.tool), frame: TCP, local: scaledPose(s.m, s.s), lit: 1,
        group: 'tool' });
    }
    const col = v.verdict && v.verdict.collision ? v.verdict.collision : null;
    v.obstacles.forEach(function (s, i) {
      const hit = col && col.obstacle === i;
      items.push({ geom: UNIT[s.type], colour: hit ? rgba(COL.collision, 0.85) : rgba(COL.scene), frame: -1,
        local: scaledPose(s.m, s.s), lit: 1, group: hit ? 'hit' : 'scene' });
    });
    if (v.cloud) {  // a point-cloud scene: flat-coloured points, red when the collision is with them
      const hit = col && col.cloud;
      items.push({ geom: points(b64(v.cloud.points, Float32Array)), colour: hit ? rgba(COL.collision) : rgba(COL.scene),
        frame: -1, local: IDENTITY, lit: 0, group: hit ? 'hit' : 'scene' });
    }
    // the TCP path (the last frame is the TCP), and a marker at the first colliding waypoint
    const tcpAt = function (t) { const o = (t * K + K - 1) * 12; return [frames[o + 3], frames[o + 7], frames[o + 11]]; };
    if (v.n > 1) {
      const segs = [];
      for (let t = 0; t + 1 < v.n; t++) segs.push(tcpAt(t).concat(tcpAt(t + 1)));
      items.push({ geom: lines(segs), colour: rgba(COL.path), frame: -1, local: IDENTITY, lit: 0, group: 'path' });
    }
    if (col && col.waypoint < v.n) {
      const p = tcpAt(col.waypoint);
      items.push({ geom: LOW_SPHERE, colour: rgba(COL.collision), frame: -1, local: sphereAt(p[0], p[1], p[2], 0.025),
        lit: 1, group: 'collision' });
    }
    if (v.target) {
      const T = rows12(v.target, 0);
      for (const gh of v.ghost) {
        items.push({ geom: LINKS[gh[0]], colour: rgba(COL.target, 0.35), frame: -1, local: rows12(gh[1], 0), lit: 1,
          group: 'ghost' });
      }
      for (const s of v.tool) {
        items.push({ geom: UNIT[s.type], colour: rgba(COL.target, 0.35), frame: -1, local: mul(T, scaledPose(s.m, s.s)),
          lit: 1, group: 'ghost' });
      }
      const L = 0.1, S = new Float32Array([L, 0, 0, 0, 0, L, 0, 0, 0, 0, L, 0, 0, 0, 0, 1]);
      ['x', 'y', 'z'].forEach(function (a, i) {
        items.push({ geom: AXES[i], colour: rgba(COL['axis_' + a]), frame: -1, local: mul(T, S), lit: 0, group: 'axes' });
      });
    }
    for (const s of ROBOT_SPHERES) {
      items.push({ geom: LOW_SPHERE, colour: rgba(COL.spheres, 0.45), frame: s[0], local: sphereAt(s[1], s[2], s[3], s[4]),
        lit: 1, group: 'spheres' });
    }
    for (const s of v.tool_spheres) {
      items.push({ geom: LOW_SPHERE, colour: rgba(COL.spheres, 0.45), frame: TCP, local: sphereAt(s[0], s[1], s[2], s[3]),
        lit: 1, group: 'spheres' });
    }
    const c = v.bounds, r = c[3];
    const lo = [Math.min(-0.5, c[0] - r), Math.min(-0.5, c[1] - r)], hi = [Math.max(0.5, c[0] + r), Math.max(0.5, c[1] + r)];
    const step = r > 2 ? 0.5 : 0.1;
    const g0 = [Math.floor(lo[0] / step) * step, Math.floor(lo[1] / step) * step];
    const g1 = [Math.ceil(hi[0] / step) * step, Math.ceil(hi[1] / step) * step];
    items.unshift({ geom: gridGeometry(g0, g1, step), colour: rgba(COL.grid), frame: -1, local: IDENTITY, lit: 0,
      group: 'grid' });
    return { data: v, items: items, frames: frames, K: K, n: v.n };
  }
  const VIEWS = DATA.views.map(buildView);

  // ------------------------------------------------------------------ state, camera, UI
  const hash = {};
  location.hash.replace(/^#/, '').split('&').forEach(function (kv) {
    const p = kv.split('=');
    if (p[0]) hash[p[0]] = p.length > 1 ? decodeURIComponent(p[1]) : '1';
  });
  const state = { view: 0, frame: 0, playing: true, t0: null, showSpheres: false };
  const cam = { az: DATA.camera.azimuth, el: DATA.camera.elevation, dist: 2, target: [0, 0, 0], fov: 0.7 };
  const el = function (id) { return document.getElementById(id); };
  const ui = { sel: el('elmp-problem'), play: el('elmp-play'), slider: el('elmp-slider'), time: el('elmp-time'),
    info: el('elmp-info'), verdict: el('elmp-verdict'), spheres: el('elmp-spheres'),
    spheresLabel: el('elmp-spheres-label') };
  function verdictText(vd) {
    if (!vd) return ['not verified', ''];
    const cm = vd.position_error === null || vd.position_error === undefined ? '' :
      (100 * vd.position_error).toFixed(1) + ' cm, ' + (vd.rotation_error_deg || 0).toFixed(1) + ' deg';
    if (vd.success) return ['verified: reached (' + cm + '), collision-free' + (vd.stage ? ' · stage ' + vd.stage : ''), 'ok'];
    if (vd.collision) {
      return [vd.status.replace('_', ' ') + ' at waypoint ' + vd.collision.waypoint + ': ' + vd.collision.pair.join(' / '),
        'bad'];
    }
    if (vd.status === 'not_reached') return ['not reached (' + cm + ')', 'bad'];
    return [vd.status.replace(/_/g, ' ') + (vd.has_trajectory ? '' : ' (no path)'), 'bad'];
  }

  function frameCamera() {
    const b = VIEWS[state.view].data.bounds;
    cam.target = [b[0], b[1], b[2]];
    cam.dist = 0.9 * b[3] / Math.sin(cam.fov / 2);
  }
  function setView(i, keepCamera) {
    state.view = Math.max(0, Math.min(VIEWS.length - 1, i));
    const v = VIEWS[state.view];
    ui.sel.value = String(state.view);
    ui.slider.max = String(v.n - 1);
    if (!keepCamera) frameCamera();
    const d = v.data;
    ui.info.textContent = [d.problem_id || d.label, d.env, d.tool_name ? 'tool ' + d.tool_name : 'no tool',
      d.planner ? 'planner ' + d.planner : '', v.n + ' waypoints'].filter(Boolean).join(' · ');
    const vt = verdictText(d.verdict);
    ui.verdict.textContent = vt[0];
    ui.verdict.className = vt[1];
    setFrame(0);
    state.t0 = null;
  }
  function setFrame(f) {
    const v = VIEWS[state.view];
    state.frame = Math.max(0, Math.min(v.n - 1, f));
    ui.slider.value = String(state.frame);
    ui.time.textContent = 't = ' + v.data.times[state.frame].toFixed(2) + ' s  (' + (state.frame + 1) + '/' + v.n + ')';
  }
  function setPlaying(p) {
    state.playing = p;
    state.t0 = null;
    ui.play.textContent = p ? 'pause' : 'play';
  }

  VIEWS.forEach(function (v, i) {
    const o = document.createElement('option');
    o.value = String(i);
    o.textContent = v.data.label;
    ui.sel.appendChild(o);
  });
  if (VIEWS.length < 2) ui.sel.style.display = 'none';
  const anySpheres = ROBOT_SPHERES.length > 0 || VIEWS.some(function (v) { return v.data.tool_spheres.length > 0; });
  if (!anySpheres) ui.spheresLabel.style.display = 'none';
  ui.sel.addEventListener('change', function () { setView(parseInt(ui.sel.value, 10)); });
  ui.play.addEventListener('click', function () { setPlaying(!state.playing); });
  ui.slider.addEventListener('input', function () { setPlaying(false); setFrame(parseInt(ui.slider.value, 10)); });
  ui.spheres.addEventListener('change', function () { state.showSpheres = ui.spheres.checked; });
  window.addEventListener('keydown', function (e) {
    if (e.target && e.target.tagName === 'SELECT') return;
    if (e.key === ' ') { setPlaying(!state.playing); e.preventDefault(); }
    else if (e.key === 'ArrowRight') { setPlaying(false); setFrame(state.frame + 1); }
    else if (e.key === 'ArrowLeft') { setPlaying(false); setFrame(state.frame - 1); }
    else if (e.key === ']') setView(state.view + 1);
    else if (e.key === '[') setView(state.view - 1);
  });

  // orbit / pan / zoom
  let drag = null;
  canvas.addEventListener('contextmenu', function (e) { e.preventDefault(); });
  canvas.addEventListener('pointerdown', function (e) {
    drag = { x: e.clientX, y: e.clientY, pan: e.button === 2 || e.shiftKey };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener('pointerup', function () { drag = null; });
  canvas.addEventListener('pointermove', function (e) {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.pan) {
      const s = cam.dist * Math.tan(cam.fov / 2) * 2 / canvas.clientHeight;
      const right = [-Math.sin(cam.az), Math.cos(cam.az), 0];
      const up = [-Math.sin(cam.el) * Math.cos(cam.az), -Math.sin(cam.el) * Math.sin(cam.az), Math.cos(cam.el)];
      for (let i = 0; i < 3; i++) cam.target[i] += s * (-dx * right[i] + dy * up[i]);
    } else {
      cam.az -= dx * 0.008;
      cam.el = Math.max(-1.5, Math.min(1.5, cam.el + dy * 0.008));
    }
  });
  canvas.addEventListener('wheel', function (e) {
    cam.dist *= Math.exp(Math.sign(e.deltaY) * Math.min(Math.abs(e.deltaY), 200) * 0.0015);
    e.preventDefault();
  }, { passive: false });

  // ------------------------------------------------------------------ drawing
  function draw() {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    gl.viewport(0, 0, w, h);
    const bg = COL.background;
    gl.clearColor(bg[0], bg[1], bg[2], 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    gl.useProgram(prog);
    const eye = [cam.target[0] + cam.dist * Math.cos(cam.el) * Math.cos(cam.az),
      cam.target[1] + cam.dist * Math.cos(cam.el) * Math.sin(cam.az), cam.target[2] + cam.dist * Math.sin(cam.el)];
    const V = lookAt(eye, cam.target, [0, 0, 1]);
    const P = perspective(cam.fov, w / h, Math.max(0.01, cam.dist / 200), cam.dist * 20);
    const view = VIEWS[state.view];
    const base = state.frame * view.K * 12;
    const frameMats = [];
    for (let k = 0; k < view.K; k++) frameMats.push(rows12(view.frames, base + k * 12));
    const opaque = [], clear = [];
    for (const it of view.items) {
      if (it.group === 'spheres' && !state.showSpheres) continue;
      if (it.group === 'path' && hash.path === '0') continue;
      (it.colour[3] < 1 ? clear : opaque).push(it);
    }
    function drawItem(it) {
      const M = it.frame < 0 ? it.local : mul(frameMats[it.frame], it.local);
      const MV = mul(V, M);
      gl.uniformMatrix4fv(U.mv, false, MV);
      gl.uniformMatrix4fv(U.mvp, false, mul(P, MV));
      gl.uniform4fv(U.colour, it.colour);
      gl.uniform1f(U.lit, it.lit);
      gl.bindVertexArray(it.geom.vao);
      gl.drawElements(it.geom.mode, it.geom.count, it.geom.type, 0);
    }
    gl.disable(gl.BLEND);
    gl.depthMask(true);
    opaque.forEach(drawItem);
    gl.enable(gl.BLEND);
    gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
    gl.depthMask(false);
    clear.forEach(drawItem);
    gl.depthMask(true);
    gl.bindVertexArray(null);
  }
  function tick(now) {
    const v = VIEWS[state.view];
    if (state.playing && v.n > 1) {
      const times = v.data.times;  // the trajectory's time_from_start: the waypoints' own timing
      if (state.t0 === null) state.t0 = now - times[state.frame] * 1000;
      const period = times[v.n - 1] * 1000 + 800;  // hold the last waypoint a moment, then loop
      const t = ((now - state.t0) % period) / 1000;
      let lo = 0, hi = v.n - 1;  // the last waypoint reached by time t
      while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (times[mid] <= t) lo = mid; else hi = mid - 1; }
      if (lo !== state.frame) setFrame(lo);
    }
    draw();
    requestAnimationFrame(tick);
  }

  if (hash.ui === '0') { el('elmp-ui').style.display = 'none'; el('elmp-legend').style.display = 'none'; }
  if (hash.az !== undefined) cam.az = parseFloat(hash.az) * Math.PI / 180 || 0;
  if (hash.el !== undefined) cam.el = parseFloat(hash.el) * Math.PI / 180 || 0;
  if (hash.spheres === '1' && anySpheres) { ui.spheres.checked = true; state.showSpheres = true; }
  setView(parseInt(hash.view || '0', 10) || 0);
  if (hash.frame !== undefined) {
    setPlaying(false);
    setFrame(hash.frame === 'last' ? VIEWS[state.view].n - 1 : parseInt(hash.frame, 10) || 0);
  } else {
    setPlaying(VIEWS[state.view].n > 1);
  }
  draw();
  document.body.setAttribute('data-elmp-ready', '1');
  requestAnimationFrame(tick);
})();
