// The audience viewer: full window, read-only, smooth (eases towards the newest weights at the
// display's rate), back to neutral with a discreet notice when the signal is lost.
import * as THREE from "three";
import { loadAvatar, applyWeights, applyHead } from "/static/avatar.js";
import { Stream, wsUrl } from "/static/stream.js";

const renderer = new THREE.WebGLRenderer({ antialias: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
renderer.setSize(window.innerWidth, window.innerHeight);
document.body.prepend(renderer.domElement);

const scene = new THREE.Scene();
scene.background = new THREE.Color(0x16181f);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 1.6));
const key = new THREE.DirectionalLight(0xffffff, 2.0);
key.position.set(0.4, 0.6, 1.0);
scene.add(key);
const camera = new THREE.PerspectiveCamera(30, window.innerWidth / window.innerHeight, 1, 1000);

const state = { target: {}, current: {}, head: null, rest: null, live: false };
window.ez3d = state;                        // for tests and the curious

const avatar = await loadAvatar("/api/avatar.glb");
scene.add(avatar.root);
const r = avatar.size.length() / 2;
camera.position.set(0, 0, r * 3.4);
camera.lookAt(0, 0, 0);
state.avatar = avatar;

const signal = document.getElementById("signal");
new Stream(wsUrl(), {
  onFrame(m) {
    state.target = m.weights;
    if (m.ok) { state.head = m.head; if (!state.rest) state.rest = m.head.t; }
    state.frames = (state.frames || 0) + 1;
  },
  onSignal(live) {
    state.live = live;
    signal.classList.toggle("hidden", live);
    if (!live) { for (const k in state.target) state.target[k] = 0; }
  },
});

let last = performance.now();
function frame(now) {
  const dt = Math.min(0.1, (now - last) / 1000); last = now;
  const k = 1 - Math.exp(-dt / (state.live ? 0.035 : 0.4));   // ease faster live, slowly to neutral
  for (const [n, v] of Object.entries(state.target)) {
    const c = state.current[n] ?? 0;
    state.current[n] = c + (v - c) * k;
  }
  applyWeights(avatar, state.current);
  if (state.head && state.live) applyHead(avatar, state.head, state.rest, 0.5);
  renderer.render(scene, camera);
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);

window.addEventListener("resize", () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
});
