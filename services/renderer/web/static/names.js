// ARKit name of a rig's shape name (eyeBlink_L, EyeBlinkLeft, eyeBlinkLeft → eyeBlinkLeft);
// the same rules as ez3d/shared/names.py. Matching is by name, never by position.
export const ARKIT = ["browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
  "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight", "eyeLookDownLeft",
  "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft", "eyeLookOutRight", "eyeLookUpLeft",
  "eyeLookUpRight", "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight", "jawForward", "jawLeft",
  "jawOpen", "jawRight", "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight",
  "mouthFunnel", "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight",
  "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
  "mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight", "mouthUpperUpLeft",
  "mouthUpperUpRight", "noseSneerLeft", "noseSneerRight", "tongueOut"];
const LOWER = new Map(ARKIT.map((n) => [n.toLowerCase(), n]));
const key = (s) => s.replace(/[_\- ]/g, "").toLowerCase();

export function canonical(name) {
  let base = name.split(".").pop().trim().replace(/^(arkit|bs|blendshape)[_\- ]?/i, "");
  const m = base.match(/^(.+?)[_\- ]([LR])$/i);
  if (m) {
    const sided = LOWER.get(key(m[1] + (m[2].toLowerCase() === "l" ? "Left" : "Right")));
    return sided || LOWER.get(key(m[1])) || null;
  }
  return LOWER.get(key(base)) || null;
}

// {ARKit name: [morph indices]} for a three.js morphTargetDictionary
export function binding(dict) {
  const out = {};
  for (const [name, index] of Object.entries(dict)) {
    const c = canonical(name) || name;
    (out[c] ||= []).push(index);
  }
  return out;
}
