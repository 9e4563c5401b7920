// VRM avatars (1.0 and 0.x) in the browser, through @pixiv/three-vrm (served from npm at
// /vendor/three-vrm). What drives them, in this order every frame (applyVrm):
//
// - perfect sync: when the model has custom expressions with ARKit names (or, without those,
//   ARKit-named morph targets), the 52 weights drive them one to one, by name;
// - otherwise the expression presets (happy, aa, blink, ...), whose weights the server computes
//   from the 52 by the one ARKit→VRM mapping (ez3d/renderer/avatar/vrm_presets.py) and sends
//   beside them ("presets" on /ws);
// - every value goes through vrm.expressionManager.setValue and vrm.update(dt), so three-vrm
//   applies isBinary and the overrideBlink/LookAt/Mouth rules as the VRM spec defines them;
// - the gaze: vrm.lookAt's yaw and pitch follow the look* weights (VRM.look degrees at full
//   weight), unless perfect-sync eyeLook* shapes move the eyes already;
// - the head pose turns the humanoid neck and head bones (VRM.neck_share and VRM.head_share of
//   the turn, served in /contract.js from the desktop's vrm_pose.NECK_SHARE), not the whole model; the model moves with the head's
//   translation as a GLB avatar does.
//
// - on a software rasteriser (audience.js: soft) the morph targets are blended in JavaScript
//   (avatar.js: morphOnCpu, the few active targets instead of the shader's loop over all of
//   them at every vertex), only when an influence changed, and a model without material binds
//   trades its physically based materials for Lambert ones, as GLB avatars do there.
//
// window.ez3dAvatar (audience.js) reads the state back: debug(av).
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { VRMLoaderPlugin, VRMUtils } from "@pixiv/three-vrm";
import { POSE, VRM } from "/contract.js";
import { binding, canonical } from "/static/names.js";
import { cpuBlend, morphOnCpu } from "/static/avatar.js";

const CM = 0.01;                       // the solver's t is in cm, a VRM in metres
const BODY_M = 0.8;                    // a model taller than this is a body: frame its head
const HEAD_BOX_M = 0.45;               // ... in a box this big around the head bone
const LOOKS = ["lookUp", "lookDown", "lookLeft", "lookRight"];

// Whether a GLB's JSON chunk declares a VRM extension (VRMC_vrm: 1.0, VRM: 0.x).
export function isVrm(buffer) {
  if (buffer.byteLength < 20) return false;
  const v = new DataView(buffer);
  if (v.getUint32(0, true) !== 0x46546c67 || v.getUint32(16, true) !== 0x4e4f534a) return false;  // "glTF", "JSON"
  const len = v.getUint32(12, true);
  if (20 + len > buffer.byteLength) return false;
  try {
    const ext = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 20, len))).extensions || {};
    return "VRMC_vrm" in ext || "VRM" in ext;
  } catch { return false; }
}

// the cheaper Lambert model for a physically based material (on a software rasteriser)
function lambert(old) {
  const m = new THREE.MeshLambertMaterial({
    color: old.color, map: old.map, vertexColors: old.vertexColors, side: old.side, transparent: old.transparent,
    opacity: old.opacity, alphaTest: old.alphaTest, emissive: old.emissive, emissiveMap: old.emissiveMap,
  });
  m.name = old.name;
  return m;
}

function materialBound(em) {
  return (em?.expressions || []).some((e) => e.binds.some((b) => !b.primitives && b.material));
}

export async function loadVrm(buffer, { soft = false } = {}) {
  const loader = new GLTFLoader();
  loader.register((parser) => new VRMLoaderPlugin(parser));
  const gltf = await loader.parseAsync(buffer, "");
  const vrm = gltf.userData.vrm;
  if (!vrm) throw new Error("a file with a VRM extension that three-vrm cannot read (no meta or humanoid?)");
  VRMUtils.rotateVRM0(vrm);                      // 0.x faces −z: turn it to face +z as 1.0 does
  const em = vrm.expressionManager;
  const applied = {};                            // what three-vrm applied last update (isBinary, overrides)
  const expressions = {};                        // ARKit name → custom expression name
  for (const e of em?.expressions || []) {
    const n = e.expressionName;
    applied[n] = 0;
    e.addBind({ applyWeight: (w) => { applied[n] = w; }, clearAppliedWeight: () => { applied[n] = 0; } });
    const c = canonical(n);
    if (c && !(n in em.presetExpressionMap)) expressions[c] = n;
  }
  const morphs = [];                             // ARKit-named morphs no expression covers
  vrm.scene.traverse((o) => {
    if (!o.isMesh || !o.morphTargetDictionary) return;
    o.frustumCulled = false;                     // skinned: its box is the bind pose's
    const bind = {};
    for (const [n, idx] of Object.entries(binding(o.morphTargetDictionary))) {
      if (canonical(n) && !(n in expressions)) bind[n] = idx;
    }
    if (Object.keys(bind).length) morphs.push({ mesh: o, bind });
  });
  const cpu = [];                                // software rasteriser: morphs blended here
  if (soft) {
    const cheap = !materialBound(em);
    vrm.scene.traverse((o) => {
      if (!o.isMesh) return;
      if (cheap && o.material?.isMeshStandardMaterial) { const old = o.material; o.material = lambert(old); old.dispose(); }
      if (o.geometry.morphAttributes.position?.length) cpu.push({ mesh: o });
    });
    morphOnCpu({ meshes: cpu });
  }
  const arkit = new Set([...Object.keys(expressions), ...morphs.flatMap((m) => Object.keys(m.bind))]);
  const perfectSync = arkit.size > 0;
  const presets = Object.keys(VRM.presets).filter((n) => n !== "neutral" && em?.getExpression(n));
  const eyesBySync = [...arkit].some((n) => n.startsWith("eyeLook"));
  const lookAt = vrm.lookAt && !eyesBySync ? vrm.lookAt : null;
  if (lookAt) lookAt.autoUpdate = false;         // no target: yaw and pitch are ours
  const h = vrm.humanoid;
  const head = h?.getNormalizedBoneNode("head"), neck = h?.getNormalizedBoneNode("neck");
  const rawHead = h?.getRawBoneNode("head");

  vrm.scene.updateMatrixWorld(true);
  const box = new THREE.Box3().setFromObject(vrm.scene);
  const size = box.getSize(new THREE.Vector3());
  let centre = box.getCenter(new THREE.Vector3());
  if (size.y > BODY_M && rawHead) {              // a body: frame the head, not the feet
    centre = rawHead.getWorldPosition(new THREE.Vector3()).add(new THREE.Vector3(0, 0.05, 0));
    size.set(HEAD_BOX_M, HEAD_BOX_M, HEAD_BOX_M);
  }
  const model = new THREE.Group();               // moves with the head's translation
  model.position.copy(centre).multiplyScalar(-1);
  model.add(vrm.scene);
  const holder = new THREE.Group();              // centred on what the camera frames
  holder.add(model);
  holder.updateMatrixWorld(true);
  const restHead = rawHead ? rawHead.getWorldQuaternion(new THREE.Quaternion()) : null;
  return {
    kind: "vrm", vrm, gltf, root: holder, model, rest: model.position.clone(), size,
    version: vrm.meta?.metaVersion === "0" ? "0" : "1", flip: vrm.meta?.metaVersion === "0",
    perfectSync, expressions, morphs, presets, lookAt, head, neck, rawHead, restHead, applied, cpu,
    pose: new THREE.Quaternion(), meshes: [],
    names: perfectSync ? [...arkit] : presets,
  };
}

const qa = new THREE.Quaternion(), id = new THREE.Quaternion();

// One frame: `weights` ARKit {name: value}, `presets` {preset: value} (both eased by the page),
// `head` the solver's pose or null (eases to rest by k), `rest` the head's rest t, dt seconds.
export function applyVrm(av, weights, presets, head, rest, k, dt) {
  const em = av.vrm.expressionManager;
  if (em) {
    if (av.perfectSync) {
      for (const [a, n] of Object.entries(av.expressions)) em.setValue(n, weights[a] ?? 0);
    } else {
      for (const n of av.presets) if (!(av.lookAt && LOOKS.includes(n))) em.setValue(n, presets[n] ?? 0);
    }
  }
  if (av.lookAt) {                               // pitch > 0 looks down, yaw > 0 to the model's left
    const p = (n) => presets[n] ?? 0;
    av.lookAt.yaw = VRM.look.yaw * (p("lookLeft") - p("lookRight"));
    av.lookAt.pitch = VRM.look.pitch * (p("lookDown") - p("lookUp"));
  }
  if (head) {                                    // the solver's camera frame → the avatar's (as avatar.js)
    const [x, y, z, w] = head.q;
    av.pose.set(x, -y, -z, w);
    if (av.pose.lengthSq() < 1e-12) av.pose.identity();
    av.pose.normalize();
    if (rest) {
      const s = POSE.translate_scale * CM, t = head.t;
      av.model.position.set(av.rest.x + (t[0] - rest[0]) * s, av.rest.y - (t[1] - rest[1]) * s,
                            av.rest.z - (t[2] - rest[2]) * s);
    }
  } else {
    av.pose.slerp(id, k);
    av.model.position.lerp(av.rest, k);
  }
  // a 0.x model's normalised bones face −z (it is turned 180° about y): the turn, seen from there
  qa.copy(av.pose);
  if (av.flip) qa.set(-qa.x, qa.y, -qa.z, qa.w);
  if (av.neck && av.head) {
    av.neck.quaternion.copy(id).slerp(qa, VRM.neck_share);
    av.head.quaternion.copy(id).slerp(qa, VRM.head_share);
  } else if (av.head) {
    av.head.quaternion.copy(qa);
  }
  av.vrm.update(dt);                             // humanoid → raw bones, lookAt, expressions (rules)
  for (const { mesh, bind } of av.morphs) {      // after the update: it resets the bound morphs
    for (const n in bind) for (const i of bind[n]) mesh.morphTargetInfluences[i] = weights[n] ?? 0;
  }
  for (const m of av.cpu) cpuBlend(m);
  return av.pose.angleTo(id) > 1e-3;             // still turning back
}

export function disposeVrm(av) {
  VRMUtils.deepDispose(av.vrm.scene);
}

// The read-only state tests and the curious read (window.ez3dAvatar).
export function debug(av) {
  const em = av.vrm.expressionManager;
  const quat = (o) => (o ? o.quaternion.toArray() : null);
  return {
    kind: "vrm", version: av.version, mode: av.perfectSync ? "perfect-sync" : "presets", names: av.names,
    cpuMorphs: av.cpu.length,                    // meshes whose morphs are blended here (software WebGL)
    materials: () => { const m = new Set(); av.vrm.scene.traverse((o) => { if (o.isMesh) m.add(o.material.type); }); return [...m]; },
    expressions: () => Object.fromEntries((em?.expressions || []).map((e) => [e.expressionName, e.weight])),
    applied: () => ({ ...av.applied }),
    influences: () => {
      const out = {};
      av.vrm.scene.traverse((o) => {
        if (!o.morphTargetDictionary) return;
        for (const [n, i] of Object.entries(o.morphTargetDictionary)) out[n] = Math.max(out[n] ?? 0, o.morphTargetInfluences[i]);
      });
      return out;
    },
    lookAt: () => (av.lookAt ? { yaw: av.lookAt.yaw, pitch: av.lookAt.pitch } : null),
    bones: () => {
      const now = av.rawHead?.getWorldQuaternion(new THREE.Quaternion());
      return { head: quat(av.head), neck: quat(av.neck),
               headTurn: now && av.restHead ? now.multiply(av.restHead.clone().invert()).toArray() : null };
    },
    meta: av.vrm.meta ? { name: av.vrm.meta.name ?? av.vrm.meta.title, version: av.version } : null,
  };
}
