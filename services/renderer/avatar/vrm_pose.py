"""The head pose on a VRM avatar's head and neck bones (desktop renderer).

A VRM model's meshes hang on its node tree; those placed under the humanoid ``head`` bone (the
default character EZ3D exports: its face is a child of the head bone, its bust, the neck,
shoulders and jumper, a child of the chest, so it stays) or ``neck`` bone turn with those bones
instead of the whole model turning about :func:`~ez3d.renderer.pose.pivot`:

- vertices under the neck turn about the neck bone by :data:`NECK_SHARE` of the head's
  rotation (the same axis, that fraction of the angle);
- vertices under the head turn about the neck that way, then about the (turned) head bone by
  the rest, so that they turn by exactly the head pose's rotation;
- vertices under the ``leftEye`` / ``rightEye`` bones turn with the head, then about their
  eye bone by the eye's lookAt rotation (:mod:`.vrm_look`, ``type: bone``);
- every other vertex (a body) stays, and the head translation moves everything.

VRM's rest pose has no bone rotation (1.0 requires it; the 0.x files EZ3D writes and reads the
same), so a bone's turn in the avatar's axes is its local one.

**Skinned meshes** (most models made in VRoid Studio, the shared samples) sit at the scene root
and follow bones through joint weights; the desktop draws them in their bind pose without
skinning, so for them (:func:`head_parts` finds no vertex under the bones) the whole model turns
as before.
"""
from __future__ import annotations

import numpy as np

NECK_SHARE = 0.4            # the neck's share of the head's turn; the head bone takes the rest


def human_bones(ext: dict, version: int) -> dict[str, int]:
    """``{bone name: node}`` of a VRM 1.0 or 0.x ``humanoid``."""
    hb = (ext.get("humanoid") or {}).get("humanBones") or {}
    if version == 1:
        return {k: int(v["node"]) for k, v in hb.items() if isinstance(v, dict) and "node" in v}
    return {str(b["bone"]): int(b["node"]) for b in hb if isinstance(b, dict) and "bone" in b and "node" in b}


def subtree(doc: dict, root: int) -> set[int]:
    """``root`` and every node below it."""
    nodes, out, stack = doc.get("nodes") or [], set(), [root]
    while stack:
        i = stack.pop()
        if i in out or not 0 <= i < len(nodes):
            continue
        out.add(i)
        stack.extend(int(c) for c in nodes[i].get("children", []))
    return out


GROUPS = ("body", "neck", "head", "leftEye", "rightEye")      # a vertex's group: its index here


def bone_group(doc: dict, bones: dict[str, int]):
    """A function ``node -> group``: the index in :data:`GROUPS` of the deepest of those bones
    the node hangs under (0: none)."""
    trees = [(g, subtree(doc, bones[b])) for g, b in reversed(list(enumerate(GROUPS))) if g and b in bones]

    def group(node: int) -> int:
        return next((g for g, tree in trees if node in tree), 0)
    return group


def head_parts(ranges: list[tuple[int, int, int]], world: dict, bones: dict[str, int], scale) -> dict | None:
    """The ``meta["vrm"]["head"]`` entry: ``{"ranges": [[start, end, group]], "neck": [x, y, z]
    | None, "head": [x, y, z], "leftEye": ..., "rightEye": ...}`` (cm, avatar axes; ``scale``
    turns metres into them; an eye only where a vertex hangs on it), or
    ``None`` when no vertex hangs on the head or neck bone (the whole model turns)."""
    ranges = [[int(s), int(e), int(g)] for s, e, g in ranges if g and e > s]
    if not ranges or "head" not in bones or bones["head"] not in world:
        return None

    def at(b):
        return [float(v) for v in world[bones[b]][:3, 3] * scale] if b in bones and bones[b] in world else None
    out = {"ranges": ranges, "neck": at("neck"), "head": at("head")}
    for g, eye in ((3, "leftEye"), (4, "rightEye")):
        if any(k == g for _, _, k in ranges):
            out[eye] = at(eye)
    return out


def vertex_groups(parts: dict, n: int) -> np.ndarray:
    """``(n,) float32``: each vertex's group (:data:`GROUPS`) from ``parts["ranges"]``."""
    g = np.zeros(n, np.float32)
    for s, e, k in parts["ranges"]:
        g[s:e] = k
    return g


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def fraction(R: np.ndarray, share: float) -> np.ndarray:
    """The rotation about ``R``'s axis by ``share`` of its angle (0..180°)."""
    R = np.asarray(R, float)
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])      # sin θ · axis
    s = float(np.linalg.norm(v))
    theta = float(np.arctan2(s, (np.trace(R) - 1.0) / 2))
    if theta < 1e-9:
        return np.eye(3)
    if s < 1e-9:                                       # a half turn: the axis from R + I
        M = R + np.eye(3)
        a = M[:, int(np.argmax(np.linalg.norm(M, axis=0)))]
    else:
        a = v
    return _rotation(a / np.linalg.norm(a), theta * share)


def _about(R: np.ndarray, p) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = R
    m[:3, 3] = np.asarray(p, float) - R @ np.asarray(p, float)
    return m


def bone_matrices(R: np.ndarray, t: np.ndarray, parts: dict, share: float = NECK_SHARE,
                  eyes: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """``(5, 4, 4)`` model matrices for the :data:`GROUPS` (see the module); ``eyes``: the
    left and right eye bones' rotations (none: they turn with the head)."""
    T = np.eye(4)
    T[:3, 3] = t
    head = parts["head"]
    neck = parts.get("neck")
    if neck is None:
        Rn, neck = np.eye(3), head
    else:
        Rn = fraction(R, share)
    N = T @ _about(Rn, neck)
    H = N @ _about(Rn.T @ R, head)
    out = [T, N, H, H, H]
    for k, eye in ((3, "leftEye"), (4, "rightEye")):
        if eyes is not None and parts.get(eye) is not None:
            out[k] = H @ _about(eyes[k - 3], parts[eye])
    return np.stack(out)
