// The 3D view of the arm, from the model (three.js): the backbone's arc, the three sPAMs
// around it, and the tip frame, rebuilt from each state message (20 Hz). The geometry is the
// paper's constant-curvature arc (Eq. 8's bend vector w and the arc length l, as the console
// computes them): the tip at (w_x, w_y) l sinc^2(|w|/2) / 2 laterally and l sinc|w| up, its frame
// turned by |w| about (-w_y, w_x, 0). Drag to orbit, scroll to zoom.
//
// It redraws only when the arm's shape has changed, and no more often than four times what a
// draw costs: with software WebGL (no GPU) a draw can take tens of milliseconds, and a page
// that spent its time drawing would fall behind the state it shows. On a software renderer
// (SwiftShader, llvmpipe) it also draws without antialiasing, at one pixel per CSS pixel, and
// at 5 Hz at most; the view says so.
import * as THREE from "./vendor/three.module.min.js";
import { OrbitControls } from "./vendor/OrbitControls.js";

const host = document.getElementById("arm3d");
const info = { renderer: null, software: false, updates: 0, tip: null, drawMs: 0 };
window.softarm.arm3d = info;
const SPAM_COLORS = [0xe4572e, 0x29b6f6, 0xf3c623];
const POINTS = 24;

const sinc = (x) => (Math.abs(x) < 1e-4 ? 1 - (x * x) / 6 : Math.sin(x) / x);
// The point at fraction s along the arc, and the frame there.
function along(bend, length, s) {
  const b = [bend[0] * s, bend[1] * s];
  const l = length * s;
  const theta = Math.hypot(b[0], b[1]);
  const lateral = 0.5 * sinc(0.5 * theta) ** 2 * l;
  const p = new THREE.Vector3(lateral * b[0], lateral * b[1], l * sinc(theta));
  const q = new THREE.Quaternion();
  if (theta > 1e-12) q.setFromAxisAngle(new THREE.Vector3(-b[1] / theta, b[0] / theta, 0), theta);
  return { p, q };
}

// The WebGL renderer's name, from a throwaway context; null without WebGL.
function rendererName() {
  const gl = document.createElement("canvas").getContext("webgl2") || document.createElement("canvas").getContext("webgl");
  if (!gl) return null;
  const debug = gl.getExtension("WEBGL_debug_renderer_info");
  const name = String(gl.getParameter(debug ? debug.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
  const lose = gl.getExtension("WEBGL_lose_context");
  if (lose) lose.loseContext();
  return name;
}

function start() {
  const name = rendererName();
  info.software = name !== null && /swiftshader|llvmpipe|softpipe|software/i.test(name);
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: !info.software, preserveDrawingBuffer: true });
  } catch (e) {
    host.textContent = "The 3D view needs WebGL, which this browser does not offer.";
    return null;
  }
  info.renderer = name;
  const width = host.clientWidth || 640;
  const height = 300;
  renderer.setSize(width, height);
  renderer.setPixelRatio(info.software ? 1 : window.devicePixelRatio || 1);
  host.append(renderer.domElement);
  if (info.software) {
    const note = document.createElement("div");
    note.className = "note";
    note.textContent = "software rendering (no GPU): the 3D view redraws at 5 Hz";
    host.append(note);
  }
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x101318);
  THREE.Object3D.DEFAULT_UP.set(0, 0, 1);
  const camera = new THREE.PerspectiveCamera(40, width / height, 0.01, 10);
  camera.up.set(0, 0, 1);
  camera.position.set(0.55, -0.75, 0.45);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.set(0, 0, 0.2);
  controls.update();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x303040, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(1, -1, 2);
  scene.add(sun);
  const grid = new THREE.GridHelper(0.6, 12, 0x3a4250, 0x262c36);
  grid.rotation.x = Math.PI / 2;
  scene.add(grid);
  scene.add(new THREE.AxesHelper(0.08));
  const tipFrame = new THREE.AxesHelper(0.07);
  scene.add(tipFrame);
  const materials = [new THREE.MeshStandardMaterial({ color: 0xd8d8d8, transparent: true, opacity: 0.55, roughness: 0.6 }), ...SPAM_COLORS.map((c) => new THREE.MeshStandardMaterial({ color: c, roughness: 0.5 }))];
  const tubes = materials.map((m) => {
    const mesh = new THREE.Mesh(new THREE.BufferGeometry(), m);
    scene.add(mesh);
    return mesh;
  });
  const render = () => renderer.render(scene, camera);
  controls.addEventListener("change", render);
  render();
  return { tubes, tipFrame, render };
}

let view3d = null;
let lastDraw = 0;
let lastShape = "";

function update(state, arm) {
  if (!view3d || !state.arm || !arm) return;
  const now = performance.now();
  const period = info.software ? 200 : 50; // 5 or 20 Hz at most
  if (document.hidden || now - lastDraw < Math.max(period, 4 * info.drawMs)) return;
  const { bend_rad: bend, length_m: length } = state.arm;
  if (!bend.every(Number.isFinite) || !Number.isFinite(length)) return;
  // A tenth of a milliradian and of a millimetre: below what the drawing shows.
  const shape = [...bend, length].map((v) => Math.round(v * 1e4)).join(",");
  if (shape === lastShape) return;
  lastShape = shape;
  lastDraw = now;
  const frames = Array.from({ length: POINTS + 1 }, (_, k) => along(bend, length, k / POINTS));
  const lines = [frames.map((f) => f.p)];
  arm.spam_angles_rad.forEach((a) => {
    const local = new THREE.Vector3(arm.spam_offset_m * Math.cos(a), arm.spam_offset_m * Math.sin(a), 0);
    lines.push(frames.map((f) => local.clone().applyQuaternion(f.q).add(f.p)));
  });
  lines.forEach((points, i) => {
    const radius = 0.5 * (i === 0 ? arm.backbone_diameter_m : arm.spam_diameter_m);
    const mesh = view3d.tubes[i];
    mesh.geometry.dispose();
    mesh.geometry = new THREE.TubeGeometry(new THREE.CatmullRomCurve3(points), POINTS, radius, 10, false);
  });
  const tip = frames[POINTS];
  view3d.tipFrame.position.copy(tip.p);
  view3d.tipFrame.quaternion.copy(tip.q);
  info.tip = tip.p.toArray();
  info.modelTip = state.tip_m; // the console's tip for the state drawn
  info.updates += 1;
  view3d.render();
  info.drawMs = performance.now() - now;
}

view3d = start();
// Each state message, after the page's own handling.
window.softarm.onState = window.softarm.onState || [];
window.softarm.onState.push((s) => update(s, window.softarm.arm));
