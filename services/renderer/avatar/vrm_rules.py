"""VRM's expression rules: ``isBinary`` and the procedural overrides, as
``../shared/reference/vrm/spec/expressions.md`` (VRMC_vrm 1.0) defines them.

:func:`apply_rules` takes the expressions' raw weights (after the ARKit→preset or perfect-sync
mapping) and each expression's flags, and returns the weights to apply. The rules, with the
spec's sections:

1. *Expression control*: "The VRM implementation should clamp the value if the application
   gives a value outside this range" → every weight is clamped to [0, 1].
2. *expression object*, ``isBinary``: "A value greater than 0.5 is 1.0, otherwise 0.0". (The
   note under *Interaction between override and isBinary* says "greater than or equals 0.5";
   the normative table says greater than, and so does three-vrm: 0.5 itself is 0.)
3. *Procedural override*: an expression whose (binary-rounded) weight is non-zero overrides
   the procedural group of each of its ``override*`` properties:

   ========  ===================  ===========================================
   group     property             targets
   ========  ===================  ===========================================
   mouth     ``overrideMouth``    ``aa``, ``ih``, ``ou``, ``ee``, ``oh``
   blink     ``overrideBlink``    ``blink``, ``blinkLeft``, ``blinkRight``
   lookAt    ``overrideLookAt``   ``lookUp``, ``lookDown``, ``lookLeft``, ``lookRight``
   ========  ===================  ===========================================

   ``none`` does nothing; ``block``: "when happy.weight > 0, the weight of blink, blinkLeft,
   blinkRight is overridden to 0"; ``blend``: the overriders' weights are summed and the
   targets multiplied by ``1 − saturate(sum)`` (the spec's pseudo-code). "Like overrideBlink
   for blink, settings for the same kind are treated as invalid": a target's own override of
   its own group is ignored. Any expression, preset or custom, may override (the spec
   recommends letting custom ones); the targets are the presets above only (the spec leaves
   custom targets to the application: EZ3D's perfect-sync ``eyeBlinkLeft`` ... are not
   overridden).
4. *Interaction between override and isBinary*: an overriding expression with ``isBinary``
   acts with its binary output ("the binary output value MUST be used"); an overridden
   expression with ``isBinary`` "MUST be completely suppressed if the effect received is
   greater than 0.0" (any factor below 1 gives it 0).

MaterialColor and TextureTransform binds follow the same weights. The spec says
``overrideLookAt`` "manipulates the weight of the line of sight": the desktop scales a ``bone``
lookAt's angles by the lookAt group's factor too (three-vrm scales the look expressions only).
"""
from __future__ import annotations

from collections.abc import Mapping

GROUPS: dict[str, tuple[str, ...]] = {
    "overrideMouth": ("aa", "ih", "ou", "ee", "oh"),
    "overrideBlink": ("blink", "blinkLeft", "blinkRight"),
    "overrideLookAt": ("lookUp", "lookDown", "lookLeft", "lookRight"),
}
TARGET_GROUP = {name: prop for prop, names in GROUPS.items() for name in names}
OVERRIDES = ("none", "block", "blend")


def _clamp(v: float) -> float:
    v = float(v)
    return 0.0 if not v > 0.0 else (1.0 if v > 1.0 else v)        # NaN → 0


def binary(v: float) -> float:
    """``isBinary``'s output: 1 above 0.5, else 0."""
    return 1.0 if v > 0.5 else 0.0


def factors(weights: Mapping[str, float], rules: Mapping[str, Mapping]) -> dict[str, float]:
    """``{override property: multiplier}`` for the three groups from the output weights
    (clamped and rounded already) of the overriding expressions."""
    out = {}
    for prop, targets in GROUPS.items():
        blended, blocked = 0.0, False
        for name, r in rules.items():
            mode = r.get(prop, "none")
            if mode == "none" or name in targets:
                continue
            w = weights.get(name, 0.0)
            if w > 0.0:
                if mode == "block":
                    blocked = True
                elif mode == "blend":
                    blended += w
        out[prop] = 0.0 if blocked else 1.0 - min(1.0, blended)
    return out


def apply_rules(weights: Mapping[str, float], rules: Mapping[str, Mapping]) -> dict[str, float]:
    """The weights to apply, by expression name, from the raw ``weights`` and each expression's
    flags ``rules`` (``{name: {"isBinary": bool, "overrideBlink": "none"|"block"|"blend", ...}}``,
    missing keys meaning ``False``/``"none"``); see the module for the spec's rules.

    >>> apply_rules({"happy": 0.6, "blink": 1.0}, {"happy": {"overrideBlink": "block"}})
    {'happy': 0.6, 'blink': 0.0}
    """
    return ruled_with_factors(weights, rules)[0]


def ruled_with_factors(weights: Mapping[str, float], rules: Mapping[str, Mapping]) -> tuple[dict[str, float], dict]:
    """:func:`apply_rules`' weights and the :func:`factors` they were scaled by (the lookAt
    group's factor also scales a ``bone`` lookAt's gaze: :mod:`.vrm_look`)."""
    out = {n: _clamp(v) for n, v in weights.items()}
    for name, r in rules.items():
        if r.get("isBinary") and name in out:
            out[name] = binary(out[name])
    f = factors(out, rules)
    for name, v in out.items():
        prop = TARGET_GROUP.get(name)
        if prop is None or f[prop] >= 1.0:
            continue
        out[name] = 0.0 if (rules.get(name) or {}).get("isBinary") else v * f[prop]
    return out, f


def active(rules: Mapping[str, Mapping]) -> bool:
    """Whether any expression has a rule that changes anything (isBinary or an override)."""
    return any(r.get("isBinary") or any(r.get(p, "none") != "none" for p in GROUPS) for r in rules.values())

