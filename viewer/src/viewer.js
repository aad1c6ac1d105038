// The correspondence viewer of cfm: two shapes side by side under one camera, the second
// coloured through the point map, the geodesic error as a heat map with its colour bar and
// the Princeton curve.
//
// Two modes, chosen by the page:
// * served by `cfm serve` at `/`: a form uploads two meshes (or names stored ids), runs
//   `POST /match` and, with a ground-truth file, `POST /evaluate`, and fetches both meshes'
//   geometry from `GET /meshes/{id}/geometry`;
// * written by `cfm view`: everything is embedded in the page (`<script id="cfm-data">`).
//
// Directions follow cfm's reports: `target_to_source[y]` is the source vertex of target
// vertex y, `source_to_target[x]` the target vertex of source vertex x.
import {
  AmbientLight,
  BufferAttribute,
  BufferGeometry,
  Color,
  DirectionalLight,
  DoubleSide,
  Mesh,
  MeshLambertMaterial,
  OrbitControls,
  PerspectiveCamera,
  Raycaster,
  Scene,
  Vector2,
  Vector3,
  WebGLRenderer,
} from 'three';

const $ = (id) => document.getElementById(id);

/** Background of both views (sRGB). */
const BACKGROUND = 0xffffff;
/** Errors at or above this (in units of √area of the source) get the top colour. */
const ERROR_CAP = 0.1;
/** Below this orientation score the pipeline retries (its `retry_below` default). */
const LOW_ORIENTATION = 0.5;
/** Colour of vertices that have no value (no ground-truth row), linear RGB. */
const NO_VALUE = [0.35, 0.35, 0.35];

/** Viridis at nine equally spaced stops (sRGB, 0–255). */
const VIRIDIS = [
  [68, 1, 84], [71, 45, 123], [59, 82, 139], [44, 114, 142], [33, 145, 140],
  [40, 174, 128], [94, 201, 98], [173, 220, 48], [253, 231, 37],
];

/** The sRGB colour (0–1 per channel) of `t` in [0, 1] on viridis. */
function viridis(t) {
  const s = Math.min(Math.max(t, 0), 1) * (VIRIDIS.length - 1);
  const i = Math.min(Math.floor(s), VIRIDIS.length - 2);
  const f = s - i;
  return VIRIDIS[i].map((a, c) => (a + f * (VIRIDIS[i + 1][c] - a)) / 255);
}

/** sRGB channel (0–1) to linear. */
function linear(c) {
  return c <= 0.04045 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4);
}

/** A shape of the view: normalised positions (centred, radius 1), colours and its scene. */
class Shape {
  constructor(geometry) {
    const v = geometry.vertices;
    const n = v.length / 3;
    const lo = [Infinity, Infinity, Infinity];
    const hi = [-Infinity, -Infinity, -Infinity];
    for (let i = 0; i < n; i++) {
      for (let c = 0; c < 3; c++) {
        lo[c] = Math.min(lo[c], v[3 * i + c]);
        hi[c] = Math.max(hi[c], v[3 * i + c]);
      }
    }
    const centre = lo.map((a, c) => (a + hi[c]) / 2);
    let radius = 0;
    for (let i = 0; i < n; i++) {
      let d = 0;
      for (let c = 0; c < 3; c++) d += (v[3 * i + c] - centre[c]) ** 2;
      radius = Math.max(radius, Math.sqrt(d));
    }
    radius = radius > 0 ? radius : 1;
    this.n = n;
    this.positions = new Float32Array(3 * n);
    for (let i = 0; i < 3 * n; i++) this.positions[i] = (v[i] - centre[i % 3]) / radius;
    this.extent = hi.map((a, c) => (a - lo[c]) / radius || 1);
    this.low = lo.map((a, c) => (a - centre[c]) / radius);

    const g = new BufferGeometry();
    g.setAttribute('position', new BufferAttribute(this.positions, 3));
    g.setIndex(new BufferAttribute(Uint32Array.from(geometry.faces), 1));
    g.computeVertexNormals();
    this.colors = new Float32Array(3 * n);
    g.setAttribute('color', new BufferAttribute(this.colors, 3));
    this.geometry = g;
    this.mesh = new Mesh(g, new MeshLambertMaterial({ vertexColors: true, side: DoubleSide }));
    this.scene = new Scene();
    this.scene.background = new Color(BACKGROUND);
    // Lambert shading scales the linear colour by (ambient + directional · cos θ) / π, at most
    // 0.95 here: no channel clips, so a colour keeps its chromaticity under any shading.
    this.scene.add(new AmbientLight(0xffffff, 1.0));
    this.light = new DirectionalLight(0xffffff, 2.0);
    this.scene.add(this.light);
    this.scene.add(this.mesh);
  }

  /**
   * A smooth colour field: each sRGB channel follows one coordinate axis; returned as linear
   * RGB, what the vertex colours hold.
   */
  field() {
    const out = new Float32Array(3 * this.n);
    for (let i = 0; i < this.n; i++) {
      for (let c = 0; c < 3; c++) {
        const t = (this.positions[3 * i + c] - this.low[c]) / this.extent[c];
        out[3 * i + c] = linear(0.1 + 0.85 * t);
      }
    }
    return out;
  }

  setColors(colors) {
    this.colors.set(colors);
    this.geometry.getAttribute('color').needsUpdate = true;
  }
}

/** Colours of `to` carried from `from` through `map` (`map[i]`: vertex of `from`). */
function transfer(fromColors, map) {
  const out = new Float32Array(3 * map.length);
  map.forEach((j, i) => {
    out[3 * i] = fromColors[3 * j];
    out[3 * i + 1] = fromColors[3 * j + 1];
    out[3 * i + 2] = fromColors[3 * j + 2];
  });
  return out;
}

/** The two views, their shared camera and controls. */
class View {
  constructor(canvas) {
    this.canvas = canvas;
    this.renderer = new WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.renderer.setScissorTest(true);
    this.camera = new PerspectiveCamera(35, 1, 0.01, 100);
    this.camera.position.set(0, 0, 4);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.addEventListener('change', () => this.render());
    this.raycaster = new Raycaster();
    this.shapes = null;
    new ResizeObserver(() => this.resize()).observe(canvas);
  }

  resize() {
    const w = this.canvas.clientWidth;
    const h = this.canvas.clientHeight;
    if (!w || !h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / 2 / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  /** Shows `source` and `target` ({vertices, faces}), the camera looking at both whole. */
  show(source, target) {
    for (const s of this.shapes || []) s.geometry.dispose();
    this.shapes = [new Shape(source), new Shape(target)];
    const w = this.canvas.clientWidth || 800;
    const h = this.canvas.clientHeight || 600;
    const aspect = w / 2 / h;
    const half = Math.tan((this.camera.fov * Math.PI) / 360);
    this.camera.position.set(0, 0, 1.1 / (half * Math.min(1, aspect)));
    this.controls.target.set(0, 0, 0);
    this.controls.update();
    this.resize();
  }

  render() {
    if (!this.shapes) return;
    const w = this.canvas.clientWidth;
    const h = this.canvas.clientHeight;
    this.shapes.forEach((s, side) => {
      s.light.position.copy(this.camera.position);
      this.renderer.setViewport(side * w / 2, 0, w / 2, h);
      this.renderer.setScissor(side * w / 2, 0, w / 2, h);
      this.renderer.render(s.scene, this.camera);
    });
  }

  /**
   * Where vertices are drawn: page coordinates (CSS pixels) of vertex `v` of shape `side`
   * (0 source, 1 target), whether it is the first surface along its ray, and the cosine
   * between its normal and the direction to the camera.
   */
  project(side, vertices) {
    const s = this.shapes[side];
    const rect = this.canvas.getBoundingClientRect();
    const w = rect.width / 2;
    const normals = s.geometry.getAttribute('normal');
    return vertices.map((v) => {
      const p = new Vector3().fromArray(s.positions, 3 * v);
      const ndc = p.clone().project(this.camera);
      const inside = Math.abs(ndc.x) <= 1 && Math.abs(ndc.y) <= 1;
      this.raycaster.setFromCamera(new Vector2(ndc.x, ndc.y), this.camera);
      const hits = inside ? this.raycaster.intersectObject(s.mesh) : [];
      const distance = p.distanceTo(this.camera.position);
      const visible = hits.length > 0 && hits[0].distance > distance - 0.01;
      const toCamera = this.camera.position.clone().sub(p).normalize();
      const facing = Math.abs(new Vector3().fromBufferAttribute(normals, v).dot(toCamera));
      return {
        x: rect.left + side * w + ((ndc.x + 1) / 2) * w,
        y: rect.top + ((1 - ndc.y) / 2) * rect.height,
        visible,
        facing,
      };
    });
  }
}

/** The page: a loaded result and the switches over it. */
class Viewer {
  constructor() {
    this.view = new View($('canvas'));
    this.data = null;
    for (const r of document.querySelectorAll('input[name=direction]')) {
      r.addEventListener('change', () => this.colour());
    }
  }

  /** Shows `data`: {source, target ({name, vertices, faces}), report, evaluation|null}. */
  show(data) {
    this.data = data;
    const { report, evaluation } = data;
    $('label-source').textContent = `source X: ${data.source.name} (${report.n_source} vertices)`;
    $('label-target').textContent = `target Y: ${data.target.name} (${report.n_target} vertices)`;
    this.view.show(data.source, data.target);
    $('heat-choice').hidden = !evaluation;
    const reverse = document.querySelector('input[name=direction][value=s2t]');
    reverse.disabled = !report.source_to_target;
    if ((!evaluation && this.direction() === 'error') || (reverse.disabled && reverse.checked)) {
      this.setDirection('t2s');
    }
    this.facts();
    if (evaluation) {
      this.errors = new Float64Array(report.n_target).fill(NaN);
      evaluation.rows.forEach((y, i) => {
        const e = evaluation.errors[i];
        this.errors[y] = e === null ? NaN : e;
      });
      drawColorbar($('colorbar'));
      drawCurve($('curve'), evaluation);
      $('curve-summary').textContent =
        `mean error ${evaluation.mean === null ? 'n/a' : evaluation.mean.toFixed(4)}, AUC ${evaluation.auc.toFixed(3)} on [0, ${evaluation.t_max}], ${evaluation.rows.length} truth rows`;
    }
    this.colour();
  }

  direction() {
    return document.querySelector('input[name=direction]:checked').value;
  }

  setDirection(value) {
    document.querySelector(`input[name=direction][value=${value}]`).checked = true;
    this.colour();
  }

  /** Colours both shapes for the chosen switch and redraws. */
  colour() {
    if (!this.data) return;
    const [src, tgt] = this.view.shapes;
    const { report } = this.data;
    const mode = this.direction();
    $('heat').hidden = mode !== 'error';
    if (mode === 't2s') {
      const base = src.field();
      src.setColors(base);
      tgt.setColors(transfer(base, report.target_to_source));
    } else if (mode === 's2t') {
      const base = tgt.field();
      tgt.setColors(base);
      src.setColors(transfer(base, report.source_to_target));
    } else {
      src.setColors(new Float32Array(3 * src.n).fill(NO_VALUE[0]));
      const out = new Float32Array(3 * tgt.n);
      this.errors.forEach((e, y) => {
        const c = Number.isNaN(e) ? NO_VALUE : viridis(e / ERROR_CAP).map(linear);
        out.set(c, 3 * y);
      });
      tgt.setColors(out);
    }
    this.view.render();
  }

  facts() {
    const { report, evaluation } = this.data;
    const d = report.diagnostics || {};
    const fmt = (x, digits = 3) => (x === null || x === undefined ? 'n/a' : Number(x).toFixed(digits));
    const rows = [
      ['method', report.method ? `${report.method} + ${report.refine}` : 'n/a'],
      ['basis k', report.k ? `${report.k_init} → ${report.k}` : 'n/a'],
      ['orientation score', fmt(d.orientation)],
      ['‖C2·C1 − I‖', fmt(d.coupling_residual)],
      ['spectral energy', fmt(d.spectral_energy, 4)],
    ];
    if (d.orientation_retry && d.orientation_retry.length) {
      rows.push(['orientation retry', `${d.orientation_retry.length} candidates`]);
    }
    if (d.proxy) rows.push(['proxies', `${d.proxy.source_vertices} / ${d.proxy.target_vertices}`]);
    if (evaluation) rows.push(['mean geodesic error', fmt(evaluation.mean, 4)]);
    fillTable($('facts'), rows);
    const secs = Object.entries(report.seconds || {}).sort((a, b) => b[1] - a[1]);
    fillTable($('timings'), secs.map(([k, s]) => [k, s.toFixed(3)]));

    const warning = $('warning');
    const o = d.orientation;
    if (o === null || o === undefined) {
      warning.textContent = 'The orientation score is undefined: every image triangle is degenerate.';
    } else if (o < 0) {
      warning.textContent = `The orientation score is ${o.toFixed(2)}: the map is probably mirrored (left and right swapped).`;
    } else if (o < LOW_ORIENTATION) {
      warning.textContent = `The orientation score is ${o.toFixed(2)}, below ${LOW_ORIENTATION}: parts of the map may be flipped.`;
    }
    warning.hidden = !(o === null || o === undefined || o < LOW_ORIENTATION);
  }
}

function fillTable(table, rows) {
  table.replaceChildren(...rows.map(([k, v]) => {
    const tr = document.createElement('tr');
    const a = document.createElement('td');
    const b = document.createElement('td');
    a.textContent = k;
    b.textContent = v;
    b.className = 'num';
    tr.append(a, b);
    return tr;
  }));
}

function drawColorbar(canvas) {
  const g = canvas.getContext('2d');
  const { width: w, height: h } = canvas;
  g.clearRect(0, 0, w, h);
  const bar = { x: 20, y: 10, w: w - 40, h: 34 };
  for (let i = 0; i < bar.w; i++) {
    const [r, gr, b] = viridis(i / (bar.w - 1));
    g.fillStyle = `rgb(${r * 255}, ${gr * 255}, ${b * 255})`;
    g.fillRect(bar.x + i, bar.y, 1, bar.h);
  }
  g.fillStyle = '#1d2330';
  g.font = '22px system-ui, sans-serif';
  g.textAlign = 'center';
  for (let t = 0; t <= 4; t++) {
    const x = bar.x + (t / 4) * bar.w;
    g.fillRect(x - 1, bar.y + bar.h, 2, 8);
    const label = ((t / 4) * ERROR_CAP).toFixed(3) + (t === 4 ? '+' : '');
    g.fillText(label, Math.min(Math.max(x, 40), w - 40), bar.y + bar.h + 32);
  }
}

/** The Princeton curve: the share of truth rows with error ≤ r, against r. */
function drawCurve(canvas, ev) {
  const g = canvas.getContext('2d');
  const { width: w, height: h } = canvas;
  const box = { x: 70, y: 20, w: w - 110, h: h - 80 };
  g.clearRect(0, 0, w, h);
  g.strokeStyle = '#c9ced8';
  g.lineWidth = 1;
  g.fillStyle = '#1d2330';
  g.font = '20px system-ui, sans-serif';
  for (let i = 0; i <= 4; i++) {
    const y = box.y + box.h - (i / 4) * box.h;
    g.beginPath(); g.moveTo(box.x, y); g.lineTo(box.x + box.w, y); g.stroke();
    g.textAlign = 'right';
    g.fillText(`${i * 25}%`, box.x - 8, y + 7);
    const x = box.x + (i / 4) * box.w;
    g.beginPath(); g.moveTo(x, box.y); g.lineTo(x, box.y + box.h); g.stroke();
    g.textAlign = 'center';
    g.fillText(((i / 4) * ev.t_max).toFixed(3), x, box.y + box.h + 26);
  }
  g.fillText('geodesic error / √area', box.x + box.w / 2, h - 8);
  g.strokeStyle = '#3b6fd8';
  g.lineWidth = 3;
  g.beginPath();
  ev.thresholds.forEach((r, i) => {
    const x = box.x + (r / ev.t_max) * box.w;
    const y = box.y + box.h - ev.curve[i] * box.h;
    if (i === 0) g.moveTo(x, y); else g.lineTo(x, y);
  });
  g.stroke();
}

/** An error answer of the server (an RFC 9457 problem) or of the page itself. */
class ProblemError extends Error {
  constructor(problem) {
    super(problem.detail || problem.title);
    this.problem = problem;
  }
}

function showProblem(p) {
  $('problem-title').textContent = p.title || 'Error';
  $('problem-detail').textContent = p.detail || '';
  const meta = [];
  if (p.status) meta.push(`HTTP ${p.status}`);
  if (p.field) meta.push(`field: ${p.field}`);
  if (p.request) meta.push(p.request);
  if (p.slot) meta.push(`the ${p.slot} mesh`);
  $('problem-meta').textContent = meta.join(' · ');
  $('problem').hidden = false;
}

function status(text) {
  $('status').textContent = text;
}

/** Marks the page's state for its users and its tests: `busy`, `ready` or `error`. */
function settle(state) {
  // Two frames: the drawing is on screen before anyone reads it.
  requestAnimationFrame(() => requestAnimationFrame(() => { document.body.dataset.state = state; }));
}

/** The served mode: the form, the calls to the server. */
class Client {
  constructor(viewer) {
    this.viewer = viewer;
    $('inputs').hidden = false;
    $('inputs').addEventListener('submit', (e) => {
      e.preventDefault();
      this.run();
    });
    for (const side of ['source', 'target', 'truth']) this.dropZone(side);
  }

  dropZone(side) {
    const slot = $(`slot-${side}`);
    slot.addEventListener('dragover', (e) => { e.preventDefault(); slot.classList.add('over'); });
    slot.addEventListener('dragleave', () => slot.classList.remove('over'));
    slot.addEventListener('drop', (e) => {
      e.preventDefault();
      slot.classList.remove('over');
      if (e.dataTransfer.files.length) $(`${side}-file`).files = e.dataTransfer.files;
    });
  }

  async call(method, path, body, contentType) {
    const headers = {};
    const key = $('api-key').value.trim();
    if (key) headers.Authorization = `Bearer ${key}`;
    if (contentType) headers['Content-Type'] = contentType;
    let resp;
    try {
      resp = await fetch(path, { method, body, headers });
    } catch (e) {
      throw new ProblemError({ title: 'The server did not answer', detail: `${method} ${path}: ${e.message}` });
    }
    if (resp.ok) return resp.json();
    let problem = null;
    if ((resp.headers.get('content-type') || '').includes('json')) {
      problem = await resp.json().catch(() => null);
    }
    problem = problem || { title: resp.statusText, detail: await resp.text().catch(() => '') };
    problem.status = problem.status || resp.status;
    problem.request = `${method} ${path}`;
    throw new ProblemError(problem);
  }

  /** The id of the mesh of slot `side`: its file uploaded, else the id typed in. */
  async meshId(side) {
    const file = $(`${side}-file`).files[0];
    if (file) {
      status(`uploading the ${side} (${file.name}, ${(file.size / 1e6).toFixed(1)} MB)…`);
      const ext = (file.name.split('.').pop() || '').toLowerCase();
      const query = ['off', 'ply', 'obj'].includes(ext) ? `?format=${ext}` : '';
      try {
        const info = await this.call('POST', `/meshes${query}`, file, 'application/octet-stream');
        return { id: info.id, name: file.name };
      } catch (e) {
        if (e instanceof ProblemError) e.problem.slot = `${side} (${file.name})`;
        throw e;
      }
    }
    const id = $(`${side}-id`).value.trim();
    if (!id) {
      throw new ProblemError({ title: 'Missing input', detail: `choose a ${side} mesh file or type a stored mesh id` });
    }
    return { id, name: id.slice(0, 12) };
  }

  async run() {
    const button = $('run');
    button.disabled = true;
    $('problem').hidden = true;
    document.body.dataset.state = 'busy';
    const t0 = performance.now();
    try {
      const source = await this.meshId('source');
      const target = await this.meshId('target');
      status('matching…');
      const body = JSON.stringify({ source: source.id, target: target.id });
      const [report, gs, gt] = await Promise.all([
        this.call('POST', '/match', body, 'application/json'),
        this.call('GET', `/meshes/${source.id}/geometry`),
        this.call('GET', `/meshes/${target.id}/geometry`),
      ]);
      let evaluation = null;
      const truth = $('truth-file').files[0];
      if (truth) {
        status('evaluating against the ground truth…');
        evaluation = await this.call('POST', '/evaluate', JSON.stringify({
          source: source.id,
          target_to_source: report.target_to_source,
          truth: await truth.text(),
        }), 'application/json');
      }
      this.viewer.show({
        source: { name: source.name, ...gs },
        target: { name: target.name, ...gt },
        report,
        evaluation,
      });
      status(`done in ${((performance.now() - t0) / 1000).toFixed(2)} s (the server's stages are on the right)`);
      settle('ready');
    } catch (e) {
      showProblem(e instanceof ProblemError ? e.problem : { title: 'The viewer failed', detail: String(e) });
      status('');
      settle('error');
    } finally {
      button.disabled = false;
    }
  }
}

const viewer = new Viewer();
/** For scripts and tests driving the page. */
window.cfmViewer = {
  project: (side, vertices) => viewer.view.project(side, vertices),
  setDirection: (value) => viewer.setDirection(value),
};
const embedded = $('cfm-data');
if (embedded) {
  try {
    viewer.show(JSON.parse(embedded.textContent));
    status('');
    settle('ready');
  } catch (e) {
    showProblem({ title: 'The embedded result cannot be shown', detail: String(e) });
    settle('error');
  }
} else {
  new Client(viewer);
  status('choose two meshes (files or stored ids), then Match');
  settle('idle');
}
