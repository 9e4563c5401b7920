"""The default solver against the calibrated mono peer on a fixed take (issue 13, step 5): fails if
``SolverModes()`` becomes worse than one webcam's own blendshape scores calibrated per performer.

The take is ``ez3d bench expressions``' own (:func:`ez3d.bench.expressions.measure`, nothing
re-implemented): astronaut with the ICT shapes (the truth independent of MediaPipe; shipped, so no
``../shared`` is needed), the bench's webcam effects (``expression_take.EFFECTS``), its frontal
calibration sequence (neutral and the five wizard poses, which calibrate both the performer and
the mono peer), then yaw −30°, 0 and +30° with all five held expressions at the bench's default
timing (776 frames), solved through a user's calibration of the rig (12 rendered chessboard pairs,
``ez3d calibrate``'s fit). Error: mean over the nine scored shapes of each condition's test frames.

Measured on the build machine (Intel Xeon, 2 shared cores, loaded), 2026-12-16, default ÷
calibrated mono peer at yaw −30 / 0 / +30: 0.264 / 0.469 / 0.680 (default 0.040 / 0.025 / 0.058,
mono peer 0.153 / 0.053 / 0.085); a second run 0.264 / 0.466 / 0.673. BENCHMARKS.md's two full
runs moved every default ÷ mono ratio by ≤ 0.024. The bounds (:data:`BOUNDS`) leave 0.12–0.24
above these (≥ 5 × that spread) and catch, re-solving the same tracked take: the solver before
issue 13's steps 4–5 (0.73 / 0.54 / 0.73: fails at −30°), today's rules with the old per-shape
defaults (only the smiles on ratio: 0.41 / 0.52 / 0.95, fails at +30°), every shape ``off``
(0.64 / 1.84 / 1.15). They do not catch a small regression: the blinks on ``ratio`` give
0.29 / 0.48 / 0.66. About 50 s here.
"""
from ez3d.bench import expression_take as X
from tests.conftest import needs_model

# default error ≤ bound × the calibrated mono peer's, per condition (issue 13 asks ≤ 0.8 at a turned head)
BOUNDS = {"yaw-30": 0.5, "yaw+0": 0.7, "yaw+30": 0.8}
CONDITIONS = tuple(BOUNDS)


def measure_take() -> dict:
    """``ez3d bench expressions``' own take and figures, small: astronaut with the ICT shapes, the
    bench's webcam effects and calibration sequence, yaw −30°, 0 and +30°, all five expressions,
    solved through a user's calibration of the rig (12 rendered chessboard pairs)."""
    from ez3d.bench import expressions as E
    conds = [c for c in X.conditions() if c.name in CONDITIONS]
    out = E.measure([("astronaut", "astronaut", True)], ("user",), board_pairs=12, conds=conds,
                    effects=X.EFFECTS, shapes=("ict",))
    return out["results"]["all|user"]["conditions"]


@needs_model
def test_default_beats_the_calibrated_mono_peer_on_a_fixed_take():
    rows = measure_take()
    assert set(rows) == set(CONDITIONS)
    for c in CONDITIONS:
        d, m = rows[c]["default"], rows[c]["mono_calibrated"]
        assert d is not None and m, (c, rows[c])
        assert d <= BOUNDS[c] * m, \
            f"{c}: default {d:.4f} > {BOUNDS[c]} × calibrated mono peer {m:.4f} (ratio {d / m:.3f})"
