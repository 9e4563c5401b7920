// The avatar in the browser: load the GLB, find its morph targets, apply weights by name,
// follow the head pose (solver camera frame → avatar frame: flip y and z).
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { binding } from "/static/names.js";

export async function loadAvatar(url) {
  const gltf = await new GLTFLoader().loadAsync(url);
  const meshes = [];
  gltf.scene.traverse((o) => {
    if (o.isMesh && o.morphTargetDictionary) {
      meshes.push({ mesh: o, bind: binding(o.morphTargetDictionary) });
      o.material.vertexColors = !!o.geometry.attributes.color;
      o.material.side = THREE.DoubleSide;
    }
  });
  const box = new THREE.Box3().setFromObject(gltf.scene);
  const pivot = new THREE.Group();
  const centre = box.getCenter(new THREE.Vector3());
  gltf.scene.position.sub(centre);
  pivot.add(gltf.scene);
  return { root: pivot, meshes, size: box.getSize(new THREE.Vector3()), names: Object.keys(meshes[0]?.bind || {}) };
}

export function applyWeights(avatar, weights) {
  for (const { mesh, bind } of avatar.meshes) {
    const inf = mesh.morphTargetInfluences;
    for (const [name, value] of Object.entries(weights)) {
      const idx = bind[name];
      if (!idx) continue;                        // a shape this rig does not have: skipped
      for (const i of idx) inf[i] = value;
    }
  }
}

const q = new THREE.Quaternion();
export function applyHead(avatar, head, rest, scale = 1.0) {
  if (!head) return;
  const [x, y, z, w] = head.q;
  q.set(x, -y, -z, w).normalize();
  avatar.root.quaternion.copy(q);
  if (rest) {
    avatar.root.position.set((head.t[0] - rest[0]) * scale, -(head.t[1] - rest[1]) * scale, -(head.t[2] - rest[2]) * scale);
  }
}
