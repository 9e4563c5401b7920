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

**Skinned meshes** (most models made in VRoid Studio) sit at the scene root and follow bones
through joint weights. Their vertices are put in the rest pose by their skin
(:func:`skin_rest`: ``Σ w · world(joint) · inverseBind(joint)``), and each joint's weight goes to
the group of the deepest of the bones above it (:func:`group_weights`: a hair or jaw joint under
the head to the head, the upper chest to the body); the renderer blends the groups' matrices by
those weights (linear blend skinning over the five groups), exact while every other bone stays
at rest, as it does here (no arms, no spring bones). A model where no vertex hangs on the head
or neck turns whole about the pivot, as before.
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


def skin_rest(joints: np.ndarray, weights: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """``(n, 4, 4)``: each vertex's rest-pose matrix, ``Σ_k weights[:, k] · rest[joints[:, k]]``
    (``rest``: per joint ``world · inverseBindMatrix``; weights normalised to sum 1)."""
    w = np.asarray(weights, np.float64)
    total = w.sum(1, keepdims=True)
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), np.eye(w.shape[1])[0])
    return np.einsum("nk,nkij->nij", w, rest[joints])


def group_weights(joints: np.ndarray, weights: np.ndarray, joint_group: np.ndarray) -> np.ndarray:
    """``(n, 5) float32``: each vertex's weight per :data:`GROUPS` (normalised), its joints'
    weights summed by their group (``joint_group``: per joint)."""
    w = np.asarray(weights, np.float64)
    total = w.sum(1, keepdims=True)
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), np.eye(w.shape[1])[0])
    out = np.zeros((len(w), len(GROUPS)))
    g = joint_group[joints]
    for k in range(w.shape[1]):
        np.add.at(out, (np.arange(len(w)), g[:, k]), w[:, k])
    return out.astype(np.float32)


def head_parts(groups: np.ndarray, world: dict, bones: dict[str, int], scale) -> dict | None:
    """The ``meta["vrm"]["head"]`` entry from each vertex's ``(n, 5)`` group weights:
    ``{"weights": (n, 4) float32 (neck, head, leftEye, rightEye; the body has the rest),
    "ranges": [[start, end, group]] (the runs hanging wholly on one bone), "neck": [x, y, z] |
    None, "head": [x, y, z], "leftEye": ..., "rightEye": ...}`` (cm, avatar axes; ``scale``
    turns metres into them; an eye only where a vertex hangs on it), or ``None`` when no vertex
    hangs on the head or neck (the whole model turns)."""
    G = np.asarray(groups, np.float32)
    if not len(G) or not G[:, 1:].any() or "head" not in bones or bones["head"] not in world:
        return None

    def at(b):
        return [float(v) for v in world[bones[b]][:3, 3] * scale] if b in bones and bones[b] in world else None
    whole = np.where(G.max(1) > 0.999, G.argmax(1), -1)
    cut = np.flatnonzero(np.diff(whole)) + 1
    ranges = [[int(a), int(b), int(whole[a])] for a, b in zip(np.r_[0, cut], np.r_[cut, len(G)]) if whole[a] > 0]
    out = {"weights": np.ascontiguousarray(G[:, 1:]), "ranges": ranges, "neck": at("neck"), "head": at("head")}
    for g, eye in ((3, "leftEye"), (4, "rightEye")):
        if G[:, g].any():
            out[eye] = at(eye)
    return out


def vertex_groups(parts: dict, n: int) -> np.ndarray:
    """``(n,) float32``: each vertex's strongest group (:data:`GROUPS`)."""
    W = vertex_weights(parts, n)
    G = np.c_[1.0 - W.sum(1), W]
    return G.argmax(1).astype(np.float32)


def vertex_weights(parts: dict, n: int) -> np.ndarray:
    """``(n, 4) float32``: each vertex's weights on the neck, head and eye groups."""
    if "weights" in parts:
        return np.asarray(parts["weights"], np.float32)
    W = np.zeros((n, 4), np.float32)
    for s, e, k in parts["ranges"]:
        W[s:e, k - 1] = 1.0
    return W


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
