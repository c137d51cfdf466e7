// blobmocap viewer: the pose and the ball streamed over a WebSocket, drawn with three.js.
//
// Messages (viewer/server.py): {"type": "hello", cameras, parts, segments, connectors,
// ball_radius_m, floor_half_size_m} first, then {"type": "frame", frame, t_us, joints,
// ball, ball_vel, hit, blobs2d, hud}; binary messages are camera thumbnails
// ([n][n bytes of camera name][JPEG]). World: z up, metres; cam_from_world x_cam = R x + t,
// OpenCV camera axes. three.js is y up: everything of the world hangs under one group
// rotated -90 degrees about x (world (x, y, z) -> three (x, z, -y)).
import * as THREE from "three";

const BACKGROUND = 0x1c2027;
const COLOURS = {
  shirt: 0x3d7bd9, skin: 0xe0ac8a, trousers: 0x8a63c9, socks: 0xf2f2f2,
  ball: 0xffffff, ballHit: 0xffd166, frustum: 0xf1c21b, floor: 0x2a3039,
};
const BLOB_STYLE = {
  torso: ["T", "#4f8ff7"], head: ["H", "#f0b58f"], left_hand: ["LH", "#ffd166"],
  right_hand: ["RH", "#ff9f1c"], left_foot: ["LF", "#6fdc8c"], right_foot: ["RF", "#33b1ff"],
};
// Radius of each part's cylinder, m.
const PART_RADIUS = {
  torso: 0.12, head: 0.045, upper_arm: 0.045, forearm: 0.04, hand: 0.035,
  thigh: 0.07, shank: 0.055, foot: 0.045,
};
const HEAD_RADIUS = 0.105;
const FRUSTUM_DEPTH = 0.4;
const THUMB_WIDTH = 160;

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const token = params.get("token");

// ------------------------------------------------------------------ what tests can read
const api = {
  frames: 0,          // frame messages received
  lastFrame: null,    // the newest frame message
  drawnFrame: null,   // "frame" of the message last drawn
  renders: 0,
  state: "connecting",
  hello: null,
  webgl: false,
  thumbnails: false,
  background: [(BACKGROUND >> 16) & 255, (BACKGROUND >> 8) & 255, BACKGROUND & 255],
  project: (x, y, z) => project(x, y, z),
  setThumbnails: (on) => setThumbnails(on),
};
window.blobmocap = api;

// ------------------------------------------------------------------ three.js scene
const container = $("view");
let renderer = null;
try {
  renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setSize(window.innerWidth, window.innerHeight);
  renderer.setClearColor(BACKGROUND, 1);
  container.appendChild(renderer.domElement);
  api.webgl = true;
} catch (err) {
  console.error("blobmocap: WebGL unavailable", err);
  $("state").textContent = "no WebGL";
}

const scene = new THREE.Scene();
scene.background = new THREE.Color(BACKGROUND);
const world = new THREE.Group();
world.rotation.x = -Math.PI / 2;   // z up (world) -> y up (three), once, here
scene.add(world);

scene.add(new THREE.HemisphereLight(0xffffff, 0x3a3f47, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(3, 6, 4);
scene.add(sun);

const camera = new THREE.PerspectiveCamera(45, window.innerWidth / window.innerHeight, 0.05, 100);
// Orbit about a target in world coordinates (z up): azimuth from +x about +z, elevation.
const orbit = { target: [0, 0, 0.9], azimuth: -Math.PI / 3, elevation: 0.22, distance: 5.2 };
const ORBIT_HOME = { ...orbit, target: [...orbit.target] };

function worldToThree(x, y, z) { return new THREE.Vector3(x, z, -y); }

function placeCamera() {
  const { target, azimuth, elevation, distance } = orbit;
  const eye = [
    target[0] + distance * Math.cos(elevation) * Math.cos(azimuth),
    target[1] + distance * Math.cos(elevation) * Math.sin(azimuth),
    target[2] + distance * Math.sin(elevation),
  ];
  camera.position.copy(worldToThree(...eye));
  camera.lookAt(worldToThree(...target));
  camera.updateMatrixWorld();
  requestRender();
}

let floorGroup = new THREE.Group();
world.add(floorGroup);
function buildFloor(halfSize) {
  world.remove(floorGroup);
  floorGroup = new THREE.Group();
  const plane = new THREE.Mesh(
    new THREE.PlaneGeometry(2 * halfSize, 2 * halfSize),
    new THREE.MeshStandardMaterial({ color: COLOURS.floor, roughness: 1.0 }),
  );
  plane.position.z = -0.002;  // under the grid lines
  floorGroup.add(plane);
  const divisions = Math.max(2, Math.round(2 * halfSize / 0.5));
  const grid = new THREE.GridHelper(2 * halfSize, divisions, 0x6a7482, 0x444c57);
  grid.rotation.x = Math.PI / 2;  // GridHelper lies in its xz plane; the floor is world xy
  floorGroup.add(grid);
  floorGroup.add(new THREE.AxesHelper(0.3));
  world.add(floorGroup);
}

// ------------------------------------------------------------------ avatar
const avatar = new THREE.Group();
world.add(avatar);
let segments = [];   // {a, b, mesh}
let jointBalls = []; // {name, mesh}
let headBall = null;
const Y_AXIS = new THREE.Vector3(0, 1, 0);

function partStyle(name) {
  const kind = name.replace(/^(left|right)_/, "");
  const colour = { torso: "shirt", upper_arm: "shirt", forearm: "shirt", head: "skin", hand: "skin",
    thigh: "trousers", shank: "trousers", foot: "socks" }[kind] || "shirt";
  return { colour: COLOURS[colour], radius: PART_RADIUS[kind] || 0.04 };
}

function buildAvatar(hello) {
  avatar.clear();
  segments = [];
  jointBalls = [];
  const unitCylinder = new THREE.CylinderGeometry(1, 1, 1, 16, 1, true);
  const unitSphere = new THREE.SphereGeometry(1, 20, 14);
  const materials = new Map();
  const material = (colour) => {
    if (!materials.has(colour)) materials.set(colour, new THREE.MeshStandardMaterial({ color: colour, roughness: 0.7 }));
    return materials.get(colour);
  };
  const jointRadius = new Map();
  const jointColour = new Map();
  const addSegment = (a, b, style) => {
    const mesh = new THREE.Mesh(unitCylinder, material(style.colour));
    mesh.scale.set(style.radius, 1, style.radius);
    mesh.visible = false;
    avatar.add(mesh);
    segments.push({ a, b, mesh });
    for (const j of [a, b]) {
      if ((jointRadius.get(j) || 0) < style.radius) { jointRadius.set(j, style.radius); jointColour.set(j, style.colour); }
    }
  };
  const parts = hello.parts || [];
  (hello.segments || []).forEach(([a, b], i) => addSegment(a, b, partStyle(parts[i] || "")));
  for (const [a, b] of hello.connectors || []) addSegment(a, b, { colour: COLOURS.shirt, radius: 0.04 });
  for (const [name, radius] of jointRadius) {
    const mesh = new THREE.Mesh(unitSphere, material(jointColour.get(name)));
    mesh.scale.setScalar(radius);
    mesh.visible = false;
    avatar.add(mesh);
    jointBalls.push({ name, mesh });
  }
  headBall = new THREE.Mesh(unitSphere, material(COLOURS.skin));
  headBall.scale.setScalar(HEAD_RADIUS);
  headBall.visible = false;
  avatar.add(headBall);
}

const pa = new THREE.Vector3();
const pb = new THREE.Vector3();
function updateAvatar(joints) {
  if (!headBall) return;  // no hello yet
  for (const { a, b, mesh } of segments) {
    const ja = joints[a];
    const jb = joints[b];
    if (!ja || !jb) { mesh.visible = false; continue; }
    pa.fromArray(ja);
    pb.fromArray(jb);
    const length = pa.distanceTo(pb);
    if (!(length > 1e-6)) { mesh.visible = false; continue; }
    mesh.position.addVectors(pa, pb).multiplyScalar(0.5);
    mesh.quaternion.setFromUnitVectors(Y_AXIS, pb.sub(pa).divideScalar(length));
    mesh.scale.y = length;
    mesh.visible = true;
  }
  for (const { name, mesh } of jointBalls) {
    const j = joints[name];
    mesh.visible = !!j;
    if (j) mesh.position.fromArray(j);
  }
  const head = joints.head;
  headBall.visible = !!head;
  if (head) headBall.position.fromArray(head);
}

// ------------------------------------------------------------------ ball
let ball = null;
let ballShadow = null;
let hitUntil = 0;
function buildBall(radius) {
  if (ball) { world.remove(ball); world.remove(ballShadow); }
  ball = new THREE.Mesh(new THREE.SphereGeometry(radius, 28, 18),
    new THREE.MeshStandardMaterial({ color: COLOURS.ball, roughness: 0.45 }));
  ball.visible = false;
  ballShadow = new THREE.Mesh(new THREE.CircleGeometry(radius * 0.9, 24),
    new THREE.MeshBasicMaterial({ color: 0x000000, transparent: true, opacity: 0.35, depthWrite: false }));
  ballShadow.position.z = 0.001;
  ballShadow.visible = false;
  world.add(ball, ballShadow);
}

function updateBall(msg) {
  if (!ball) return;
  const xyz = msg.ball;
  ball.visible = !!xyz;
  ballShadow.visible = !!xyz;
  if (!xyz) return;
  ball.position.fromArray(xyz);
  ballShadow.position.set(xyz[0], xyz[1], 0.001);
  if (msg.hit) hitUntil = performance.now() + 300;
  ball.material.color.setHex(performance.now() < hitUntil ? COLOURS.ballHit : COLOURS.ball);
}

// ------------------------------------------------------------------ camera frusta
let frusta = new THREE.Group();
world.add(frusta);
function buildFrusta(cameras) {
  world.remove(frusta);
  frusta = new THREE.Group();
  const points = [];
  for (const cam of cameras) {
    const K = cam.K, R = cam.R, t = cam.t;
    const [w, h] = cam.size;
    // x_world = R^T (x_cam - t)
    const toWorld = (xc) => {
      const d = [xc[0] - t[0], xc[1] - t[1], xc[2] - t[2]];
      return new THREE.Vector3(
        R[0][0] * d[0] + R[1][0] * d[1] + R[2][0] * d[2],
        R[0][1] * d[0] + R[1][1] * d[1] + R[2][1] * d[2],
        R[0][2] * d[0] + R[1][2] * d[1] + R[2][2] * d[2],
      );
    };
    const pixel = (u, v) => {  // K^-1 [u, v, 1] at depth FRUSTUM_DEPTH (no skew assumed)
      const y = (v - K[1][2]) / K[1][1];
      const x = (u - K[0][2] - K[0][1] * y) / K[0][0];
      return toWorld([x * FRUSTUM_DEPTH, y * FRUSTUM_DEPTH, FRUSTUM_DEPTH]);
    };
    const centre = toWorld([0, 0, 0]);
    const corners = [pixel(0, 0), pixel(w, 0), pixel(w, h), pixel(0, h)];
    for (let i = 0; i < 4; i++) points.push(centre, corners[i], corners[i], corners[(i + 1) % 4]);
    const up = pixel(w / 2, -0.25 * h);  // a little roof over the image's top edge
    points.push(corners[0], up, up, corners[1]);
    frusta.add(label(cam.name, centre));
  }
  const geometry = new THREE.BufferGeometry().setFromPoints(points);
  frusta.add(new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color: COLOURS.frustum })));
  world.add(frusta);
}

function label(text, position) {
  const canvas = document.createElement("canvas");
  canvas.width = 256;
  canvas.height = 64;
  const ctx = canvas.getContext("2d");
  ctx.font = "bold 36px monospace";
  ctx.fillStyle = "#f1c21b";
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  ctx.fillText(text, 128, 32);
  const sprite = new THREE.Sprite(new THREE.SpriteMaterial({ map: new THREE.CanvasTexture(canvas), depthTest: false }));
  sprite.scale.set(0.6, 0.15, 1);
  sprite.position.copy(position).add(new THREE.Vector3(0, 0, 0.2));
  return sprite;
}

// ------------------------------------------------------------------ rendering
let renderPending = false;
let pendingFrame = null;
function requestRender() {
  if (renderPending) return;
  renderPending = true;
  requestAnimationFrame(draw);
}

function draw() {
  renderPending = false;
  const msg = pendingFrame;
  pendingFrame = null;
  if (msg) {
    if (msg.joints) updateAvatar(msg.joints);
    updateBall(msg);
    updateHud(msg);
    if (api.thumbnails) drawThumbnails(msg);
  }
  if (renderer) {
    renderer.render(scene, camera);
    api.renders += 1;
  }
  if (msg) api.drawnFrame = msg.frame;
  if (performance.now() < hitUntil) requestRender();
}

function project(x, y, z) {
  // The page pixel (CSS px from the top left) where world point (x, y, z) m is drawn.
  world.updateMatrixWorld();
  camera.updateMatrixWorld();
  const v = new THREE.Vector3(x, y, z).applyMatrix4(world.matrixWorld).project(camera);
  const rect = (renderer ? renderer.domElement : container).getBoundingClientRect();
  return [rect.left + (v.x + 1) / 2 * rect.width, rect.top + (1 - v.y) / 2 * rect.height];
}

window.addEventListener("resize", () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  if (renderer) renderer.setSize(window.innerWidth, window.innerHeight);
  requestRender();
});

// Orbit with the mouse: drag turns, wheel zooms, double-click goes home.
let drag = null;
container.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; container.setPointerCapture(e.pointerId); });
container.addEventListener("pointerup", (e) => { drag = null; container.releasePointerCapture(e.pointerId); });
container.addEventListener("pointermove", (e) => {
  if (!drag) return;
  orbit.azimuth -= (e.clientX - drag[0]) * 0.006;
  orbit.elevation = Math.min(1.5, Math.max(-0.1, orbit.elevation + (e.clientY - drag[1]) * 0.006));
  drag = [e.clientX, e.clientY];
  placeCamera();
});
container.addEventListener("wheel", (e) => {
  e.preventDefault();
  orbit.distance = Math.min(30, Math.max(1, orbit.distance * Math.exp(e.deltaY * 0.001)));
  placeCamera();
}, { passive: false });
container.addEventListener("dblclick", () => { Object.assign(orbit, ORBIT_HOME, { target: [...ORBIT_HOME.target] }); placeCamera(); });

// ------------------------------------------------------------------ HUD
const rxTimes = [];
function fmt(value, digits) { return typeof value === "number" && isFinite(value) ? value.toFixed(digits) : "-"; }
function updateHud(msg) {
  const hud = msg.hud || {};
  $("hud-frame").textContent = msg.frame ?? "-";
  $("hud-fps").textContent = fmt(hud.fps, 1);
  $("hud-latency").textContent = typeof hud.latency_ms === "number" ? `${hud.latency_ms.toFixed(1)} ms` : "-";
  $("hud-dropped").textContent = hud.dropped ?? "-";
  const now = performance.now();
  while (rxTimes.length && rxTimes[0] < now - 1000) rxTimes.shift();
  $("hud-rx").textContent = String(rxTimes.length);
  const v = msg.ball_vel;
  const speed = v ? Math.hypot(v[0], v[1], v[2]) : NaN;
  $("hud-hit").textContent = msg.hit ? `hit: ${msg.hit}` : `${fmt(speed, 2)} m/s`;
}

function setState(state) {
  api.state = state;
  const el = $("state");
  el.dataset.state = state;
  el.textContent = state;
}

// ------------------------------------------------------------------ thumbnails
const thumbs = new Map();   // camera -> {canvas, size, bitmap}
function thumbFor(name, size) {
  let entry = thumbs.get(name);
  if (entry) return entry;
  const [w, h] = size || [640, 480];
  const canvas = document.createElement("canvas");
  canvas.width = THUMB_WIDTH;
  canvas.height = Math.round(THUMB_WIDTH * h / w);
  const box = document.createElement("div");
  box.className = "thumb";
  const caption = document.createElement("div");
  caption.className = "name";
  caption.textContent = name;
  box.append(canvas, caption);
  $("thumbs").append(box);
  entry = { canvas, size: [w, h], bitmap: null };
  thumbs.set(name, entry);
  return entry;
}

function drawThumbnails(msg) {
  const sizes = new Map((api.hello?.cameras || []).map((c) => [c.name, c.size]));
  for (const [name, blobs] of Object.entries(msg.blobs2d || {})) {
    const entry = thumbFor(name, sizes.get(name));
    const ctx = entry.canvas.getContext("2d");
    const s = entry.canvas.width / entry.size[0];
    if (entry.bitmap) ctx.drawImage(entry.bitmap, 0, 0, entry.canvas.width, entry.canvas.height);
    else { ctx.fillStyle = "#0d0f13"; ctx.fillRect(0, 0, entry.canvas.width, entry.canvas.height); }
    if (!blobs) {
      ctx.fillStyle = "#ff8389";
      ctx.font = "12px monospace";
      ctx.fillText("no view", 6, 16);
      continue;
    }
    ctx.lineWidth = 2;
    ctx.font = "bold 10px monospace";
    for (const [blob, uv] of Object.entries(blobs)) {
      if (!uv) continue;
      const [text, colour] = BLOB_STYLE[blob] || [blob, "#ffffff"];
      const x = uv[0] * s, y = uv[1] * s;
      ctx.strokeStyle = colour;
      ctx.beginPath();
      ctx.moveTo(x - 6, y); ctx.lineTo(x + 6, y);
      ctx.moveTo(x, y - 6); ctx.lineTo(x, y + 6);
      ctx.stroke();
      ctx.fillStyle = colour;
      ctx.fillText(text, x + 5, y - 5);
    }
  }
}

async function onThumbnail(buffer) {
  const bytes = new Uint8Array(buffer);
  if (bytes.length < 2) return;
  const n = bytes[0];
  const name = new TextDecoder().decode(bytes.subarray(1, 1 + n));
  try {
    const bitmap = await createImageBitmap(new Blob([bytes.subarray(1 + n)], { type: "image/jpeg" }));
    const sizes = new Map((api.hello?.cameras || []).map((c) => [c.name, c.size]));
    const entry = thumbFor(name, sizes.get(name));
    if (entry.bitmap) entry.bitmap.close();
    entry.bitmap = bitmap;
  } catch (err) {
    console.warn("blobmocap: a thumbnail that is not a JPEG", err);
  }
}

function setThumbnails(on) {
  api.thumbnails = !!on;
  $("thumbs").hidden = !api.thumbnails;
  $("toggle-thumbs").setAttribute("aria-pressed", String(api.thumbnails));
  if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify({ type: "thumbnails", on: api.thumbnails }));
  if (api.thumbnails && api.lastFrame) drawThumbnails(api.lastFrame);
}
$("toggle-thumbs").addEventListener("click", () => setThumbnails(!api.thumbnails));
window.addEventListener("keydown", (e) => { if (e.key === "t" && !e.ctrlKey && !e.metaKey && !e.altKey) setThumbnails(!api.thumbnails); });

// ------------------------------------------------------------------ the WebSocket
let socket = null;
let attempt = 0;
let everConnected = false;

function wsUrl() {
  const url = new URL("ws", location.href);
  url.protocol = location.protocol === "https:" ? "wss:" : "ws:";
  url.search = token ? `?token=${encodeURIComponent(token)}` : "";
  url.hash = "";
  return url.href;
}

function homeView(cameras) {
  // Far enough back to see the cameras too (they stand around the capture volume).
  let reach = 2.5;
  for (const { R, t } of cameras) {
    const c = [0, 1, 2].map((i) => -(R[0][i] * t[0] + R[1][i] * t[1] + R[2][i] * t[2]));
    reach = Math.max(reach, Math.hypot(c[0], c[1]));
  }
  return { target: [0, 0, 0.9], azimuth: -Math.PI / 3, elevation: 0.3, distance: Math.min(30, 1.9 * reach + 0.5) };
}

function onHello(hello) {
  const first = api.hello === null;
  api.hello = hello;
  if (first) {
    Object.assign(ORBIT_HOME, homeView(hello.cameras || []));
    Object.assign(orbit, ORBIT_HOME, { target: [...ORBIT_HOME.target] });
    placeCamera();
  }
  buildFloor(hello.floor_half_size_m || 3);
  buildAvatar(hello);
  buildBall(hello.ball_radius_m || 0.11);
  buildFrusta(hello.cameras || []);
  for (const { canvas } of thumbs.values()) canvas.parentElement.remove();
  thumbs.clear();
  setState("live");
  requestRender();
}

function onFrame(msg) {
  api.frames += 1;
  api.lastFrame = msg;
  rxTimes.push(performance.now());
  pendingFrame = msg;  // latest wins here too: one draw per animation frame
  requestRender();
}

function connect() {
  setState(everConnected ? "reconnecting" : "connecting");
  const ws = new WebSocket(wsUrl());
  ws.binaryType = "arraybuffer";
  socket = ws;
  ws.onopen = () => {
    attempt = 0;
    everConnected = true;
    if (api.thumbnails) ws.send(JSON.stringify({ type: "thumbnails", on: true }));
  };
  ws.onmessage = (event) => {
    if (typeof event.data !== "string") { onThumbnail(event.data); return; }
    let msg;
    try { msg = JSON.parse(event.data); } catch { return; }
    if (msg.type === "hello") onHello(msg);
    else if (msg.type === "frame") onFrame(msg);
  };
  ws.onclose = () => {
    if (socket === ws) socket = null;
    // Back off 0.25 s, 0.5 s, 1 s, 2 s, then every 3 s, with some jitter.
    const delay = Math.min(250 * 2 ** attempt, 3000) * (0.8 + 0.4 * Math.random());
    attempt += 1;
    setState(everConnected ? "reconnecting" : "connecting");
    setTimeout(connect, delay);
  };
}

buildFloor(3);
buildBall(0.11);
placeCamera();
connect();
