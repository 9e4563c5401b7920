// The audience viewer: full window, read-only, smooth (eases towards the newest weights at the
// display's rate), back to neutral with a discreet notice when the signal is lost, a new avatar
// when the operator picks one. A VRM avatar (1.0 or 0.x) goes through three-vrm (vrm.js); any
// other GLB through avatar.js as before.
//
// Light on a machine without a GPU: when WebGL runs on a software rasteriser (SwiftShader,
// llvmpipe), the page draws at most SOFT_FPS frames a second at a reduced resolution with a
// cheaper material and blends the morph targets in JavaScript (avatar.js: morphOnCpu);
// everywhere it draws only when something moved.
import * as THREE from "three";
import { loadAvatar, applyWeights, applyHead, disposeAvatar, morphOnCpu } from "/static/avatar.js";
import { isVrm, loadVrm, applyVrm, disposeVrm, debug } from "/static/vrm.js";
import { TIMING } from "/contract.js";
import { Stream, wsUrl } from "/static/stream.js";

const SOFT_FPS = 20;                 // frames a second drawn on a software rasteriser
const SOFT_SCALE = 0.5;              // ... at this fraction of the window's resolution
const EASE_LIVE_S = TIMING.ease_live_s, EASE_LOST_S = TIMING.ease_lost_s;   // as every renderer (follow.py)
const STILL = 1e-3;                  // weights closer than this to their target count as arrived

function probeRenderer() {
  try {
    const gl = document.createElement("canvas").getContext("webgl2") || document.createElement("canvas").getContext("webgl");
    if (!gl) return { name: "none", software: false };
    const ext = gl.getExtension("WEBGL_debug_renderer_info");
    const name = String(ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER));
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return { name, software: /swiftshader|llvmpipe|softpipe|software|lavapipe/i.test(name) };
  } catch { return { name: "unknown", software: false }; }
}

// ?soft (treat the GPU as software), ?fps=N (cap the draw rate), ?scale=S (resolution factor)
const params = new URLSearchParams(location.search);
const probe = probeRenderer();
const soft = probe.software || params.has("soft");
const scale = Number(params.get("scale")) || (soft ? SOFT_SCALE : 0);
const renderer = new THREE.WebGLRenderer({ antialias: !soft, alpha: false, stencil: false, powerPreference: "high-performance" });
const pixelRatio = () => (scale ? scale : Math.min(window.devicePixelRatio || 1, 2));
renderer.setPixelRatio(pixelRatio());
renderer.setSize(window.innerWidth, window.innerHeight);
document.body.prepend(renderer.domElement);

const scene = new THREE.Scene();
scene.background = new THREE.Color(0x16181f);
scene.add(new THREE.HemisphereLight(0xfff4ea, 0x303040, soft ? 1.1 : 1.4));
const key = new THREE.DirectionalLight(0xffffff, soft ? 1.5 : 2.0);
key.position.set(0.4, 0.6, 1.0);
scene.add(key);
const fill = new THREE.DirectionalLight(0xb8c8ff, 0.6);
fill.position.set(-0.8, 0.1, 0.6);
scene.add(fill);
const camera = new THREE.PerspectiveCamera(30, window.innerWidth / window.innerHeight, 1, 2000);

const state = {
  target: {}, current: {}, presets: {}, currentPresets: {}, head: null, rest: null, live: false, frames: 0, renders: 0, snapshot: false,
  software: soft, renderer: probe.name, avatar: null, avatarVersion: 0,
  maxFps: Number(params.get("fps")) || (soft ? SOFT_FPS : 0),
  influences() {                     // {morph name: influence} of the first morphing mesh, for tests
    const m = state.avatar?.meshes[0]?.mesh;
    if (!m) return {};
    return Object.fromEntries(Object.entries(m.morphTargetDictionary).map(([n, i]) => [n, m.morphTargetInfluences[i]]));
  },
};
window.ez3d = state;                 // for tests and the curious

// window.ez3dAvatar: the avatar's state, read-only (a VRM's expressions, applied values, bones)
function glbDebug(av) {
  return { kind: "glb", names: av.names, influences: () => state.influences(),
           bones: () => ({ head: av.head.quaternion.toArray() }) };
}

function frameCamera(av) {
  const r = av.size.length() / 2;
  const fit = r / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2)) * (camera.aspect >= 1 ? 1 : 1 / camera.aspect);
  camera.near = fit * 0.1; camera.far = fit * 5;
  camera.position.set(0, 0, fit * 0.82);
  camera.lookAt(0, 0, 0);
  camera.updateProjectionMatrix();
}

let dirty = true;
function sameWeights(a, b) {
  for (const k in b) if (a[k] !== b[k]) return false;
  for (const k in a) if (!(k in b)) return false;
  return true;
}
function sameHead(a, b) {
  return !!a && a.q.every((v, i) => v === b.q[i]) && a.t.every((v, i) => v === b.t[i]);
}
async function showAvatar(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  const bytes = await r.arrayBuffer();
  let av;
  if (isVrm(bytes)) {
    av = await loadVrm(bytes, { soft });
  } else {
    av = await loadAvatar(bytes, { cheap: soft });
    if (soft) morphOnCpu(av);
  }
  if (state.avatar) { scene.remove(state.avatar.root); (state.avatar.kind === "vrm" ? disposeVrm : disposeAvatar)(state.avatar); }
  state.avatar = av;
  window.ez3dAvatar = av.kind === "vrm" ? debug(av) : glbDebug(av);
  state.current = {};
  state.currentPresets = {};
  scene.add(av.root);
  frameCamera(av);
  dirty = true;
}
await showAvatar("/api/avatar.glb");

const signal = document.getElementById("signal");
new Stream(wsUrl(), {
  onFrame(m) {
    if (!sameWeights(state.target, m.weights)) dirty = true;
    state.target = m.weights;
    if (m.presets && !sameWeights(state.presets, m.presets)) dirty = true;
    state.presets = m.presets || {};
    if (m.ok) {
      if (!sameHead(state.head, m.head)) dirty = true;
      state.head = m.head;
      if (!state.rest) state.rest = m.head.t;
    }
    state.frames += 1;
    state.snapshot = !!m.snapshot;
    state.seq = m.seq;
  },
  onMessage(m) {
    if (m.type === "avatar" && m.version !== state.avatarVersion) {
      state.avatarVersion = m.version;
      showAvatar(m.url).catch((e) => console.warn("could not load the new avatar", e));
    }
  },
  onSignal(live) {
    state.live = live;
    signal.classList.toggle("hidden", live);
    dirty = true;
  },
});

// eases `current` towards `target` (both {name: value}) by k; true when every value has arrived
function ease(current, target, k) {
  let still = true;
  for (const n of new Set([...Object.keys(current), ...Object.keys(target)])) {
    const c = current[n] ?? 0, v = target[n] ?? 0;
    const next = c + (v - c) * k;
    current[n] = next;
    if (Math.abs(v - next) > STILL) still = false;
  }
  return still;
}

let last = performance.now(), lastDraw = 0, moving = true;
function frame(now) {
  requestAnimationFrame(frame);
  if (state.maxFps && now - lastDraw < 1000 / state.maxFps - 2) return;
  const dt = Math.min(0.1, (now - last) / 1000); last = now;
  if (!dirty && !moving) return;                 // nothing moved: nothing to draw
  dirty = false;
  const k = 1 - Math.exp(-dt / (state.live ? EASE_LIVE_S : EASE_LOST_S));
  let still = ease(state.current, state.live ? state.target : {}, k);
  const av = state.avatar;
  if (av.kind === "vrm") {                        // expressions, gaze and bones: vrm.js
    if (!ease(state.currentPresets, state.live ? state.presets : {}, k)) still = false;
    const head = state.live ? state.head : null;
    if (applyVrm(av, state.current, state.currentPresets, head, state.rest, k, dt) && !head) still = false;
  } else {
    applyWeights(av, state.current);
    if (state.live && state.head) {
      applyHead(av, state.head, state.rest);
    } else {                                      // ease the head back to rest
      av.head.quaternion.slerp(new THREE.Quaternion(), k);
      av.head.position.lerp(av.rest, k);
      if (av.head.quaternion.angleTo(new THREE.Quaternion()) > 1e-3) still = false;
    }
  }
  moving = !still;
  renderer.render(scene, camera);
  state.renders += 1;
  lastDraw = now;
}
requestAnimationFrame(frame);

window.addEventListener("resize", () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  renderer.setPixelRatio(pixelRatio());
  renderer.setSize(window.innerWidth, window.innerHeight);
  if (state.avatar) frameCamera(state.avatar);
  dirty = true;
});
