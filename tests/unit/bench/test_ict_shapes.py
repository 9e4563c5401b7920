"""``ez3d bench ict-shapes``' checks: what a field does to a head, measured the way the docs quote
it (chin drop, lips' parting, a smile's own corner, a blink's closing)."""
import numpy as np
import pytest

from ez3d.bench.ict_shapes import checks
from ez3d.capture.performer import topology as T


def _head():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(T.N_MESH, 3))
    for side in ("left", "right"):                      # an eye 0.8 cm open
        P[list(T.EYES[side]["upper"]), 1] = 0.0
        P[list(T.EYES[side]["lower"]), 1] = 0.8
    return P


def test_checks_measure_what_each_field_does():
    P = _head()
    zero = np.zeros_like(P)
    fields = {k: zero.copy() for k in ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight")}
    fields["jawOpen"][T.CHIN, 1] = 2.5
    fields["jawOpen"][14, 1], fields["jawOpen"][13, 1] = 3.0, 0.2
    fields["mouthSmileLeft"][291] = [0.7, -0.9, 0.3]             # out to the left (+x) and up (−y)
    fields["mouthSmileRight"][61] = [0.7, -0.9, 0.3]             # +x at the right corner is *in*
    fields["eyeBlinkLeft"][list(T.EYES["left"]["upper"]), 1] = 0.8
    fields["eyeBlinkRight"][list(T.EYES["right"]["upper"]), 1] = 0.4
    c = checks(P, fields)
    assert c["jawOpen"] == {"chin_drop_cm": 2.5, "lips_parting_cm": 2.8}
    assert c["mouthSmileLeft"] == {"corner_out_cm": 0.7, "corner_up_cm": 0.9}
    assert c["mouthSmileRight"]["corner_out_cm"] == -0.7
    assert c["eyeBlinkLeft"]["opening_cm"] == pytest.approx(0.8) and c["eyeBlinkLeft"]["closed_fraction"] == 1.0
    assert c["eyeBlinkRight"]["closed_fraction"] == 0.5
