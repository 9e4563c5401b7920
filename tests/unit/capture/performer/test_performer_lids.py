"""The closed lids' texture: inpainted from the skin around each eye, never from a spectacle
frame or lashes that border it (which would smear down into a dark, open-looking eye)."""
import cv2
import numpy as np

from ez3d.capture.performer import eyes


def _scene(frame: bool):
    """A skin-coloured patch with an eye-shaped hole (the mask) and, when ``frame``, a thick
    dark band resting on the hole's upper edge, as grace_hopper's spectacle frame does."""
    skin = np.array([200, 150, 120], np.uint8)
    img = np.tile(skin, (60, 90, 1))
    rng = np.random.default_rng(3)
    img = np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
    mask = np.zeros((60, 90), np.uint8)
    cv2.ellipse(mask, (45, 32), (22, 8), 0, 0, 360, 255, -1)
    img[mask > 0] = (40, 30, 30)                                  # the open eye (dark)
    if frame:
        img[18:25, 5:85] = (25, 20, 20)                           # the frame's rim, touching the hole
    return img, mask, skin


def _lid(img, mask):
    filled = cv2.inpaint(eyes._skin_source(img, mask, 4), mask, 4, cv2.INPAINT_TELEA)
    return filled[mask > 0].astype(float).mean(axis=0)


def test_a_frame_on_the_lid_fold_does_not_darken_the_closed_lid():
    img, mask, skin = _scene(frame=True)
    lid = _lid(img, mask)
    assert np.abs(lid - skin).max() < 12, lid                     # skin, within the noise and the ring
    # without the skin source, the same inpainting draws the rim down into the lid
    plain = cv2.inpaint(img, mask, 4, cv2.INPAINT_TELEA)[mask > 0].astype(float).mean(axis=0)
    assert (skin - plain).mean() > 20, plain


def test_the_source_leaves_the_photo_and_plain_skin_alone():
    img, mask, skin = _scene(frame=False)
    src = eyes._skin_source(img, mask, 4)
    assert np.array_equal(src[mask > 0], img[mask > 0])           # the hole is inpainted, not edited
    assert np.abs(_lid(img, mask) - skin).max() < 8
    framed, _, _ = _scene(frame=True)
    out = eyes._skin_source(framed, mask, 4)
    assert (framed[18:25, 5:85] == (25, 20, 20)).all()             # the caller's image is not changed
    assert out[20:24, 38:52].mean() > 100                           # the rim next to the hole: skin
    assert (out[18:25, 5:12] == (25, 20, 20)).all()                 # the rim far from it: as it was
