// cpggym's browser view of the Bioloid: a replay page (tracks of recorded snapshots,
// embedded in the page) or the live view of a server's envs (snapshots over SSE).
// The data formats are env-server/src/viewer/snapshot.rs's; the world is z-up, in metres.

// three.js is embedded as text (see env-server/assets/three/README.md): its module file
// imports './three.core.js', which a page from disk cannot fetch, so both are loaded
// from blob URLs, the core's URL written into the module's import.
async function loadThree() {
  const text = (id) => document.getElementById(id).textContent;
  const url = (src) => URL.createObjectURL(new Blob([src], { type: 'text/javascript' }));
  const core = url(text('three-core'));
  const mod = text('three-module').split("'./three.core.js'").join(JSON.stringify(core));
  return import(url(mod));
}

const CONFIG = JSON.parse(document.getElementById('cpggym-config').textContent);
const SKY = 0xe1e8f0;
const COLOURS = { torso: 0x465a8c, right: 0xc8c8cd, left: 0x969ba5, sole: 0xdc7828, contact: 0x2ecc40, support: 0x5a5a5a };
const PLOT_COLOURS = ['#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f', '#bcbd22', '#17becf'];
const $ = (id) => document.getElementById(id);
// Seconds of CPG outputs a replay page plots at once: a few periods of a gait.
const PLOT_SECONDS = 4;

function linkColour(name) {
  if (name.endsWith('foot')) return COLOURS.sole;
  if (name.startsWith('r_')) return COLOURS.right;
  if (name.startsWith('l_')) return COLOURS.left;
  return COLOURS.torso;
}

// The index of the last frame at or before t (the first if t is before them all).
function frameAt(frames, t) {
  let lo = 0, hi = frames.length - 1;
  if (t <= frames[0].t) return 0;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (frames[mid].t <= t) lo = mid; else hi = mid - 1;
  }
  return lo;
}

// One robot in the 3D scene: a group per link holding its boxes, and a pool of bars.
class RobotView {
  constructor(THREE, world, scene, ghost) {
    this.THREE = THREE;
    this.scene = scene;
    this.ghost = ghost;
    this.root = new THREE.Group();
    world.add(this.root);
    this.links = [];
    this.soleMaterials = [null, null];
    this.bars = [];
    const material = (colour) => new THREE.MeshLambertMaterial(ghost ? { color: colour, transparent: true, opacity: 0.35, depthWrite: false } : { color: colour });
    scene.links.forEach((link, i) => {
      const g = new THREE.Group();
      const m = material(linkColour(link.name));
      const side = scene.soles.indexOf(i);
      if (side >= 0) this.soleMaterials[side] = m;
      for (const b of link.boxes) {
        const mesh = new THREE.Mesh(new THREE.BoxGeometry(b.size[0], b.size[1], b.size[2]), m);
        mesh.position.set(b.position[0], b.position[1], b.position[2]);
        mesh.quaternion.set(b.rotation[1], b.rotation[2], b.rotation[3], b.rotation[0]);
        g.add(mesh);
      }
      this.root.add(g);
      this.links.push(g);
    });
    this.barMaterial = material(COLOURS.support);
    this.barGeometry = new THREE.BoxGeometry(1, 1, 1);
  }

  show(frame) {
    const THREE = this.THREE;
    frame.poses.forEach((p, i) => {
      const g = this.links[i];
      if (!g) return;
      g.position.set(p[0], p[1], p[2]);
      g.quaternion.set(p[4], p[5], p[6], p[3]);
    });
    frame.contacts.forEach((c, side) => {
      const m = this.soleMaterials[side];
      if (m) m.color.setHex(c ? COLOURS.contact : COLOURS.sole);
    });
    while (this.bars.length < frame.bars.length) {
      const mesh = new THREE.Mesh(this.barGeometry, this.barMaterial);
      this.root.add(mesh);
      this.bars.push(mesh);
    }
    this.bars.forEach((mesh, k) => {
      const b = frame.bars[k];
      mesh.visible = !!b;
      if (!b) return;
      const a = new THREE.Vector3(b[0], b[1], b[2]), e = new THREE.Vector3(b[3], b[4], b[5]);
      const axis = e.clone().sub(a);
      const len = Math.max(axis.length(), 1e-6);
      mesh.position.copy(a).add(e).multiplyScalar(0.5);
      mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), axis.divideScalar(len));
      mesh.scale.set(this.scene.bar, this.scene.bar, len);
    });
    this.torso = frame.poses[0];
  }

  dispose() {
    this.root.removeFromParent();
  }
}

// The CPG outputs against time: one line per oscillator, a cursor at the time shown.
// The scale's note is an element above the canvas, not text drawn in it, where it
// covered the lines it was about.
class Plot {
  constructor(canvas, legend, scaleNote) {
    this.canvas = canvas;
    this.legend = legend;
    this.scaleNote = scaleNote;
  }

  setNames(names) {
    this.names = names;
    this.legend.innerHTML = '';
    names.forEach((n, i) => {
      const s = document.createElement('span');
      s.textContent = n;
      s.style.color = PLOT_COLOURS[i % PLOT_COLOURS.length];
      this.legend.appendChild(s);
    });
  }

  // frames: the snapshots to draw; [t0, t1]: the time axis; cursor: the time shown.
  draw(frames, t0, t1, cursor) {
    const c = this.canvas, ctx = c.getContext('2d');
    const w = c.width = c.clientWidth * devicePixelRatio, h = c.height = c.clientHeight * devicePixelRatio;
    ctx.fillStyle = '#fff';
    ctx.fillRect(0, 0, w, h);
    if (!frames.length || !this.names || !this.names.length) { this.scaleNote.hidden = true; return; }
    // A runaway oscillator (outputs of 1e30 happen: the CPG diverges while the joint
    // targets stay clamped) would flatten every other line, so past a span of 100 the
    // axis is logarithmic on both sides of zero, and says so.
    let lo = Infinity, hi = -Infinity;
    for (const f of frames) for (const v of f.cpg) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    const symlog = hi - lo > 100;
    const tr = symlog ? (v) => Math.sign(v) * Math.log10(1 + Math.abs(v)) : (v) => v;
    this.legend.dataset.scale = symlog ? 'symlog' : 'linear';
    this.scaleNote.hidden = !symlog;
    if (symlog) { lo = tr(lo); hi = tr(hi); }
    if (!(hi > lo)) { lo -= 1; hi += 1; }
    const span = Math.max(t1 - t0, 1e-9);
    const x = (t) => ((t - t0) / span) * w;
    const y = (v) => h - 6 - ((tr(v) - lo) / (hi - lo)) * (h - 12);
    ctx.strokeStyle = '#ddd';
    ctx.beginPath(); ctx.moveTo(0, y(0)); ctx.lineTo(w, y(0)); ctx.stroke();
    ctx.lineWidth = devicePixelRatio;
    this.names.forEach((_, i) => {
      ctx.strokeStyle = PLOT_COLOURS[i % PLOT_COLOURS.length];
      ctx.beginPath();
      frames.forEach((f, k) => (k ? ctx.lineTo(x(f.t), y(f.cpg[i])) : ctx.moveTo(x(f.t), y(f.cpg[i]))));
      ctx.stroke();
    });
    ctx.strokeStyle = '#000';
    ctx.beginPath(); ctx.moveTo(x(cursor), 0); ctx.lineTo(x(cursor), h); ctx.stroke();
  }
}

// Orbit (drag to turn, wheel to zoom, about a fixed point) or follow (the same view,
// its centre kept on the torso's ground position).
class CameraRig {
  constructor(THREE, camera, dom) {
    this.THREE = THREE;
    this.camera = camera;
    this.azimuth = -1.05; this.elevation = 0.28; this.distance = 1.1;
    this.target = new THREE.Vector3(0, 0, 0.15);
    this.mode = 'follow';
    let drag = null;
    dom.addEventListener('pointerdown', (e) => { drag = [e.clientX, e.clientY]; dom.setPointerCapture(e.pointerId); });
    dom.addEventListener('pointerup', () => { drag = null; });
    dom.addEventListener('pointermove', (e) => {
      if (!drag) return;
      this.azimuth -= (e.clientX - drag[0]) * 0.008;
      this.elevation = Math.min(1.5, Math.max(-0.1, this.elevation + (e.clientY - drag[1]) * 0.008));
      drag = [e.clientX, e.clientY];
    });
    dom.addEventListener('wheel', (e) => { e.preventDefault(); this.distance = Math.min(6, Math.max(0.2, this.distance * Math.exp(e.deltaY * 0.001))); }, { passive: false });
  }

  update(torso) {
    if (this.mode === 'follow' && torso) this.target.set(torso[0], torso[1], 0.15);
    const ce = Math.cos(this.elevation);
    const off = new this.THREE.Vector3(Math.cos(this.azimuth) * ce, Math.sin(this.azimuth) * ce, Math.sin(this.elevation)).multiplyScalar(this.distance);
    this.camera.position.copy(this.target).add(off);
    this.camera.lookAt(this.target);
  }
}

function checkerGround(THREE) {
  const size = 512, tiles = 8;
  const c = document.createElement('canvas');
  c.width = c.height = size;
  const ctx = c.getContext('2d');
  for (let i = 0; i < tiles; i++) for (let j = 0; j < tiles; j++) {
    ctx.fillStyle = (i + j) % 2 ? '#969e94' : '#b9beb4';
    ctx.fillRect(i * size / tiles, j * size / tiles, size / tiles, size / tiles);
  }
  const tex = new THREE.CanvasTexture(c);
  tex.wrapS = tex.wrapT = THREE.RepeatWrapping;
  // A tile is 0.1 m, as in the server's frames: 8 tiles a texture, 40 m of ground.
  tex.repeat.set(50, 50);
  tex.colorSpace = THREE.SRGBColorSpace;
  const ground = new THREE.Mesh(new THREE.PlaneGeometry(40, 40), new THREE.MeshLambertMaterial({ map: tex }));
  ground.position.set(10, 0, 0);
  return ground;
}

async function main() {
  const THREE = await loadThree();
  const view = $('view');
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  } catch (e) {
    $('status').textContent = 'WebGL is not available in this browser: ' + e.message;
    throw e;
  }
  renderer.setPixelRatio(devicePixelRatio);
  view.appendChild(renderer.domElement);
  const world = new THREE.Scene();
  world.background = new THREE.Color(SKY);
  world.add(new THREE.HemisphereLight(0xffffff, 0x667766, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(0.4, -0.5, 0.9);
  world.add(sun);
  world.add(checkerGround(THREE));
  const camera = new THREE.PerspectiveCamera(40, 1, 0.02, 100);
  camera.up.set(0, 0, 1);
  const rig = new CameraRig(THREE, camera, renderer.domElement);
  const plot = new Plot($('plot'), $('plot-legend'), $('plot-scale'));
  $('camera').addEventListener('change', (e) => { rig.mode = e.target.value; });

  function resize() {
    const w = view.clientWidth, h = view.clientHeight;
    renderer.setSize(w, h);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
  }
  window.addEventListener('resize', resize);
  resize();

  // What tests and scripts may ask of the page.
  const api = window.cpggymViewer = { ready: false, mode: CONFIG.mode, time: 0, views: [] };
  // The torso's pixel in the canvas (CSS pixels from its top left), of view k.
  api.torsoPixel = (k = 0) => {
    const v = api.views[k];
    if (!v || !v.torso) return null;
    const p = new THREE.Vector3(v.torso[0], v.torso[1], v.torso[2]).project(camera);
    const r = renderer.domElement.getBoundingClientRect();
    return [r.left + (p.x + 1) / 2 * r.width, r.top + (1 - p.y) / 2 * r.height];
  };
  api.torso = (k = 0) => (api.views[k] && api.views[k].torso ? Array.from(api.views[k].torso) : null);
  const draw = () => { rig.update(api.views[0] && api.views[0].torso); renderer.render(world, camera); };

  if (CONFIG.mode === 'replay') replay(THREE, world, rig, plot, api, draw);
  else live(THREE, world, rig, plot, api, draw);
}

function replay(THREE, world, rig, plot, api, draw) {
  const data = JSON.parse(document.getElementById('replay-data').textContent);
  document.title = data.title;
  $('title').textContent = data.title;
  $('env-label').style.display = 'none';
  // Solid tracks first, so the followed torso and the plot are a solid one's.
  const tracks = data.tracks.slice().sort((a, b) => a.ghost - b.ghost);
  api.views = tracks.map((t) => new RobotView(THREE, world, t.scene, t.ghost));
  const legend = $('tracks');
  tracks.forEach((t) => {
    const li = document.createElement('li');
    li.textContent = `${t.name}${t.ghost ? ' (ghost)' : ''}: ${t.note}`;
    legend.appendChild(li);
  });
  plot.setNames(tracks[0].scene.cpg);
  const end = Math.max(...tracks.map((t) => t.frames[t.frames.length - 1].t));
  const slider = $('time');
  slider.max = end;
  slider.step = Math.min(...tracks.map((t) => (t.frames.length > 1 ? t.frames[1].t - t.frames[0].t : end || 1)));
  let playing = true, speed = 1, last = null;
  const playButton = $('play');
  const setPlaying = (p) => { playing = p; playButton.textContent = p ? 'Pause' : 'Play'; last = null; };
  playButton.addEventListener('click', () => {
    if (!playing && api.time >= end) api.time = 0;
    setPlaying(!playing);
  });
  $('speed').addEventListener('change', (e) => { speed = parseFloat(e.target.value); });
  const show = (t) => {
    api.time = Math.min(Math.max(t, 0), end);
    tracks.forEach((tr, k) => api.views[k].show(tr.frames[frameAt(tr.frames, api.time)]));
    slider.value = api.time;
    $('clock').textContent = `${api.time.toFixed(2)} / ${end.toFixed(2)} s`;
    // A window of PLOT_SECONDS about the time shown, within the plotted track.
    const own = tracks[0].frames, ownEnd = own[own.length - 1].t;
    const t0 = Math.min(Math.max(api.time - PLOT_SECONDS / 2, 0), Math.max(ownEnd - PLOT_SECONDS, 0));
    const t1 = t0 + PLOT_SECONDS;
    plot.draw(own.slice(frameAt(own, t0), frameAt(own, t1) + 1), t0, t1, api.time);
    draw();
  };
  slider.addEventListener('input', () => { setPlaying(false); show(parseFloat(slider.value)); });
  api.setTime = (t) => { setPlaying(false); show(t); };
  api.end = end;
  api.play = () => setPlaying(true);
  api.pause = () => setPlaying(false);
  const params = new URLSearchParams(location.search);
  if (params.has('paused')) setPlaying(false);
  show(params.has('t') ? parseFloat(params.get('t')) : 0);
  const tick = (now) => {
    if (playing) {
      if (last !== null) show(api.time + ((now - last) / 1000) * speed);
      last = now;
      if (api.time >= end) setPlaying(false);
    } else {
      draw();
    }
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
  api.ready = true;
}

function live(THREE, world, rig, plot, api, draw) {
  const params = new URLSearchParams(location.search);
  const token = params.get('token');
  const withToken = (path) => (token ? `${path}${path.includes('?') ? '&' : '?'}token=${encodeURIComponent(token)}` : path);
  const select = $('env');
  const status = $('status');
  $('title').textContent = 'cpggym live view';
  for (const id of ['play', 'speed', 'time']) $(id).disabled = true;
  let source = null, shown = null, history = [];
  const WINDOW = 10; // seconds of CPG outputs plotted
  api.frames = 0;

  function watch(id) {
    if (source) source.close();
    api.views.forEach((v) => v.dispose());
    api.views = [];
    history = [];
    shown = id;
    api.env = id;
    if (id === null) return;
    source = new EventSource(withToken(`/api/envs/${id}/events`));
    source.addEventListener('scene', (e) => {
      const scene = JSON.parse(e.data);
      api.views.forEach((v) => v.dispose());
      api.views = [new RobotView(THREE, world, scene, false)];
      plot.setNames(scene.cpg);
    });
    source.addEventListener('frame', (e) => {
      const f = JSON.parse(e.data);
      if (!api.views.length) return;
      if (history.length && f.t < history[history.length - 1].t) history = []; // a new episode
      history.push(f);
      while (history.length && history[0].t < f.t - WINDOW) history.shift();
      api.views[0].show(f);
      api.time = f.t;
      api.frames += 1;
      status.textContent = `env ${id}: t = ${f.t.toFixed(2)} s`;
      $('clock').textContent = `${f.t.toFixed(2)} s`;
      plot.draw(history, Math.max(0, f.t - WINDOW), Math.max(WINDOW, f.t), f.t);
    });
    source.addEventListener('waiting', (e) => { status.textContent = `env ${id}: ${JSON.parse(e.data).message}`; });
    source.addEventListener('gone', (e) => {
      status.textContent = `env ${id}: ${JSON.parse(e.data).message}`;
      source.close();
      source = null;
    });
  }

  async function refresh() {
    try {
      const r = await fetch(withToken('/api/envs'));
      const envs = (await r.json()).envs;
      const ids = envs.map((e) => e.env);
      const want = params.has('env') ? parseInt(params.get('env'), 10) : null;
      select.innerHTML = '';
      for (const e of envs) {
        const o = document.createElement('option');
        o.value = e.env;
        o.textContent = `env ${e.env} (${e.mode}${e.episode ? '' : ', not reset'})`;
        select.appendChild(o);
      }
      let pick = shown !== null && ids.includes(shown) ? shown : (want !== null && ids.includes(want) ? want : (ids.length ? ids[0] : null));
      if (pick !== null) select.value = pick;
      if (!ids.length) status.textContent = 'no envs on this server yet';
      if (pick !== shown || (pick !== null && !source)) watch(pick);
    } catch (e) {
      status.textContent = 'server unreachable';
    }
  }
  select.addEventListener('change', () => watch(parseInt(select.value, 10)));
  refresh();
  setInterval(refresh, 2000);
  const tick = () => { draw(); requestAnimationFrame(tick); };
  requestAnimationFrame(tick);
  api.ready = true;
}

main();
