"""The 478 → 68 table in force draws each lid, lip and brow point from its own structure only,
so it moves with that structure (``ez3d bench fit68 --teacher dlib`` fits it that way)."""
import numpy as np

from ez3d.bench.fit68 import candidates
from ez3d.capture.performer import topology as T
from ez3d.solver.core.landmarks68 import MAPPING


def test_every_point_of_the_table_lies_in_its_own_structure():
    for i in range(68):
        used = set(np.flatnonzero(MAPPING[i] > 0).tolist())
        assert used and used <= set(candidates(i).tolist()), (i, sorted(used - set(candidates(i).tolist())))


def test_the_structures_keep_lids_lips_and_brows_apart():
    right, left = T.EYES["right"], T.EYES["left"]
    assert set(candidates(37)) == set(right["upper"]) and set(candidates(41)) == set(right["lower"])
    assert set(candidates(44)) == set(left["upper"]) and not set(candidates(44)) & set(T.BROWS["left"]["lower"])
    assert set(candidates(51)) == set(T.UPPER_OUTER_LIP) and set(candidates(66)) == set(T.LOWER_INNER_LIP)
    skin = set(candidates(30))                                  # the nose: the skin that is none of them
    for part in (right["upper"], right["lower"], T.UPPER_OUTER_LIP, T.LOWER_INNER_LIP, T.BROWS["right"]["upper"]):
        assert not skin & set(part)
    assert T.NOSE_TIP in skin and T.CHIN in set(candidates(8))
