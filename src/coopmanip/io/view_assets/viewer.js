// coopmanip view: places what coopmanip.io.view computed (poses per frame) in a three.js scene.
// three.js and its orbit controls are inlined in the page as text and imported from blob URLs,
// so the page fetches nothing. window.coopmanipView is a small hook for scripts and tests.

const hook = (window.coopmanipView = { ready: false });
const $ = (id) => document.getElementById(id);

function fail(message) {
  const div = document.createElement('div');
  div.id = 'failure';
  div.textContent = message;
  document.body.appendChild(div);
  console.error(message);
}

const D = JSON.parse($('scene-data').textContent);
const blobUrl = (text) => URL.createObjectURL(new Blob([text], { type: 'text/javascript' }));
const threeUrl = blobUrl($('three-module').textContent);
const THREE = await import(threeUrl);
const { OrbitControls } = await import(
  blobUrl($('orbit-controls').textContent.replace(/from\s*(['"])three\1/g, `from '${threeUrl}'`)));

const MOTION = '#17becf', SQUEEZE = '#e6007e', DESIRED = '#555555', PATH = '#d62728';
const F = D.t.length;
const centre = new THREE.Vector3(...D.bounds.centre);
const R = D.bounds.radius;
const linkRadius = D.link_radius;

// --- renderer, camera, lights ------------------------------------------------------------------
const container = $('view');
let renderer;
try {
  renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
} catch (err) {
  fail(`coopmanip view: this browser cannot draw WebGL (${err.message})`);
  throw err;
}
renderer.setPixelRatio(window.devicePixelRatio || 1);
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color('#f6f6f6');
const camera = new THREE.PerspectiveCamera(40, 1, R / 200, R * 200);
camera.up.set(0, 0, 1);
camera.position.copy(centre).add(D.planar ? new THREE.Vector3(0, -1.4 * R, 3.4 * R)
                                           : new THREE.Vector3(1.6 * R, -2.8 * R, 1.5 * R));
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.copy(centre);
controls.update();
scene.add(new THREE.HemisphereLight('#ffffff', '#8a8a8a', 2.2));
const sun = new THREE.DirectionalLight('#ffffff', 2.0);
sun.position.set(centre.x + 2 * R, centre.y - 3 * R, centre.z + 5 * R);
scene.add(sun);
const grid = new THREE.GridHelper(2 * Math.ceil(3 * R * 10) / 10, 20, '#b0b0b0', '#dddddd');
grid.rotation.x = Math.PI / 2; // into the x-y plane (z up)
grid.position.set(centre.x, centre.y, D.planar ? -3 * linkRadius : 0);
scene.add(grid);
scene.add(new THREE.AxesHelper(0.3 * R));

// --- helpers -----------------------------------------------------------------------------------
const Y = new THREE.Vector3(0, 1, 0);
const material = (colour, extra = {}) => new THREE.MeshStandardMaterial({ color: colour, roughness: 0.55,
                                                                         metalness: 0.1, ...extra });
const unitCylinder = new THREE.CylinderGeometry(1, 1, 1, 20).translate(0, 0.5, 0); // from y = 0 to y = 1
const unitCone = new THREE.ConeGeometry(1, 1, 20).translate(0, -0.5, 0); // tip at y = 0
const sphere = new THREE.SphereGeometry(1, 20, 14);
const vec = (a, i) => new THREE.Vector3(a[i], a[i + 1], a[i + 2]);
const bytes = (b64) => Uint8Array.from(atob(b64), (c) => c.charCodeAt(0)).buffer;

function placeSegment(mesh, a, b, radius) {
  const d = new THREE.Vector3().subVectors(b, a);
  const length = d.length();
  mesh.visible = length > 1e-6;
  if (!mesh.visible) return;
  mesh.position.copy(a);
  mesh.quaternion.setFromUnitVectors(Y, d.divideScalar(length));
  mesh.scale.set(radius, length, radius);
}

function makeArrow(colour) {
  const group = new THREE.Group();
  const mat = material(colour);
  const shaft = new THREE.Mesh(unitCylinder, mat);
  const head = new THREE.Mesh(unitCone, mat);
  group.add(shaft, head);
  scene.add(group);
  const set = (origin, force) => {
    const length = force.length() * D.forces.metres_per_newton;
    group.visible = length > 1e-5;
    if (!group.visible) return;
    const headLength = Math.min(0.35 * length, 0.08 * R), r = Math.min(0.5 * linkRadius, 0.15 * length);
    group.position.copy(origin);
    group.quaternion.setFromUnitVectors(Y, force.clone().normalize());
    shaft.scale.set(r, length - headLength, r);
    head.position.set(0, length, 0);
    head.scale.set(2.2 * r, headLength, 2.2 * r);
  };
  return { group, set };
}

function visualGeometry(v) {
  if (v.kind === 'mesh') {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(bytes(v.positions)), 3));
    g.setIndex(new THREE.BufferAttribute(new Uint32Array(bytes(v.indices)), 1));
    g.computeVertexNormals();
    return g;
  }
  if (v.kind === 'box') return new THREE.BoxGeometry(...v.size);
  if (v.kind === 'cylinder') return new THREE.CylinderGeometry(v.radius, v.radius, v.length, 24).rotateX(Math.PI / 2);
  if (v.kind === 'capsule') return new THREE.CapsuleGeometry(v.radius, v.length, 8, 20).rotateX(Math.PI / 2);
  if (v.kind === 'sphere') return new THREE.SphereGeometry(v.radius, 24, 16);
  return null;
}

const isDefaultGrey = (c) => c.length >= 3 && c.slice(0, 3).every((x) => Math.abs(x - 0.9) < 1e-6);

// --- arms --------------------------------------------------------------------------------------
const arms = D.arms.map((arm) => {
  const nPoints = arm.points[0].length / 3;
  const visuals = arm.visuals.map((v) => {
    const g = visualGeometry(v);
    if (!g) return null;
    const c = v.colour;
    const mesh = new THREE.Mesh(g, isDefaultGrey(c) ? material(arm.colour)
      : material(new THREE.Color(c[0], c[1], c[2]), c[3] < 1 ? { transparent: true, opacity: c[3] } : {}));
    scene.add(mesh);
    return mesh;
  });
  const drawn = visuals.some((v) => v);
  const links = drawn ? [] : Array.from({ length: nPoints - 1 }, () => {
    const m = new THREE.Mesh(unitCylinder, material(arm.colour));
    scene.add(m);
    return m;
  });
  const joints = drawn ? [] : arm.joints.map((row, j) => {
    const passive = arm.passive[j];
    const m = new THREE.Mesh(sphere, material(passive ? '#ffffff' : '#333333'));
    m.scale.setScalar((passive ? 1.9 : 1.35) * linkRadius);
    scene.add(m);
    return { row, mesh: m };
  });
  const base = new THREE.Mesh(new THREE.BoxGeometry(1, 1, 0.5), material('#666666'));
  base.scale.setScalar(4 * linkRadius);
  scene.add(base);
  return { arm, visuals, links, joints, base };
});

// --- the object, grasps, paths, forces ---------------------------------------------------------
const edges = D.object.edges;
const box = new THREE.Mesh(new THREE.BoxGeometry(...edges), material('#3a3a3a', { transparent: true, opacity: 0.8 }));
box.add(new THREE.LineSegments(new THREE.EdgesGeometry(box.geometry), new THREE.LineBasicMaterial({ color: '#000' })));
scene.add(box);
const graspDots = D.arms.map(() => {
  const m = new THREE.Mesh(sphere, material('#000000'));
  m.scale.setScalar(0.9 * linkRadius);
  scene.add(m);
  return m;
});
function line(points, colour, dashed) {
  const g = new THREE.BufferGeometry().setFromPoints(points.map((p) => new THREE.Vector3(...p)));
  const mat = dashed ? new THREE.LineDashedMaterial({ color: colour, dashSize: 0.03 * R, gapSize: 0.02 * R })
                     : new THREE.LineBasicMaterial({ color: colour });
  const l = new THREE.Line(g, mat);
  if (dashed) l.computeLineDistances();
  scene.add(l);
  return l;
}
line(D.path_desired, DESIRED, true);
line(D.path, PATH, false);
const arrows = D.arms.map(() => ({ motion: makeArrow(MOTION), squeeze: makeArrow(SQUEEZE) }));

// --- frames ------------------------------------------------------------------------------------
let frame = 0;
function setFrame(k) {
  frame = Math.max(0, Math.min(F - 1, Math.round(k)));
  for (const a of arms) {
    const p = a.arm.points[frame];
    const at = (row) => vec(p, 3 * row);
    a.links.forEach((m, s) => placeSegment(m, at(s), at(s + 1), linkRadius));
    a.joints.forEach(({ row, mesh }) => mesh.position.copy(at(row)));
    a.base.position.copy(at(0)).add(new THREE.Vector3(0, 0, -1.5 * linkRadius)); // a plate under the base
    if (a.arm.visual_poses) {
      const q = a.arm.visual_poses[frame];
      a.visuals.forEach((m, g) => {
        if (!m) return;
        m.position.set(q[7 * g], q[7 * g + 1], q[7 * g + 2]);
        m.quaternion.set(q[7 * g + 3], q[7 * g + 4], q[7 * g + 5], q[7 * g + 6]);
      });
    }
  }
  box.position.set(...D.object.centre[frame]);
  box.quaternion.set(...D.object.quaternion[frame]);
  const g = D.grasps[frame], fm = D.forces.motion[frame], fs = D.forces.squeeze[frame];
  arrows.forEach((a, i) => {
    const origin = vec(g, 3 * i);
    graspDots[i].position.copy(origin);
    a.motion.set(origin, vec(fm, 3 * i));
    a.squeeze.set(origin, vec(fs, 3 * i));
  });
  slider.value = String(frame);
  $('time').textContent = `t = ${D.t[frame].toFixed(2)} s / ${D.t[F - 1].toFixed(2)} s`;
  render();
}

function render() {
  renderer.render(scene, camera);
}

function resize() {
  const w = container.clientWidth || 1, h = container.clientHeight || 1;
  renderer.setSize(w, h);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  render();
}

// --- play / pause ------------------------------------------------------------------------------
const slider = $('slider');
const button = $('play');
slider.max = String(F - 1);
let playing = false, startWall = 0, startT = 0;
function tick(now) {
  if (!playing) return;
  const target = startT + (now - startWall) / 1000;
  let k = frame;
  while (k + 1 < F && D.t[k + 1] <= target) k += 1;
  if (k !== frame) setFrame(k);
  if (k >= F - 1) pause();
  else requestAnimationFrame(tick);
}
function play() {
  if (F < 2) return;
  if (frame >= F - 1) setFrame(0);
  playing = true;
  button.textContent = 'pause';
  startWall = performance.now();
  startT = D.t[frame];
  requestAnimationFrame(tick);
}
function pause() {
  playing = false;
  button.textContent = 'play';
}
button.addEventListener('click', () => (playing ? pause() : play()));
slider.addEventListener('input', () => { pause(); setFrame(Number(slider.value)); });
window.addEventListener('keydown', (e) => {
  if (e.target === slider && e.key.startsWith('Arrow')) return; // the slider steps itself
  if (e.key === ' ') { e.preventDefault(); playing ? pause() : play(); }
  else if (e.key === 'ArrowRight') { pause(); setFrame(frame + 1); }
  else if (e.key === 'ArrowLeft') { pause(); setFrame(frame - 1); }
});
controls.addEventListener('change', render);
window.addEventListener('resize', resize);

// --- legend ------------------------------------------------------------------------------------
function legend() {
  const row = (swatch, text) => `<div class="row">${swatch}<span>${text}</span></div>`;
  const bar = (c, dashed) => `<span class="swatch" style="background:${dashed
    ? `repeating-linear-gradient(90deg, ${c} 0 5px, transparent 5px 8px)` : c}"></span>`;
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' })[c]);
  const rows = D.arms.map((a, i) => row(bar(a.colour), `arm ${i + 1}`));
  if (D.arms.some((a) => a.passive.some((p) => p) && !a.visuals.length)) {
    rows.push(row('<span class="dot" style="background:#fff"></span>', 'passive joint'));
  }
  rows.push(row(bar('#3a3a3a'), 'object'), row(bar(DESIRED, true), 'desired path'), row(bar(PATH), 'object COM path'));
  const scale = D.forces.metres_per_newton > 0 ? ` (${(0.1 / D.forces.metres_per_newton).toPrecision(3)} N per 10 cm)` : '';
  rows.push(row(bar(MOTION), `motion force${scale}`), row(bar(SQUEEZE), 'squeeze force'));
  const notes = D.notes.map((n) => `<div class="note">${esc(n)}</div>`).join('');
  $('legend').innerHTML = `<h1>${esc(D.title)}</h1>${rows.join('')}${notes}`;
}
legend();

// --- the hook ----------------------------------------------------------------------------------
Object.defineProperties(hook, {  // live values (Object.assign would copy a getter's value once)
  frame: { get: () => frame, enumerable: true },
  playing: { get: () => playing, enumerable: true },
});
Object.assign(hook, {
  frames: F,
  times: D.t,
  setFrame,
  play,
  pause,
  render,
  /** Objects in the scene by kind: what the page draws now. */
  counts() {
    let meshes = 0;
    scene.traverse((o) => { if (o.isMesh && o.visible) meshes += 1; });
    return {
      meshes,
      arms: arms.length,
      links: arms.reduce((s, a) => s + a.links.filter((m) => m.visible).length, 0),
      visuals: arms.reduce((s, a) => s + a.visuals.filter((m) => m).length, 0),
      arrows: arrows.reduce((s, a) => s + a.motion.group.visible + a.squeeze.group.visible, 0),
    };
  },
  /** Where on the canvas (CSS pixels from its top left) arm i's point `row` is drawn in this frame. */
  project(i, row) {
    const p = vec(D.arms[i].points[frame], 3 * row).project(camera);
    const r = renderer.domElement.getBoundingClientRect();
    return [r.left + (p.x + 1) / 2 * r.width, r.top + (1 - p.y) / 2 * r.height];
  },
});
resize();
setFrame(0);
hook.ready = true;
