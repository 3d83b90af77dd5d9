// The page of `aplomb pose`: the robot in 3-D from the server's model and live state, drawn
// on a 2-D canvas with a perspective projection and an orbit camera of its own; effector
// handles to drag (they send `set`), locks, the guard, posture sliders within the joint
// limits, the pose set, and the state the server reports. It speaks the server's WebSocket
// protocol on the port it was served from (see aplomb_teleop::protocol).
'use strict';

(() => {
  const $ = (id) => document.getElementById(id);
  const canvas = $('view');
  const ctx = canvas.getContext('2d');

  // ---- the link to the server ----------------------------------------------------------
  let ws = null;
  let nextId = 1;
  const waiting = new Map();
  let model = null;
  let live = null; // the last state message
  let liveSeq = 0;
  let pinger = null;

  const stats = {
    frames: 0, fps: 0, states: 0, stateRate: 0, drawnStates: 0, updateRate: 0,
    dragLatencies: [], serverLatencies: [], sets: 0, holds: [],
  };

  function request(body) {
    return new Promise((resolve) => {
      if (!ws || ws.readyState !== WebSocket.OPEN) {
        resolve({ ok: false, error: 'offline', message: 'not connected' });
        return;
      }
      const id = nextId++;
      waiting.set(id, { resolve, sent: performance.now() });
      ws.send(JSON.stringify(Object.assign({ id }, body)));
    });
  }

  function say(text, error) {
    const m = $('message');
    m.textContent = text;
    m.className = error ? 'error' : '';
  }

  function tokenFromHash() {
    const m = /(?:^|[#&])token=([^&]*)/.exec(location.hash);
    return m ? decodeURIComponent(m[1]) : null;
  }

  function onMessage(event) {
    let msg;
    try { msg = JSON.parse(event.data); } catch (e) { return; }
    if (msg.event === 'state') {
      live = msg;
      liveSeq += 1;
      stats.states += 1;
      showState(msg);
      return;
    }
    if (msg.event === 'hold') { showHold(msg); return; }
    const w = waiting.get(msg.id);
    if (w) {
      waiting.delete(msg.id);
      if (msg.hold) showHold(msg.hold);
      w.resolve(msg);
    }
  }

  function connect() {
    $('s-link').textContent = 'connecting…';
    ws = new WebSocket(`ws://${location.host}/`);
    ws.onmessage = onMessage;
    ws.onopen = () => start();
    ws.onclose = () => {
      $('s-link').textContent = 'disconnected (retrying)';
      clearInterval(pinger);
      pinger = null;
      for (const w of waiting.values()) w.resolve({ ok: false, error: 'offline', message: 'connection lost' });
      waiting.clear();
      setTimeout(connect, 1000);
    };
  }

  async function start() {
    let reply = await request({ op: 'model' });
    if (!reply.ok && reply.error === 'unauthorised') {
      // the token from the URL (#token=…) first, then as often as the user types one: the
      // server slows wrong tokens and closes after a few, and the reconnection asks again
      let token = tokenFromHash();
      for (;;) {
        if (token === null) token = await askToken();
        const auth = await request({ op: 'auth', token });
        if (auth.ok) break;
        say(auth.message, true);
        if (auth.error === 'offline') return;
        token = null;
      }
      $('auth').hidden = true;
      say('');
      reply = await request({ op: 'model' });
    }
    if (!reply.ok) { say(reply.message, true); return; }
    model = reply;
    $('s-link').textContent = `${model.robot} on ${location.host}`;
    build();
    const period = model.watchdog > 0 ? Math.max(50, model.watchdog * 1000 / 4) : 1000;
    pinger = setInterval(() => request({ op: 'ping' }), period);
    await request({ op: 'subscribe', rate: 60 });
    const status = await request({ op: 'status' });
    if (status.ok) showPoseSet(status.poses, status.sequences);
  }

  function askToken() {
    return new Promise((resolve) => {
      const form = $('auth');
      form.hidden = false;
      $('token').value = '';
      $('token').focus();
      form.onsubmit = (e) => {
        e.preventDefault();
        resolve($('token').value);
      };
    });
  }

  // ---- the panel ------------------------------------------------------------------------
  const sliders = new Map(); // joint index → {input, output, busy}

  function build() {
    const body = $('effectors').querySelector('tbody');
    body.textContent = '';
    for (const e of model.effectors) {
      const tr = document.createElement('tr');
      tr.innerHTML = `<td class="name"></td><td><label><input type="checkbox" id="lock-${e.name}"> lock</label></td>` +
        `<td><button id="release-${e.name}">release</button></td>`;
      tr.querySelector('.name').textContent = e.name;
      body.appendChild(tr);
      $(`lock-${e.name}`).onchange = async (ev) => {
        const op = ev.target.checked ? 'lock' : 'unlock';
        const r = await request({ op, effector: e.name });
        say(r.ok ? `${e.name} ${op}ed` : r.message, !r.ok);
      };
      $(`release-${e.name}`).onclick = async () => {
        const r = await request({ op: 'release', effector: e.name });
        say(r.ok ? `${e.name} released` : r.message, !r.ok);
      };
    }
    const posture = $('posture');
    posture.textContent = '';
    sliders.clear();
    model.joints.forEach((j, k) => {
      const lo = Number.isFinite(j.limits[0]) ? j.limits[0] : -Math.PI;
      const hi = Number.isFinite(j.limits[1]) ? j.limits[1] : Math.PI;
      const row = document.createElement('label');
      row.className = 'posture-row';
      row.innerHTML = `<span></span><input type="range" id="posture-${j.name}" min="${lo}" max="${hi}" step="0.01" value="0"><output></output>`;
      row.querySelector('span').textContent = j.name;
      posture.appendChild(row);
      const input = row.querySelector('input');
      const output = row.querySelector('output');
      const slider = { input, output, busy: false, pending: null, sending: false };
      sliders.set(k, slider);
      input.addEventListener('pointerdown', () => { slider.busy = true; });
      input.addEventListener('change', () => { slider.busy = false; });
      input.addEventListener('input', () => {
        slider.pending = Number(input.value);
        output.textContent = slider.pending.toFixed(2);
        sendPosture(k, j.name, slider);
      });
    });
  }

  // one posture request in flight per joint; each step within the server's limit
  async function sendPosture(k, name, slider) {
    if (slider.sending || !live) return;
    slider.sending = true;
    while (slider.pending !== null && live) {
      const want = slider.pending;
      slider.pending = null;
      let delta = want - live.posture[k];
      const step = model.limits.max_posture_step * 0.95;
      delta = Math.max(-step, Math.min(step, delta));
      if (Math.abs(delta) > 1e-4) {
        const r = await request({ op: 'posture', joints: { [name]: delta } });
        if (!r.ok) { say(r.message, true); break; }
        if (Math.abs(want - (live.posture[k] + delta)) > 1e-3 && slider.pending === null) slider.pending = want;
      }
    }
    slider.sending = false;
  }

  function showPoseSet(poses, sequences) {
    const fill = (select, names) => {
      const keep = select.value;
      select.textContent = '';
      for (const n of names || []) {
        const o = document.createElement('option');
        o.value = o.textContent = n;
        select.appendChild(o);
      }
      if ((names || []).includes(keep)) select.value = keep;
    };
    fill($('poses'), poses);
    fill($('sequences'), sequences);
  }

  function marginClass(m) {
    if (m === null || m === undefined) return '';
    return m <= 0 ? 'out' : m < 0.01 ? 'near' : 'ok';
  }

  function showState(s) {
    $('s-mode').textContent = s.mode + (s.reason ? ` (${s.reason.kind}${s.reason.joint ? ' ' + s.reason.joint : ''})` : '');
    $('s-stance').textContent = s.stance || '–';
    const m = $('s-margin');
    m.textContent = s.margin === null ? 'no support polygon' : `${(s.margin * 1000).toFixed(1)} mm`;
    m.className = marginClass(s.margin);
    $('s-com').textContent = s.com.map((v) => (v * 1000).toFixed(0)).join(', ') + ' mm';
    $('s-guard').textContent = `${s.guard_mode}${s.guard_active ? ', engaged' : ''}`;
    const w = s.watchdog;
    $('s-watchdog').textContent = w.timeout <= 0 ? 'off' :
      w.armed_clients === 0 ? `${w.timeout} s, nothing in force; ${s.holds} holds` :
        `${w.timeout} s, ${w.armed_clients} client(s) in force, silent ${(w.longest_silence * 1000).toFixed(0)} ms; ${s.holds} holds`;
    $('s-playing').textContent = s.playing ? `step ${s.playing.step + 1} of ${s.playing.steps}` : '–';
    if (document.activeElement !== $('guard')) $('guard').value = s.guard_mode;
    for (const e of model.effectors) {
      const box = $(`lock-${e.name}`);
      if (box && document.activeElement !== box) box.checked = !!s.effectors[e.name].locked;
    }
    for (const [k, slider] of sliders) {
      if (!slider.busy && slider.pending === null && !slider.sending) {
        slider.input.value = s.posture[k];
        slider.output.textContent = s.posture[k].toFixed(2);
      }
    }
  }

  function showHold(h) {
    stats.holds.push(h);
    const b = $('banner');
    b.textContent = h.message || `the robot holds (${h.cause})`;
    b.hidden = false;
    clearTimeout(showHold.timer);
    showHold.timer = setTimeout(() => { b.hidden = true; }, 6000);
  }

  $('guard').onchange = async (e) => {
    const r = await request({ op: 'guard', mode: e.target.value });
    say(r.ok ? `guard ${e.target.value}` : r.message, !r.ok);
  };
  $('save').onclick = async () => {
    const name = $('pose-name').value.trim();
    if (!name) { say('give the pose a name', true); return; }
    say(`saving ${name}…`);
    const r = await request({ op: 'save', name });
    if (r.ok) {
      showPoseSet(r.poses, r.sequences);
      say(`saved ${name} in ${r.file}${r.settled ? '' : ' (the robot had not settled)'}`);
    } else say(r.message, true);
  };
  $('towards').onclick = async () => {
    const r = await request({ op: 'posture', pose: $('poses').value });
    say(r.ok ? `going to ${$('poses').value}` : r.message, !r.ok);
  };
  $('play').onclick = async () => {
    const r = await request({ op: 'play', sequence: $('sequences').value });
    say(r.ok ? `playing ${$('sequences').value}` : r.message, !r.ok);
  };
  $('stop').onclick = async () => {
    const r = await request({ op: 'stop' });
    say(r.ok ? 'stopped' : r.message, !r.ok);
  };
  $('reload').onclick = async () => {
    const r = await request({ op: 'reload' });
    if (r.ok) { showPoseSet(r.poses, r.sequences); say('pose file reloaded'); } else say(r.message, true);
  };

  // ---- the camera and the projection ----------------------------------------------------
  const HOME = { yaw: -2.4, pitch: 0.3, distance: 1.1, target: [0, 0, 0.22] };
  const camera = Object.assign({}, HOME, { target: HOME.target.slice() });
  const FOV = 45 * Math.PI / 180;
  let view = null; // eye, basis and focal length of this frame

  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => Math.sqrt(dot(a, a));
  const unit = (a) => scale(a, 1 / (norm(a) || 1));

  function setupView() {
    const w = canvas.clientWidth;
    const h = canvas.clientHeight;
    const c = Math.cos(camera.pitch);
    const eye = add(camera.target, scale([c * Math.cos(camera.yaw), c * Math.sin(camera.yaw), Math.sin(camera.pitch)], camera.distance));
    const forward = unit(sub(camera.target, eye));
    let right = cross(forward, [0, 0, 1]);
    if (norm(right) < 1e-6) right = [Math.sin(camera.yaw), -Math.cos(camera.yaw), 0];
    right = unit(right);
    const up = cross(right, forward);
    view = { eye, forward, right, up, w, h, focal: 0.5 * h / Math.tan(FOV / 2) };
  }

  // world point → [x, y, depth] in CSS pixels of the canvas, or null behind the eye
  function project(p) {
    const d = sub(p, view.eye);
    const z = dot(d, view.forward);
    if (z < 0.02) return null;
    return [view.w / 2 + view.focal * dot(d, view.right) / z, view.h / 2 - view.focal * dot(d, view.up) / z, z];
  }

  // a screen displacement at a depth → the world displacement in the plane facing the camera
  function unprojectDelta(dx, dy, depth) {
    const k = depth / view.focal;
    return add(scale(view.right, dx * k), scale(view.up, -dy * k));
  }

  function rotate(q, v) {
    const [w, x, y, z] = q;
    const t = scale(cross([x, y, z], v), 2);
    return add(add(v, scale(t, w)), cross([x, y, z], t));
  }

  function bodyPoint(b, v) {
    const pose = live.bodies[b];
    return add([pose[0], pose[1], pose[2]], rotate([pose[3], pose[4], pose[5], pose[6]], v));
  }

  function marginColour(m) {
    if (m === null || m === undefined) return '#8a929c';
    if (m <= 0) return '#d02828';
    const t = Math.min(1, m / 0.02); // 0 at the edge, 1 at 2 cm inside
    const r = Math.round(230 - 190 * t);
    const g = Math.round(120 + 70 * t);
    return `rgb(${r},${g},50)`;
  }

  // ---- drawing --------------------------------------------------------------------------
  function resize() {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth;
    const h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  }

  function polyline(points, close) {
    const ps = points.map(project);
    if (ps.some((p) => !p)) return false;
    ctx.beginPath();
    ps.forEach((p, i) => (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])));
    if (close) ctx.closePath();
    return true;
  }

  let handles = []; // effector handles on screen this frame

  function draw() {
    resize();
    setupView();
    ctx.clearRect(0, 0, view.w, view.h);
    // the ground: a grid every 5 cm
    ctx.strokeStyle = '#cfd5dc';
    ctx.lineWidth = 1;
    for (let k = -10; k <= 10; k++) {
      const v = k * 0.05;
      if (polyline([[v, -0.5, 0], [v, 0.5, 0]])) ctx.stroke();
      if (polyline([[-0.5, v, 0], [0.5, v, 0]])) ctx.stroke();
    }
    if (!model || !live) return;
    const colour = marginColour(live.margin);
    // the support polygon, filled in the margin's colour
    if (live.support.length >= 3 && polyline(live.support.map((p) => [p[0], p[1], 0]), true)) {
      ctx.fillStyle = colour;
      ctx.globalAlpha = 0.28;
      ctx.fill();
      ctx.globalAlpha = 1;
      ctx.strokeStyle = colour;
      ctx.lineWidth = 2;
      ctx.stroke();
    }
    // the soles
    ctx.strokeStyle = '#3b4f9e';
    ctx.lineWidth = 1.5;
    for (const sole of model.soles) {
      if (polyline(sole.vertices.map((v) => bodyPoint(sole.body, v)), true)) ctx.stroke();
    }
    // the links: a capsule from each body's parent to the body, far ones first
    const parts = [];
    model.bodies.forEach((b, k) => {
      if (b.parent === null) return;
      const a = live.bodies[b.parent];
      const c = live.bodies[k];
      const pa = project([a[0], a[1], a[2]]);
      const pc = project([c[0], c[1], c[2]]);
      if (!pa || !pc) return;
      if (Math.hypot(a[0] - c[0], a[1] - c[1], a[2] - c[2]) < 1e-4) return;
      parts.push({ pa, pc, depth: (pa[2] + pc[2]) / 2 });
    });
    parts.sort((x, y) => y.depth - x.depth);
    ctx.lineCap = 'round';
    for (const { pa, pc, depth } of parts) {
      const width = Math.max(2, view.focal * 0.022 / depth);
      const shade = Math.round(Math.max(70, Math.min(170, 190 - 60 * depth)));
      ctx.strokeStyle = `rgb(${shade},${shade + 12},${shade + 30})`;
      ctx.lineWidth = width;
      ctx.beginPath();
      ctx.moveTo(pa[0], pa[1]);
      ctx.lineTo(pc[0], pc[1]);
      ctx.stroke();
      ctx.fillStyle = '#e6e9ee';
      ctx.beginPath();
      ctx.arc(pc[0], pc[1], width * 0.22, 0, 2 * Math.PI);
      ctx.fill();
    }
    // the centre of mass, its ground projection and the line between
    const com = project(live.com);
    const ground = project([live.com[0], live.com[1], 0]);
    if (com && ground) {
      ctx.setLineDash([4, 4]);
      ctx.strokeStyle = colour;
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      ctx.moveTo(com[0], com[1]);
      ctx.lineTo(ground[0], ground[1]);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.fillStyle = colour;
      ctx.beginPath();
      ctx.ellipse(ground[0], ground[1], 7, 3.5, 0, 0, 2 * Math.PI);
      ctx.fill();
      const r = Math.max(5, view.focal * 0.014 / com[2]);
      ctx.beginPath();
      ctx.arc(com[0], com[1], r, 0, 2 * Math.PI);
      ctx.fill();
      ctx.strokeStyle = '#222';
      ctx.lineWidth = 1;
      ctx.stroke();
    }
    // targets and handles
    handles = [];
    for (const e of model.effectors) {
      const s = live.effectors[e.name];
      const p = project(s.position);
      if (s.target) {
        const t = project(s.target);
        if (t && p) {
          ctx.strokeStyle = '#d9480f';
          ctx.lineWidth = 1;
          ctx.beginPath();
          ctx.moveTo(p[0], p[1]);
          ctx.lineTo(t[0], t[1]);
          ctx.stroke();
          ctx.lineWidth = 2;
          ctx.beginPath();
          ctx.moveTo(t[0] - 6, t[1] - 6); ctx.lineTo(t[0] + 6, t[1] + 6);
          ctx.moveTo(t[0] + 6, t[1] - 6); ctx.lineTo(t[0] - 6, t[1] + 6);
          ctx.stroke();
        }
      }
      if (!p) continue;
      handles.push({ name: e.name, x: p[0], y: p[1], depth: p[2], locked: s.locked });
      ctx.beginPath();
      ctx.arc(p[0], p[1], 11, 0, 2 * Math.PI);
      ctx.fillStyle = s.locked ? 'rgba(90,100,112,0.85)' : (drag && drag.name === e.name ? 'rgba(217,72,15,0.9)' : 'rgba(255,146,43,0.75)');
      ctx.fill();
      ctx.strokeStyle = '#fff';
      ctx.lineWidth = 2;
      ctx.stroke();
      ctx.fillStyle = '#1d232b';
      ctx.font = '11px system-ui, sans-serif';
      ctx.fillText(e.name + (s.locked ? ' (locked)' : ''), p[0] + 14, p[1] + 4);
    }
  }

  let lastDrawn = -1;
  let lastSecond = performance.now();
  let framesThisSecond = 0;
  let freshThisSecond = 0;
  let statesAtSecond = 0;
  function frame(now) {
    draw();
    stats.frames += 1;
    framesThisSecond += 1;
    if (liveSeq !== lastDrawn) {
      lastDrawn = liveSeq;
      stats.drawnStates += 1;
      freshThisSecond += 1;
    }
    if (now - lastSecond >= 1000) {
      const dt = (now - lastSecond) / 1000;
      stats.fps = framesThisSecond / dt;
      stats.updateRate = freshThisSecond / dt;
      stats.stateRate = (stats.states - statesAtSecond) / dt;
      statesAtSecond = stats.states;
      framesThisSecond = 0;
      freshThisSecond = 0;
      lastSecond = now;
      $('fps').textContent = `${stats.fps.toFixed(0)} fps, ${stats.updateRate.toFixed(0)} state updates/s`;
    }
    requestAnimationFrame(frame);
  }

  // ---- pointers: drag a handle, orbit, pan, zoom (mouse and touch) ----------------------
  let drag = null; // {pointer, name, start, depth, x0, y0, latest, inflight}
  const pointers = new Map();
  let pinch = null;

  function hit(x, y) {
    let best = null;
    for (const h of handles) {
      const d = Math.hypot(h.x - x, h.y - y);
      if (d < 22 && (!best || h.depth < best.depth)) best = h;
    }
    return best;
  }

  function local(e) {
    const r = canvas.getBoundingClientRect();
    return [e.clientX - r.left, e.clientY - r.top];
  }

  async function sendDrag() {
    if (!drag || drag.inflight || !drag.latest) return;
    const { position, at } = drag.latest;
    drag.latest = null;
    drag.inflight = true;
    const name = drag.name;
    const r = await request({ op: 'set', effector: name, position });
    stats.sets += 1;
    if (r.ok) {
      stats.dragLatencies.push(performance.now() - at);
      if (typeof r.latency === 'number') stats.serverLatencies.push(r.latency * 1000);
    } else {
      say(r.message, true);
    }
    if (drag && drag.name === name) {
      drag.inflight = false;
      if (drag.latest) sendDrag();
      else if (drag.done) drag = null;
    }
  }

  canvas.addEventListener('pointerdown', (e) => {
    const [x, y] = local(e);
    pointers.set(e.pointerId, { x, y });
    canvas.setPointerCapture(e.pointerId);
    if (pointers.size === 2) {
      // a second finger: pinch to zoom, no handle drag
      const [a, b] = [...pointers.values()];
      pinch = { d: Math.hypot(a.x - b.x, a.y - b.y), distance: camera.distance };
      if (drag && !drag.inflight) drag = null;
      return;
    }
    const h = live && model ? hit(x, y) : null;
    if (h && !h.locked) {
      const s = live.effectors[h.name];
      drag = { pointer: e.pointerId, name: h.name, start: s.target || s.position, depth: h.depth, x0: x, y0: y,
        latest: null, inflight: false, done: false };
      canvas.classList.add('dragging');
    } else if (h && h.locked) {
      say(`${h.name} is locked: unlock it to move it`, true);
    }
    e.preventDefault();
  });

  canvas.addEventListener('pointermove', (e) => {
    const p = pointers.get(e.pointerId);
    if (!p) return;
    const [x, y] = local(e);
    const dx = x - p.x;
    const dy = y - p.y;
    p.x = x;
    p.y = y;
    if (pinch && pointers.size === 2) {
      const [a, b] = [...pointers.values()];
      const d = Math.hypot(a.x - b.x, a.y - b.y);
      camera.distance = Math.max(0.2, Math.min(6, pinch.distance * pinch.d / Math.max(d, 1)));
      return;
    }
    if (drag && drag.pointer === e.pointerId && !drag.done) {
      setupView();
      const delta = unprojectDelta(x - drag.x0, y - drag.y0, drag.depth);
      drag.latest = { position: add(drag.start, delta), at: performance.now() };
      sendDrag();
    } else if (e.buttons & 2 || e.shiftKey) {
      setupView();
      camera.target = sub(camera.target, unprojectDelta(dx, dy, camera.distance));
    } else if (!drag) {
      camera.yaw -= dx * 0.008;
      camera.pitch = Math.max(-1.5, Math.min(1.5, camera.pitch + dy * 0.008));
    }
  });

  function release(e) {
    pointers.delete(e.pointerId);
    if (pointers.size < 2) pinch = null;
    if (drag && drag.pointer === e.pointerId) {
      drag.done = true;
      canvas.classList.remove('dragging');
      if (!drag.inflight && !drag.latest) drag = null;
      else sendDrag();
    }
  }
  canvas.addEventListener('pointerup', release);
  canvas.addEventListener('pointercancel', release);
  canvas.addEventListener('contextmenu', (e) => e.preventDefault());
  canvas.addEventListener('wheel', (e) => {
    e.preventDefault();
    camera.distance = Math.max(0.2, Math.min(6, camera.distance * Math.exp(e.deltaY * 0.001)));
  }, { passive: false });

  function setView(yaw, pitch) {
    camera.yaw = yaw;
    camera.pitch = pitch;
  }
  $('view-front').onclick = () => setView(0, 0);
  $('view-side').onclick = () => setView(Math.PI / 2, 0);
  $('view-top').onclick = () => setView(0, 1.5);
  $('view-reset').onclick = () => Object.assign(camera, HOME, { target: HOME.target.slice() });

  // for tests and tools: where things are on screen (client coordinates), the figures
  window.aplomb = {
    stats,
    get model() { return model; },
    get state() { return live; },
    get ready() { return !!(model && live && handles.length); },
    handle(name) {
      const h = handles.find((x) => x.name === name);
      if (!h) return null;
      const r = canvas.getBoundingClientRect();
      return { x: r.left + h.x, y: r.top + h.y };
    },
    project(p) {
      setupView();
      const q = project(p);
      if (!q) return null;
      const r = canvas.getBoundingClientRect();
      return { x: r.left + q[0], y: r.top + q[1] };
    },
    camera,
  };

  connect();
  requestAnimationFrame(frame);
})();
