// The avatar in the browser: load the GLB, find its morph targets, apply weights by name
// (never by position), follow the head pose: the solver's camera frame → the avatar's glTF frame
// (flip y and z: q → (x, −y, −z, w)); it turns about a pivot low in the neck, as on the desktop
// (ez3d/renderer/pose.py: PIVOT_HEIGHT, TRANSLATE_SCALE, served in /contract.js).
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { POSE } from "/contract.js";
import { binding } from "/static/names.js";

export const PIVOT_HEIGHT = POSE.pivot_height;
export const TRANSLATE_SCALE = POSE.translate_scale;

// `source`: a URL or the GLB's bytes (an ArrayBuffer)
export async function loadAvatar(source, { cheap = false } = {}) {
  const loader = new GLTFLoader();
  const gltf = typeof source === "string" ? await loader.loadAsync(source) : await loader.parseAsync(source, "");
  const meshes = [];
  const extras = gltf.parser?.json?.asset?.extras?.ez3d || {};
  gltf.scene.traverse((o) => {
    if (!o.isMesh) return;
    const old = o.material;
    const opts = { vertexColors: !!o.geometry.attributes.color, color: old.color || 0xffffff,
                   side: extras.double_sided === false ? THREE.FrontSide : THREE.DoubleSide };
    // on a software rasteriser the cheaper Lambert model; physically based shading otherwise
    o.material = cheap ? new THREE.MeshLambertMaterial(opts)
                       : new THREE.MeshStandardMaterial({ ...opts, roughness: 0.62, metalness: 0.0 });
    old.dispose?.();
    if (o.morphTargetDictionary) meshes.push({ mesh: o, bind: binding(o.morphTargetDictionary) });
  });
  const box = new THREE.Box3().setFromObject(gltf.scene);
  const size = box.getSize(new THREE.Vector3());
  const centre = box.getCenter(new THREE.Vector3());
  const pivot = new THREE.Vector3(centre.x, box.min.y + PIVOT_HEIGHT * size.y, centre.z);
  const root = new THREE.Group();             // at the pivot; the model hangs from it
  root.position.copy(pivot).sub(centre);
  gltf.scene.position.copy(pivot).multiplyScalar(-1);
  root.add(gltf.scene);
  const holder = new THREE.Group();           // centred on the avatar, for the camera
  holder.add(root);
  const names = new Set();
  for (const { bind } of meshes) for (const n of Object.keys(bind)) names.add(n);
  return { root: holder, head: root, rest: root.position.clone(), meshes, size, names: [...names], gltf };
}

// Morphing on the CPU, for software WebGL (SwiftShader, llvmpipe): the shader would run the
// morph loop (every target, every vertex) on the CPU anyway, far slower than adding the few
// active targets' sparse deltas in JavaScript and uploading the result. The geometry loses its
// morph attributes (so the shader does not morph); influences stay on the mesh as before.
export function morphOnCpu(avatar) {
  for (const m of avatar.meshes) {
    const g = m.mesh.geometry, pa = g.morphAttributes.position || [], na = g.morphAttributes.normal || [];
    if (!pa.length) continue;
    const pos = g.attributes.position, nrm = g.attributes.normal;
    const targets = pa.map((t, i) => {
      const d = t.array, dn = na[i]?.array, idx = [];
      for (let v = 0; v < t.count; v++) {
        const k = 3 * v;
        if (d[k] || d[k + 1] || d[k + 2] || (dn && (dn[k] || dn[k + 1] || dn[k + 2]))) idx.push(v);
      }
      const n = idx.length, dp = new Float32Array(3 * n), dq = new Float32Array(3 * n);
      idx.forEach((v, j) => { for (let c = 0; c < 3; c++) { dp[3 * j + c] = d[3 * v + c]; dq[3 * j + c] = dn ? dn[3 * v + c] : 0; } });
      return { idx: Int32Array.from(idx), dp, dq };
    });
    m.cpu = { targets, basePos: pos.array.slice(), baseNrm: nrm ? nrm.array.slice() : null, last: null };
    g.morphAttributes = {};
    m.mesh.frustumCulled = false;
    m.mesh.material.needsUpdate = true;
  }
}

export function cpuBlend(m) {
  const inf = m.mesh.morphTargetInfluences, c = m.cpu;
  if (c.last && c.last.every((v, i) => v === inf[i])) return;       // nothing changed
  c.last = Array.from(inf);
  const g = m.mesh.geometry, P = g.attributes.position.array, N = g.attributes.normal?.array;
  P.set(c.basePos);
  if (N && c.baseNrm) N.set(c.baseNrm);
  for (let t = 0; t < c.targets.length; t++) {
    const w = inf[t];
    if (!w) continue;
    const { idx, dp, dq } = c.targets[t];
    for (let j = 0; j < idx.length; j++) {
      const k = 3 * idx[j], q = 3 * j;
      P[k] += w * dp[q]; P[k + 1] += w * dp[q + 1]; P[k + 2] += w * dp[q + 2];
      if (N) { N[k] += w * dq[q]; N[k + 1] += w * dq[q + 1]; N[k + 2] += w * dq[q + 2]; }
    }
  }
  g.attributes.position.needsUpdate = true;
  if (N) g.attributes.normal.needsUpdate = true;     // the shader normalises
}

export function applyWeights(avatar, weights) {
  for (const { mesh, bind } of avatar.meshes) {
    const inf = mesh.morphTargetInfluences;
    for (const name in weights) {
      const idx = bind[name];
      if (!idx) continue;                        // a shape this rig does not have: skipped
      const v = weights[name];
      for (const i of idx) inf[i] = v;
    }
  }
  for (const m of avatar.meshes) if (m.cpu) cpuBlend(m);
}

const q = new THREE.Quaternion();
export function applyHead(avatar, head, rest, scale = TRANSLATE_SCALE) {
  if (!head) return;
  const [x, y, z, w] = head.q;
  q.set(x, -y, -z, w);
  if (q.lengthSq() < 1e-12) q.set(0, 0, 0, 1);
  avatar.head.quaternion.copy(q.normalize());
  const t = head.t;
  if (rest) {
    avatar.head.position.set(avatar.rest.x + (t[0] - rest[0]) * scale, avatar.rest.y - (t[1] - rest[1]) * scale,
                             avatar.rest.z - (t[2] - rest[2]) * scale);
  }
}

export function disposeAvatar(avatar) {
  avatar.root.traverse((o) => {
    if (o.isMesh) { o.geometry.dispose(); o.material.dispose(); }
  });
}
