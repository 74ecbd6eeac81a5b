// The operator page: what the paper's VR operator saw (the robot, the cup, the red hand line and the
// blue target-direction line, coloured by the task state), and the operator's hand as protocol-v1
// `target` messages (docs/teleop-protocol.md) sent through the bridge (`rcgrasp operator-web`).
//
// Modes: `immersive-vr` with a controller (Enter VR), desktop (mouse and keyboard), and
// `?synthetic=1`, which drives the target along a scripted path (tests, screenshots);
// `?emulate=quest3` installs the iwer WebXR emulator first, so tests can drive an emulated controller.
// Everything is drawn in the robot base frame (x forward, z up) inside `robotRoot`.
import * as THREE from "three";
import { OBJLoader } from "three/addons/loaders/OBJLoader.js";
import URDFLoader from "urdf-loader";

const params = new URLSearchParams(location.search);
const MODE = params.get("synthetic") === "1" ? "synthetic" : "desktop";
const SEND_HZ = Number(params.get("hz") ?? 20);  // a headset's frame loop is 72-90 Hz; ?hz=90 sends like one
const STEP = { move: 0.004, turn: THREE.MathUtils.degToRad(2.0), grip: 0.05 };
// the hand line red / amber / green by the task state, the grasp direction blue, the target a
// white ghost: no marker reuses a state colour (the old marker's red-green-blue axes did)
const COLOURS = { hand: 0xff3b30, handOnLine: 0x34c759, handFacing: 0xffb000, target: 0x2f7bff, ghost: 0xf2f2f2 };

const $ = (id) => document.getElementById(id);
const ui = (id, text, cls = "") => { const el = $(id); el.textContent = text; el.className = cls; };

// ---------------------------------------------------------------- scene
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setSize(window.innerWidth, window.innerHeight);
renderer.xr.enabled = true;
$("view").appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1d2026);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404040, 2.5));
const camera = new THREE.PerspectiveCamera(50, window.innerWidth / window.innerHeight, 0.01, 20);

// the robot base frame inside three's y-up world: z up -> y up, the robot 0.6 m in front of the user
const robotRoot = new THREE.Group();
robotRoot.rotation.x = -Math.PI / 2;
robotRoot.position.set(0, 0.75, -0.6);
scene.add(robotRoot);
robotRoot.add(new THREE.AxesHelper(0.1));
scene.add(new THREE.DirectionalLight(0xffffff, 1.5).translateY(3).translateZ(1));

// what the operator sees: the robot built from its URDF (urdf-loader; until it loads, or if it
// cannot, the joint origins as a stick figure), the table, the cup from its mesh, the box targets
// are clamped onto, and the paper's two lines as tubes: the hand's over the grasp direction's, so
// that green on the line is the colour that shows exactly when it matters
const line = (colour) => new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: colour }));
const arm = line(0xc8ccd4);
const joints = new THREE.Points(new THREE.BufferGeometry(), new THREE.PointsMaterial({ color: 0xffffff, size: 0.03 }));
const robot = { model: null, error: null };
new URDFLoader().loadAsync("/robot.urdf").then((model) => {
  robot.model = model;
  robotRoot.add(model);
  arm.visible = joints.visible = false;
  ui("robot", "URDF", "good");
  if (state) poseRobot(state);
}).catch((e) => { robot.error = String(e); ui("robot", `stick figure (URDF: ${e})`, "bad"); });

function tube(colour, radius, order) {  // a unit-length cylinder along +z, placed by `placeTube`
  const mesh = new THREE.Mesh(new THREE.CylinderGeometry(radius, radius, 1, 12).rotateX(Math.PI / 2).translate(0, 0, 0.5),
    new THREE.MeshBasicMaterial({ color: colour }));
  mesh.renderOrder = order;
  return mesh;
}
const handLine = tube(COLOURS.hand, 0.006, 2), targetLine = tube(COLOURS.target, 0.0035, 1);
function placeTube(mesh, from, to) {
  const along = to.clone().sub(from);
  mesh.position.copy(from);
  mesh.scale.set(1, 1, Math.max(along.length(), 1e-6));
  mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), along.normalize());
}

const table = new THREE.Mesh(new THREE.BoxGeometry(1.2, 1.4, 0.04).translate(0.45, 0, -0.02),
  new THREE.MeshStandardMaterial({ color: 0x6b5a48, roughness: 0.9 }));
const cupMaterial = new THREE.MeshStandardMaterial({ color: 0xd9d4c7 });
const plainCup = new THREE.Group();  // until the cup's mesh loads, or for a cup the bridge was not given
plainCup.add(new THREE.Mesh(new THREE.CylinderGeometry(0.04, 0.035, 0.1, 24).rotateX(Math.PI / 2).translate(0, 0, 0.05), cupMaterial));
plainCup.add(new THREE.Mesh(new THREE.BoxGeometry(0.012, 0.05, 0.06).translate(0.052, 0, 0.05), cupMaterial));
const cup = new THREE.Group();
cup.add(plainCup);
let cupName = null;
function showCup(name) {
  if (name === cupName) return;
  cupName = name;
  new OBJLoader().loadAsync(`/cup/${encodeURIComponent(name)}/cup_visual.obj`).then((mesh) => {
    if (name !== cupName) return;
    mesh.traverse((o) => { if (o.isMesh) o.material = cupMaterial; });
    cup.clear();
    cup.add(mesh);
  }).catch(() => { if (name === cupName) { cup.clear(); cup.add(plainCup); } });
}
const estimate = new THREE.Mesh(new THREE.CylinderGeometry(0.042, 0.037, 0.1, 16).rotateX(Math.PI / 2).translate(0, 0, 0.05),
  new THREE.MeshBasicMaterial({ color: 0x7ee081, wireframe: true }));
estimate.visible = false;
const cloud = new THREE.Points(new THREE.BufferGeometry(), new THREE.PointsMaterial({ color: 0x66d9ef, size: 0.004 }));
const workspace = new THREE.Box3Helper(new THREE.Box3(), 0x8a8f99);
workspace.visible = false;

// the target marker: a ghost gripper (fingers along its y axis, pointing along z) where the robot
// is sent, i.e. the page's target clamped onto the workspace box as the client clamps it
const ghost = new THREE.MeshBasicMaterial({ color: COLOURS.ghost, transparent: true, opacity: 0.55, depthWrite: false });
const targetMarker = new THREE.Group();
targetMarker.add(new THREE.Mesh(new THREE.BoxGeometry(0.05, 0.12, 0.02).translate(0, 0, -0.07), ghost));
for (const side of [-1, 1]) targetMarker.add(new THREE.Mesh(new THREE.BoxGeometry(0.02, 0.01, 0.05).translate(0, side * 0.045, -0.035), ghost));
for (const o of [arm, joints, cloud]) o.frustumCulled = false;  // their points change every state
robotRoot.add(table, arm, joints, handLine, targetLine, cup, estimate, cloud, workspace, targetMarker);

const hudCanvas = Object.assign(document.createElement("canvas"), { width: 512, height: 192 });
const hudPanel = new THREE.Mesh(new THREE.PlaneGeometry(0.5, 0.1875),
  new THREE.MeshBasicMaterial({ map: new THREE.CanvasTexture(hudCanvas), transparent: true }));
hudPanel.position.set(0, 1.35, -0.9);  // in the headset, the HUD floats above the robot
scene.add(hudPanel);

const setPoints = (object, points) => object.geometry.setFromPoints(points.map((p) => new THREE.Vector3(...p)));
const wxyz = (q) => new THREE.Quaternion(q[1], q[2], q[3], q[0]);
const vec = (p) => new THREE.Vector3(...p);

// ---------------------------------------------------------------- the operator's target
const target = { position: null, quaternion: new THREE.Quaternion(), gripper: 0, command: "none" };
let state = null, seq = 0, socket = null, flashUntil = 0;
const stats = { sent: 0, states: 0, rejected: [] };
window.rcgrasp = { stats, target, mode: MODE, get state() { return state; },
  get presenting() { return renderer.xr.isPresenting; },
  sendRaw: (text) => socket.send(text) };  // tests and debugging: any text, as a hostile page would send it

function grabTcp(s) {  // the target starts where the hand is: nothing jumps when an episode starts
  target.position = vec(s.tcp_position);
  target.quaternion.copy(wxyz(s.tcp_orientation));
  target.gripper = 0;
}

function graspQuaternion(s) {  // TCP z along the grasp direction, y along the fingers' closing axis
  const z = vec(s.grasp_direction).normalize(), y = vec(s.grasp_closing_axis).normalize();
  const x = new THREE.Vector3().crossVectors(y, z).normalize();
  return new THREE.Quaternion().setFromRotationMatrix(new THREE.Matrix4().makeBasis(x, y.crossVectors(z, x), z));
}

function send() {
  if (!socket || socket.readyState !== WebSocket.OPEN || !state || !target.position) return;
  const q = target.quaternion;
  const message = { v: 1, seq: ++seq, stamp: Date.now() / 1000, position: target.position.toArray(),
    orientation: [q.w, q.x, q.y, q.z], gripper: Math.min(1, Math.max(0, target.gripper)),
    command: target.command, ack_step: state.step, operator: `web-${currentMode()}` };
  target.command = "none";
  socket.send(JSON.stringify(message));
  stats.sent += 1;
}

// ---------------------------------------------------------------- synthetic: a scripted path
const synthetic = { episode: -1, wait: 0 };
function syntheticStep(s) {
  if (s.status !== "running") {
    grabTcp(s);
    target.command = "start";
    return;
  }
  if (synthetic.episode !== s.episode) { synthetic.episode = s.episode; synthetic.wait = 10; }
  const point = vec(s.grasp_point), direction = vec(s.grasp_direction).normalize();
  const aim = s.task_index === 0 ? point.clone().addScaledVector(direction, -0.1) : point;
  const delta = aim.clone().sub(target.position);
  target.position.addScaledVector(delta, Math.min(1, STEP.move / Math.max(delta.length(), 1e-9)));
  target.quaternion.rotateTowards(graspQuaternion(s), STEP.turn);
  if (s.task_index === 2 && synthetic.wait-- <= 0) target.gripper = Math.min(1, target.gripper + STEP.grip);
}

// ---------------------------------------------------------------- desktop: keyboard and mouse
const keys = new Set();
addEventListener("keydown", (e) => {
  keys.add(e.code);
  const command = { Enter: "start", Backspace: "discard", Home: "reset" }[e.code];
  if (command) { target.command = command; if (state && command !== "discard") grabTcp(state); }
});
addEventListener("keyup", (e) => keys.delete(e.code));
const KEY_MOVES = { KeyW: [1, 0, 0], KeyS: [-1, 0, 0], KeyA: [0, 1, 0], KeyD: [0, -1, 0], KeyR: [0, 0, 1], KeyF: [0, 0, -1] };
const KEY_TURNS = { KeyQ: [0, 0, 1], KeyE: [0, 0, -1], KeyI: [0, 1, 0], KeyK: [0, -1, 0], KeyJ: [1, 0, 0], KeyL: [-1, 0, 0] };
function desktopStep() {
  if (!target.position) return;
  for (const [code, d] of Object.entries(KEY_MOVES)) if (keys.has(code)) target.position.addScaledVector(vec(d), STEP.move);
  for (const [code, axis] of Object.entries(KEY_TURNS)) {  // about the base frame's axes
    if (keys.has(code)) target.quaternion.premultiply(new THREE.Quaternion().setFromAxisAngle(vec(axis), STEP.turn));
  }
  if (keys.has("KeyZ")) target.gripper = Math.min(1, target.gripper + STEP.grip);
  if (keys.has("KeyX")) target.gripper = Math.max(0, target.gripper - STEP.grip);
}

const orbit = { azimuth: -0.6, elevation: 0.45, distance: 1.5, drag: null };
function placeCamera() {
  const centre = robotRoot.localToWorld(new THREE.Vector3(0.35, 0, 0.15));
  camera.position.set(centre.x + orbit.distance * Math.cos(orbit.elevation) * Math.sin(orbit.azimuth),
    centre.y + orbit.distance * Math.sin(orbit.elevation), centre.z + orbit.distance * Math.cos(orbit.elevation) * Math.cos(orbit.azimuth));
  camera.lookAt(centre);
}
renderer.domElement.addEventListener("contextmenu", (e) => e.preventDefault());
renderer.domElement.addEventListener("pointerdown", (e) => { orbit.drag = { x: e.clientX, y: e.clientY, button: e.button }; });
addEventListener("pointerup", () => { orbit.drag = null; });
addEventListener("pointermove", (e) => {
  if (!orbit.drag) return;
  const dx = e.clientX - orbit.drag.x, dy = e.clientY - orbit.drag.y;
  orbit.drag.x = e.clientX; orbit.drag.y = e.clientY;
  if (orbit.drag.button === 2) {  // right drag: look around
    orbit.azimuth -= dx * 0.005;
    orbit.elevation = THREE.MathUtils.clamp(orbit.elevation + dy * 0.005, -0.2, 1.4);
  } else if (target.position) {  // left drag: move the target in the view plane
    const scale = orbit.distance * 0.0012;
    const right = new THREE.Vector3().setFromMatrixColumn(camera.matrixWorld, 0).multiplyScalar(dx * scale);
    const up = new THREE.Vector3().setFromMatrixColumn(camera.matrixWorld, 1).multiplyScalar(-dy * scale);
    const inverse = robotRoot.quaternion.clone().invert();
    target.position.add(right.add(up).applyQuaternion(inverse));
  }
});
addEventListener("wheel", (e) => { orbit.distance = THREE.MathUtils.clamp(orbit.distance * (1 + e.deltaY * 0.001), 0.4, 4); });

// ---------------------------------------------------------------- VR: a controller's grip pose
// target = base_from_world * world_from_grip * grip_from_tcp; `grip_from_tcp` is set by the
// calibration (thumbstick press: the controller held at the shown TCP), and again when the clutch
// (squeeze) is released, so the operator can re-grip without moving the robot.
const xr = { gripFromTcp: null, clutch: false, previous: [] };
const grips = [0, 1].map((i) => {  // three numbers controllers by connection order; we want the hand in use
  const g = renderer.xr.getControllerGrip(i);
  g.addEventListener("connected", (e) => { g.userData.handedness = e.data.handedness; });
  scene.add(g);
  return g;
});
let grip = grips[0];
function baseFromGrip() {
  return new THREE.Matrix4().copy(robotRoot.matrixWorld).invert().multiply(grip.matrixWorld);
}
function anchor(tcpPosition, tcpQuaternion) {
  const baseFromTcp = new THREE.Matrix4().compose(tcpPosition, tcpQuaternion, new THREE.Vector3(1, 1, 1));
  xr.gripFromTcp = baseFromGrip().invert().multiply(baseFromTcp);
}
function xrStep(session) {
  const source = [...session.inputSources].find((s) => s.gamepad && s.handedness === "right")
    ?? [...session.inputSources].find((s) => s.gamepad);
  if (!source || !state) return;
  grip = grips.find((g) => g.userData.handedness === source.handedness) ?? grips[0];
  const buttons = source.gamepad.buttons, pressed = buttons.map((b) => b.pressed);
  const edge = (i) => pressed[i] && !xr.previous[i];
  if (edge(3)) { grabTcp(state); anchor(target.position, target.quaternion); }    // thumbstick: calibrate
  if (pressed[4] && pressed[5] && (edge(4) || edge(5))) target.command = "reset";  // A + B
  else if (edge(4)) { target.command = "start"; grabTcp(state); if (xr.gripFromTcp) anchor(target.position, target.quaternion); }
  else if (edge(5)) target.command = "discard";
  const clutch = Boolean(pressed[1]);
  if (xr.clutch && !clutch && target.position) anchor(target.position, target.quaternion);
  xr.clutch = clutch;
  xr.previous = pressed;
  target.gripper = buttons[0]?.value ?? 0;
  if (xr.gripFromTcp && !clutch) {
    const pose = baseFromGrip().multiply(xr.gripFromTcp), scale = new THREE.Vector3();
    target.position ??= new THREE.Vector3();
    pose.decompose(target.position, target.quaternion, scale);
  }
}
if (params.get("emulate") === "quest3") {  // tests: Meta's WebXR emulator (iwer) stands in for a headset
  const { XRDevice, metaQuest3 } = await import("/static/vendor/iwer.module.js");
  window.rcgrasp.xrDevice = new XRDevice(metaQuest3);
  window.rcgrasp.xrDevice.installRuntime({ forceInstall: true });  // chromium has a navigator.xr with no device
}
if (navigator.xr && MODE !== "synthetic") {
  navigator.xr.isSessionSupported("immersive-vr").then((ok) => {
    if (!ok) return;
    const button = $("enter-vr");
    button.style.display = "block";
    button.onclick = async () => {
      const session = await navigator.xr.requestSession("immersive-vr", { optionalFeatures: ["local-floor"] });
      renderer.xr.setReferenceSpaceType("local-floor");
      await renderer.xr.setSession(session);
    };
  });
}
const currentMode = () => (renderer.xr.isPresenting ? "xr" : MODE);

// ---------------------------------------------------------------- state -> scene and HUD
const TASKS = ["face the grasp direction", "approach the grasp point", "close the hand"];
function poseRobot(s) {
  setPoints(arm, s.link_points);
  setPoints(joints, s.link_points);
  if (!robot.model) return;
  // the state's joint_positions are in the robot's active-joint order: the arm's six, then the fingers
  const names = ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "left_finger_joint", "right_finger_joint"];
  names.forEach((name, i) => { if (s.joint_positions[i] !== undefined) robot.model.setJointValue(name, s.joint_positions[i]); });
}

function fingerGap() {  // distance of the drawn fingers' origins: the page test reads it against the state
  const links = robot.model?.links;
  if (!links?.left_finger) return null;
  robot.model.updateMatrixWorld(true);
  const a = new THREE.Vector3().setFromMatrixPosition(links.left_finger.matrixWorld);
  return a.distanceTo(new THREE.Vector3().setFromMatrixPosition(links.right_finger.matrixWorld));
}
Object.assign(window.rcgrasp, { fingerGap, robot, three: { renderer, scene, camera } });

function show(s) {
  poseRobot(s);
  const tcp = vec(s.tcp_position), handAxis = new THREE.Vector3(0, 0, 1).applyQuaternion(wxyz(s.tcp_orientation));
  placeTube(handLine, tcp, tcp.clone().addScaledVector(handAxis, 0.3));
  handLine.material.color.setHex(s.facing && s.on_axis ? COLOURS.handOnLine : s.facing ? COLOURS.handFacing : COLOURS.hand);
  const point = vec(s.grasp_point), direction = vec(s.grasp_direction).normalize();
  placeTube(targetLine, point.clone().addScaledVector(direction, -0.35), point.clone().addScaledVector(direction, 0.03));
  showCup(s.cup ?? "default");
  cup.position.copy(vec(s.cup_position));
  cup.quaternion.copy(wxyz(s.cup_orientation));
  if (s.workspace) {
    workspace.box.set(vec(s.workspace.low), vec(s.workspace.high));
    workspace.visible = true;
  }
  showPerception(s.perception);
  if (s.collided_env || s.collided_target) flashUntil = performance.now() + 250;
  const lines = s.facing ? (s.on_axis ? "on the line" : "facing") : "not facing";
  ui("episode", String(s.episode)); ui("step", String(s.step));
  showRecording(s.recording);
  ui("task", `${s.task_index} (${TASKS[s.task_index] ?? "?"})`);
  ui("status", s.status, s.status === "success" ? "good" : ["failed", "timeout"].includes(s.status) ? "bad" : "");
  ui("lines", lines, s.facing ? "good" : "");
  showRefusal(s.refusal);
  drawHud(s, lines);
}

function showRecording(r) {
  // what a recording session needs at a glance: the file being written, how many are saved, the link's delay
  if (!r) return;
  ui("recording", r.file ? `\u25cf ${r.file}` : "between episodes (Start records the next)", r.file ? "bad" : "");
  if (r.file) ui("episode", `${Number(r.file.match(/\d+/)?.[0] ?? NaN)}`);  // the number in the file's name
  ui("elapsed", `${r.elapsed_s.toFixed(1)} s`);
  ui("saved", `${r.successes} successful of ${r.recorded}`, r.recorded && r.successes === r.recorded ? "good" : "");
  if (r.target_stamp !== null) ui("latency", `${Math.max(0, (Date.now() / 1000 - r.target_stamp) * 1000).toFixed(0)} ms`);
}

const arrivals = [];
function showLink(s) {
  // how fresh the robot's state is (its age on the client's clock) and how often it comes
  const now = performance.now();
  arrivals.push(now);
  while (arrivals[0] < now - 2000) arrivals.shift();
  const rate = arrivals.length > 1 ? (arrivals.length - 1) / ((now - arrivals[0]) / 1000) : 0;
  const age = Math.max(0, Date.now() / 1000 - s.stamp) * 1000;
  ui("rate", `${rate.toFixed(0)} Hz, ${age.toFixed(0)} ms old`, rate > 0 && rate < 5 ? "bad" : "");
}

function showRefusal(r) {
  // the client refused a target: the robot holds the previous one, and the operator must know why
  if (!r) return;
  const age = Math.max(0, Date.now() / 1000 - r.stamp);
  const what = r.distance !== null ? `target ${r.distance.toFixed(2)} m from the hand` : r.reason;
  ui("rejected", age < 5 ? `${what}: ${r.advice} (${age.toFixed(1)} s ago)` : `last: ${what} (step ${r.step})`,
     age < 5 ? "bad" : "");
}

function showPerception(p) {
  if (!p) { estimate.visible = false; ui("perception", "-"); return; }
  const position = p.ok ? p.position : p.fit_position, orientation = p.ok ? p.orientation : p.fit_orientation;
  estimate.visible = Boolean(position);
  if (position) { estimate.position.copy(vec(position)); estimate.quaternion.copy(wxyz(orientation)); }
  estimate.material.color.setHex(p.ok ? 0x7ee081 : 0x888888);
  ui("perception", p.ok ? `estimate, confidence ${p.confidence.toFixed(2)}` : `none (${p.reason})`, p.ok ? "good" : "");
  if (p.cloud) {
    const bytes = Uint8Array.from(atob(p.cloud), (c) => c.charCodeAt(0));
    cloud.geometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(bytes.buffer), 3));
  }
}

function drawHud(s, lines) {
  const g = hudCanvas.getContext("2d");
  g.clearRect(0, 0, 512, 192);
  g.fillStyle = "rgba(0,0,0,0.6)"; g.fillRect(0, 0, 512, 192);
  g.fillStyle = "#fff"; g.font = "28px sans-serif";
  g.fillText(`task ${s.task_index}: ${TASKS[s.task_index] ?? "?"}`, 16, 44);
  g.fillText(`${s.status} - ${lines} - gripper ${target.gripper.toFixed(2)}`, 16, 96);
  if (s.recording) {  // the headset sees the recording too: a red dot while a file is being written
    g.fillStyle = s.recording.file ? "#ff6b6b" : "#9aa3b5";
    g.fillText(`${s.recording.file ? "\u25cf REC" : "idle"} ${s.recording.elapsed_s.toFixed(1)} s - saved ${s.recording.successes}/${s.recording.recorded}`, 16, 148);
  }
  hudPanel.material.map.needsUpdate = true;
}

// ---------------------------------------------------------------- the bridge
function connect() {
  const token = params.get("token") ?? "";
  socket = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws?token=${encodeURIComponent(token)}`);
  socket.onopen = () => ui("connection", "connected", "good");
  socket.onclose = (e) => {
    const why = e.code === 4409 ? "another page operates this session" : e.code === 1006 ? "refused or lost (token?)" : `closed (${e.code})`;
    ui("connection", why, "bad");
    if (e.code !== 4409) setTimeout(connect, 2000);
  };
  socket.onmessage = (event) => {
    const message = JSON.parse(event.data);
    if (message.type === "state") {
      const s = message.state;
      if (!target.position || (state && s.episode !== state.episode)) grabTcp(s);
      state = s;
      stats.states += 1;
      showLink(s);
      show(s);
    } else if (message.type === "rejected") {
      stats.rejected.push(message.reason);
      ui("rejected", message.reason, "bad");
    } else if (message.type === "busy") {
      ui("connection", message.reason, "bad");
    }
  };
}

ui("mode", MODE);
$("help").textContent = MODE === "synthetic" ? "synthetic: the target follows a scripted path"
  : "W/S A/D R/F move, Q/E I/K J/L turn, Z/X close/open, Enter start, Backspace discard, Home reset; "
    + "left drag moves the target, right drag looks around, wheel zooms. VR: thumbstick press calibrates "
    + "(controller at the shown hand), trigger grips, squeeze is the clutch, A start, B discard, A+B reset";
connect();
setInterval(() => {
  if (!state) return;
  const session = renderer.xr.getSession();
  if (session) xrStep(session); else if (MODE === "synthetic") syntheticStep(state); else desktopStep();
  ui("gripper", target.gripper.toFixed(2));
  send();
}, 1000 / SEND_HZ);

addEventListener("resize", () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
});
renderer.setAnimationLoop(() => {
  if (!renderer.xr.isPresenting) placeCamera();
  hudPanel.visible = renderer.xr.isPresenting;  // on a screen the HTML HUD says the same
  if (target.position) {  // where the robot is sent: the client clamps the target onto the box
    targetMarker.position.copy(workspace.visible ? target.position.clone().clamp(workspace.box.min, workspace.box.max) : target.position);
    targetMarker.quaternion.copy(target.quaternion);
  }
  scene.background.setHex(performance.now() < flashUntil ? 0x5a1f1f : 0x1d2026);
  renderer.render(scene, camera);
});
