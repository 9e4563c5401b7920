"""Stereo calibration from chessboard or ChArUco views: detection, per-camera intrinsics,
stereo extrinsics, rectification and outlier-view rejection. Images in, values out: no I/O.

Board specs (:func:`parse_board`):

- ``9x6``: a chessboard with 9 × 6 *inner* corners; the square size (cm) comes separately;
- ``charuco:COLSxROWS:SQUARE:MARKER[:DICT]``: a ChArUco board of COLS × ROWS *squares*, square
  and marker side in cm, an OpenCV predefined dictionary (default ``DICT_4X4_50``), e.g.
  ``charuco:7x5:3.0:2.2:DICT_5X5_100``. Add ``:legacy`` for boards made before OpenCV 4.6.

The procedure (:func:`calibrate_stereo`):

1. find the board in every image (chessboards: located by the classic detector, measured by
   the sector-based one with its accuracy option, see :func:`detect`); a ChArUco view keeps the
   corners seen in both images of the pair;
2. calibrate each camera alone from every view in which it found the board, dropping views whose
   reprojection RMS is an outlier (one at a time, re-fitting after each);
3. find the pair's (R, T) from the pairs seen by both cameras, the intrinsics held (optionally
   refined jointly), again dropping outlier pairs one at a time;
4. rectify (``R1, R2, P1, P2, Q``, OpenCV's ``stereoRectify`` with ``alpha=0``).

A view is an outlier when its RMS exceeds ``median + max(3·σ, median, 0.1 px)`` (σ from the
median absolute deviation), and at most a quarter of the views are dropped. Every view that
is not used is listed with the reason.

Units: the square size's (cm in EZ3D); without a known square size, lengths are in squares.
Conventions: ``x_r = R x_l + T``; the left camera is camera 1.
"""
from __future__ import annotations

import math
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from ez3d.shared.calibfile import StereoCalibration

DEFAULT_DICT = "DICT_4X4_50"
MIN_VIEWS = 4
MAX_REJECT_FRACTION = 0.25
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
_LM = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-9)


class CalibrationFailed(ValueError):
    """Calibration cannot proceed (no board found, too few views, mismatched inputs)."""


class BoardError(ValueError):
    """A board description that cannot be used."""


# -- the board -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Board:
    """A calibration target.

    ``kind`` ``"chessboard"``: ``cols × rows`` inner corners. ``"charuco"``: ``cols × rows``
    squares (so ``(cols − 1)(rows − 1)`` inner corners), ``marker`` side, ``dictionary`` name.
    ``square`` and ``marker`` in cm (or squares, ``square = 1``).
    """

    kind: str
    cols: int
    rows: int
    square: float
    marker: float = 0.0
    dictionary: str = ""
    legacy: bool = False

    @property
    def inner(self) -> tuple[int, int]:
        """Inner corners per row and per column."""
        return (self.cols, self.rows) if self.kind == "chessboard" else (self.cols - 1, self.rows - 1)

    @property
    def n_corners(self) -> int:
        return self.inner[0] * self.inner[1]

    def object_points(self) -> np.ndarray:
        """``(n_corners, 3) float32``: corner ``i`` at column ``i % nx``, row ``i // nx``, z = 0."""
        nx, ny = self.inner
        grid = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2).astype(np.float32)
        return np.hstack([grid * np.float32(self.square), np.zeros((len(grid), 1), np.float32)])

    def spec(self) -> str:
        if self.kind == "chessboard":
            return f"{self.cols}x{self.rows}"
        s = f"charuco:{self.cols}x{self.rows}:{self.square:g}:{self.marker:g}:{self.dictionary}"
        return s + (":legacy" if self.legacy else "")

    def to_dict(self) -> dict:
        d = {"kind": self.kind, "spec": self.spec(), "inner_corners": list(self.inner), "square": self.square}
        if self.kind == "charuco":
            d.update(marker=self.marker, dictionary=self.dictionary)
        return d

    def charuco(self):
        """The OpenCV ``CharucoBoard`` (ChArUco boards only)."""
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        b = cv2.aruco.CharucoBoard((self.cols, self.rows), float(self.square), float(self.marker), d)
        b.setLegacyPattern(self.legacy)
        return b


def parse_board(spec: str, square: float | None = None) -> Board:
    """A :class:`Board` from ``9x6`` or ``charuco:COLSxROWS:SQUARE:MARKER[:DICT][:legacy]``.

    ``square`` (cm) is needed for chessboards; for ChArUco boards it is optional and, when
    given, must agree with the spec's. Raises :class:`BoardError` with the reason.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise BoardError("board: give e.g. 9x6 or charuco:7x5:3.0:2.2:DICT_4X4_50")
    if square is not None and (not isinstance(square, (int, float)) or not math.isfinite(square) or square <= 0):
        raise BoardError(f"square size must be a positive number of cm, got {square!r}")
    parts = spec.strip().split(":")
    size = re.fullmatch(r"(\d+)[xX×](\d+)", parts[1] if parts[0].lower() == "charuco" and len(parts) > 1 else parts[0])
    if parts[0].lower() != "charuco":
        if len(parts) != 1 or not size:
            raise BoardError(f"board {spec!r}: expected COLSxROWS inner corners (e.g. 9x6) or charuco:...")
        cols, rows = int(size[1]), int(size[2])
        if not (2 <= cols <= 100 and 2 <= rows <= 100) or cols * rows < 6:
            raise BoardError(f"board {spec!r}: {cols}x{rows} inner corners is not a usable chessboard")
        if square is None:
            raise BoardError("a chessboard needs its square size (--square CM)")
        return Board("chessboard", cols, rows, float(square))
    if not size or len(parts) < 4:
        raise BoardError(f"board {spec!r}: expected charuco:COLSxROWS:SQUARE:MARKER[:DICT] (squares, cm)")
    cols, rows = int(size[1]), int(size[2])
    if not (3 <= cols <= 100 and 3 <= rows <= 100):
        raise BoardError(f"board {spec!r}: a ChArUco board needs at least 3x3 squares")
    try:
        sq, mk = float(parts[2]), float(parts[3])
    except ValueError:
        raise BoardError(f"board {spec!r}: SQUARE and MARKER must be numbers (cm)") from None
    if not (math.isfinite(sq) and math.isfinite(mk) and 0 < mk < sq):
        raise BoardError(f"board {spec!r}: need 0 < MARKER < SQUARE")
    if square is not None and abs(square - sq) > 1e-9 * max(1.0, sq):
        raise BoardError(f"--square {square:g} disagrees with the board's square {sq:g}")
    rest = [p for p in parts[4:] if p]
    legacy = any(p.lower() == "legacy" for p in rest)
    names = [p for p in rest if p.lower() != "legacy"]
    if len(names) > 1:
        raise BoardError(f"board {spec!r}: unknown parts {names[1:]}")
    dname = names[0].upper() if names else DEFAULT_DICT
    if not dname.startswith("DICT_"):
        dname = "DICT_" + dname
    if not hasattr(cv2.aruco, dname):
        raise BoardError(f"board {spec!r}: unknown ArUco dictionary {dname}")
    board = Board("charuco", cols, rows, sq, mk, dname, legacy)
    n_markers = (cols * rows) // 2
    dict_size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dname)).bytesList.shape[0]
    if n_markers > dict_size:
        raise BoardError(f"board {spec!r}: {n_markers} markers, but {dname} has only {dict_size}")
    return board


# -- detection -------------------------------------------------------------------------------
@dataclass
class Detection:
    """The board in one image: ``ids`` ``(N,) int32`` corner numbers (see
    :meth:`Board.object_points`), ``corners`` ``(N, 2) float32`` pixels."""

    ids: np.ndarray
    corners: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)


def to_gray(image: np.ndarray) -> np.ndarray:
    """``(H, W)`` uint8 from a grey, RGB or RGBA image."""
    if image.ndim == 2:
        g = image
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        g = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY if image.shape[2] == 3 else cv2.COLOR_RGBA2GRAY)
    else:
        raise ValueError(f"not an image: shape {image.shape}")
    if g.dtype != np.uint8:
        g = cv2.normalize(g, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return g


def detect(board: Board, gray: np.ndarray, thorough: bool = True) -> Detection | None:
    """Find ``board`` in a grey image ``(H, W) uint8``; None when it is not (fully) seen.

    Chessboards must be seen whole; ChArUco boards need at least 6 corners. A chessboard is
    first located by the classic detector on a copy at most 640 px wide (a few ms), then its
    corners are measured by the sector-based detector (its accuracy option) on a crop around it;
    ``thorough`` also runs the sector-based detector on the whole image when the quick look
    finds nothing (it sees boards the classic one misses, at ≈0.5 s per megapixel; live grabbing
    skips it).
    """
    if board.kind == "charuco":
        return _detect_charuco(board, gray)
    pattern = board.inner
    c = _locate(gray, pattern)
    if c is not None:
        fine = _measure_in_crop(gray, pattern, c)
        if fine is None:                       # the sector detector disagrees: classic + sub-pixel
            win = max(3, min(11, int(_min_spacing(c) / 2.5)))
            fine = cv2.cornerSubPix(gray, c.reshape(-1, 1, 2).astype(np.float32), (win, win), (-1, -1),
                                    _SUBPIX).reshape(-1, 2)
        c = fine
    elif thorough:
        ok, sb = cv2.findChessboardCornersSB(gray, pattern, flags=cv2.CALIB_CB_ACCURACY)
        if not ok:
            return None
        c = sb.reshape(-1, 2)
    else:
        return None
    c = c.astype(np.float32)
    return Detection(np.arange(len(c), dtype=np.int32), _canonical_order(c, pattern))


def _locate(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Rough corners ``(N, 2)`` (full-resolution pixels) from the classic detector on a small copy."""
    s = min(1.0, 640.0 / max(gray.shape))
    small = gray if s == 1.0 else cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    ok, c = cv2.findChessboardCorners(small, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                      | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK)
    if not ok:
        return None
    return (c.reshape(-1, 2).astype(np.float64) + 0.5) / s - 0.5


def _measure_in_crop(gray: np.ndarray, pattern: tuple[int, int], rough: np.ndarray) -> np.ndarray | None:
    """The sector-based detector's corners in a crop around ``rough`` corners, or None when it
    does not find the same board there."""
    h, w = gray.shape
    m = 2.0 * _min_spacing(rough) + 8
    x0, y0 = (max(0, int(v - m)) for v in rough.min(axis=0))
    x1, y1 = (int(v + m) for v in rough.max(axis=0))
    x1, y1 = min(w, x1), min(h, y1)
    ok, c = cv2.findChessboardCornersSB(np.ascontiguousarray(gray[y0:y1, x0:x1]), pattern,
                                        flags=cv2.CALIB_CB_ACCURACY)
    if not ok:
        return None
    c = c.reshape(-1, 2).astype(np.float64) + [x0, y0]
    # the same corners, whatever numbering each detector chose
    d = min(np.abs(c - rough).max(), np.abs(c[::-1] - rough).max())
    return c if d < 0.5 * _min_spacing(rough) else None


def detect_all(board: Board, images: Sequence[np.ndarray | Detection | None]) -> list[Detection | None]:
    """:func:`detect` on each image (on all cores: OpenCV releases the GIL); detections and
    None pass through."""
    def one(x):
        return detect(board, to_gray(x)) if isinstance(x, np.ndarray) else x

    if sum(isinstance(x, np.ndarray) for x in images) < 2:
        return [one(x) for x in images]
    with ThreadPoolExecutor(max_workers=max(1, min(8, os.cpu_count() or 1))) as pool:
        return list(pool.map(one, images))


def _min_spacing(c: np.ndarray) -> float:
    return float(np.min(np.linalg.norm(np.diff(c, axis=0), axis=1)))


def _canonical_order(c: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """A chessboard's corners are known up to a half turn; number them so that the first corner
    is the one nearer the image's top-left (so both views of a pair agree)."""
    if c[0, 0] + c[0, 1] > c[-1, 0] + c[-1, 1]:
        return c[::-1].copy()
    return c


def _detect_charuco(board: Board, gray: np.ndarray) -> Detection | None:
    det = cv2.aruco.CharucoDetector(board.charuco())
    corners, ids, _, _ = det.detectBoard(gray)
    if ids is None or len(ids) < 6:
        return None
    # OpenCV's own corner interpolation beats a cornerSubPix pass here (the markers disturb it)
    return Detection(ids.reshape(-1).astype(np.int32), corners.reshape(-1, 2).astype(np.float32))


def _align_pair(a: Detection, b: Detection, board: Board) -> tuple[Detection, Detection] | None:
    """The corners both views saw, in the same order; a chessboard seen in the other view with
    the opposite numbering (its half-turn ambiguity) is renumbered."""
    if board.kind == "chessboard":
        da, db = a.corners[-1] - a.corners[0], b.corners[-1] - b.corners[0]
        if float(da @ db) < 0:
            b = Detection(b.ids, b.corners[::-1].copy())
        return a, b
    common, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    if len(common) < 6:
        return None
    return Detection(common, a.corners[ia]), Detection(common, b.corners[ib])


# -- results ---------------------------------------------------------------------------------
@dataclass
class ViewReport:
    """One image pair: per-camera and stereo RMS (px), whether it was used and why not."""

    name: str
    found: tuple[bool, bool] = (False, False)
    rms_left: float | None = None
    rms_right: float | None = None
    rms_stereo: float | None = None
    used: bool = False
    reason: str = ""

    def to_dict(self) -> dict:
        r = lambda v: None if v is None or not math.isfinite(v) else round(float(v), 4)
        return {"name": self.name, "found": list(self.found), "rms_left": r(self.rms_left),
                "rms_right": r(self.rms_right), "rms": r(self.rms_stereo), "used": self.used,
                "reason": self.reason}


@dataclass
class CameraFit:
    """One camera: ``K`` (3, 3), ``D`` (k,), RMS over its views, per-view RMS, std of
    (fx, fy, cx, cy)."""

    K: np.ndarray
    D: np.ndarray
    rms: float
    per_view: np.ndarray
    std: np.ndarray
    used: list[int] = field(default_factory=list)


@dataclass
class StereoResult:
    calibration: StereoCalibration
    views: list[ViewReport]
    left: CameraFit
    right: CameraFit

    @property
    def rms(self) -> float:
        return self.calibration.rms

    @property
    def rejected(self) -> list[ViewReport]:
        return [v for v in self.views if not v.used]

    def summary_lines(self) -> list[str]:
        """Human-readable report: one line per view, then the totals."""
        c = self.calibration
        unit = c.extra.get("unit", "cm")
        out = [f"{'view':36s} {'left px':>8s} {'right px':>8s} {'stereo px':>9s}  used"]
        f = lambda v: "-" if v is None else f"{v:.3f}"
        for v in self.views:
            out.append(f"{v.name[:36]:36s} {f(v.rms_left):>8s} {f(v.rms_right):>8s} {f(v.rms_stereo):>9s}  "
                       + ("yes" if v.used else f"no: {v.reason}"))
        out.append(f"left camera:  fx {c.K1[0, 0]:.1f} fy {c.K1[1, 1]:.1f} cx {c.K1[0, 2]:.1f} cy {c.K1[1, 2]:.1f}"
                   f" (± {self.left.std[0]:.1f}, {self.left.std[1]:.1f}, {self.left.std[2]:.1f}, {self.left.std[3]:.1f})"
                   f"  RMS {self.left.rms:.3f} px over {len(self.left.used)} views")
        out.append(f"right camera: fx {c.K2[0, 0]:.1f} fy {c.K2[1, 1]:.1f} cx {c.K2[0, 2]:.1f} cy {c.K2[1, 2]:.1f}"
                   f" (± {self.right.std[0]:.1f}, {self.right.std[1]:.1f}, {self.right.std[2]:.1f}, {self.right.std[3]:.1f})"
                   f"  RMS {self.right.rms:.3f} px over {len(self.right.used)} views")
        ang = math.degrees(np.linalg.norm(cv2.Rodrigues(c.R)[0]))
        out.append(f"stereo: baseline {c.baseline_cm:.3f} {unit}, T {np.round(c.T, 3).tolist()}, rotation {ang:.2f}°, "
                   f"epipolar error {c.extra.get('epipolar_px', float('nan')):.3f} px")
        out.append(f"stereo RMS {c.rms:.3f} px over {c.views_used} pairs ({len(self.rejected)} not used)")
        return out


# -- calibration -----------------------------------------------------------------------------
def _outlier(errors: np.ndarray, n_dropped: int, n_total: int) -> int | None:
    """Index of the worst view when it is an outlier and another may still be dropped."""
    if len(errors) <= MIN_VIEWS or n_dropped + 1 > MAX_REJECT_FRACTION * n_total:
        return None
    worst = int(np.argmax(errors))
    if errors[worst] > _threshold(errors):
        return worst
    return None


def _threshold(errors: np.ndarray) -> float:
    """RMS above which a view is an outlier: ``median + max(3σ, median, 0.1 px)``."""
    med = float(np.median(errors))
    sigma = 1.4826 * float(np.median(np.abs(errors - med)))
    return med + max(3 * sigma, med, 0.1)


def _threshold_text(errors: np.ndarray) -> str:
    return f"outlier: above {_threshold(errors):.3f} px (median {float(np.median(errors)):.3f})"


def _dist_flags(model: str) -> tuple[int, int]:
    """(calibration flags, number of coefficients) for a distortion model name."""
    if model == "standard":
        return 0, 5
    if model == "no-k3":
        return cv2.CALIB_FIX_K3, 5
    if model == "rational":
        return cv2.CALIB_RATIONAL_MODEL, 8
    raise ValueError(f"unknown distortion model {model!r} (standard, no-k3, rational)")


DISTORTION_MODELS = ("standard", "no-k3", "rational")


def calibrate_camera(board: Board, views: Sequence[Detection | None], image_size: tuple[int, int],
                     model: str = "standard", names: Sequence[str] | None = None
                     ) -> tuple[CameraFit, dict[int, str]]:
    """Intrinsics and distortion of one camera from its detections (None = not found).

    Returns the fit and ``{view index: reason}`` for the views it dropped as outliers.
    Raises :class:`CalibrationFailed` with fewer than :data:`MIN_VIEWS` views.
    """
    flags, n = _dist_flags(model)
    idx = [i for i, d in enumerate(views) if d is not None]
    if len(idx) < MIN_VIEWS:
        raise CalibrationFailed(f"the board was found in {len(idx)} images of this camera; at least "
                                f"{MIN_VIEWS} are needed")
    obj = board.object_points()
    dropped: dict[int, str] = {}
    n_total = len(idx)
    while True:
        op = [obj[views[i].ids] for i in idx]
        ip = [views[i].corners.reshape(-1, 1, 2) for i in idx]
        K0 = cv2.initCameraMatrix2D(op, ip, image_size, 0)
        rms, K, D, _, _, std, _, per = cv2.calibrateCameraExtended(
            op, ip, image_size, K0, np.zeros(n), flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS, criteria=_LM)
        per = per.ravel()
        worst = _outlier(per, len(dropped), n_total)
        if worst is None:
            return CameraFit(K, D.ravel(), float(rms), per, std.ravel()[:4], list(idx)), dropped
        dropped[idx[worst]] = f"{_threshold_text(per)}: {per[worst]:.3f} px"
        del idx[worst]


def calibrate_stereo(board: Board, left: Sequence[np.ndarray | Detection | None],
                     right: Sequence[np.ndarray | Detection | None], names: Sequence[str] | None = None,
                     image_size: tuple[int, int] | None = None, model: str = "standard",
                     reject_outliers: bool = True, refine_intrinsics: bool = False) -> StereoResult:
    """Calibrate a stereo pair from images (grey or RGB arrays) or detections, paired by index.

    Parameters
    ----------
    board : Board
    left, right : sequences of the same length
        Images ``(H, W[, 3]) uint8`` (all of one size), :class:`Detection` or None.
    names : per-pair names for the report (default ``pair N``).
    image_size : ``(w, h)``; needed when only detections are given.
    model : distortion model, one of :data:`DISTORTION_MODELS`.
    refine_intrinsics : bool
        Re-estimate the intrinsics jointly with (R, T). Off by default: each camera's intrinsics
        come from all its own views, and a joint fit lets small synchronisation errors of the
        pairs leak into them (on the Twente rig it moves a principal point by 100 px).

    Raises
    ------
    CalibrationFailed
        mismatched counts or sizes, or too few views with the board.
    """
    if len(left) != len(right):
        raise CalibrationFailed(f"{len(left)} left images but {len(right)} right images: they are paired in order")
    if len(left) == 0:
        raise CalibrationFailed("no images")
    names = list(names) if names is not None else [f"pair {i + 1}" for i in range(len(left))]
    if len(names) != len(left):
        raise CalibrationFailed("one name per pair is needed")
    sizes = {tuple(int(v) for v in im.shape[:2][::-1]) for im in (*left, *right) if isinstance(im, np.ndarray)}
    if len(sizes) > 1:
        raise CalibrationFailed(f"images of different sizes {sorted(sizes)}: one calibration is for one size")
    if sizes:
        size = sizes.pop()
        if image_size is not None and tuple(image_size) != size:
            raise CalibrationFailed(f"images are {size[0]}x{size[1]}, expected {image_size[0]}x{image_size[1]}")
        image_size = size
    if image_size is None:
        raise CalibrationFailed("image_size is needed when only detections are given")
    image_size = (int(image_size[0]), int(image_size[1]))

    dl, dr = detect_all(board, left), detect_all(board, right)
    reports = [ViewReport(n, (a is not None, b is not None)) for n, a, b in zip(names, dl, dr)]
    for r in reports:
        if not all(r.found):
            r.reason = "board not found in the " + ("left and right images" if not any(r.found)
                                                      else "left image" if not r.found[0] else "right image")

    fl, drop_l = calibrate_camera(board, dl, image_size, model)
    fr, drop_r = calibrate_camera(board, dr, image_size, model)
    for i, e in zip(fl.used, fl.per_view):
        reports[i].rms_left = float(e)
    for i, e in zip(fr.used, fr.per_view):
        reports[i].rms_right = float(e)
    for side, dropped in (("left", drop_l), ("right", drop_r)):
        for i, why in dropped.items():
            reports[i].reason = (reports[i].reason + "; " if reports[i].reason else "") + f"{side} camera {why}"

    pairs = []
    for i, (a, b) in enumerate(zip(dl, dr)):
        if a is None or b is None or i in drop_l or i in drop_r:
            continue
        ab = _align_pair(a, b, board)
        if ab is None:
            reports[i].reason = "fewer than 6 corners seen by both cameras"
            continue
        pairs.append((i, *ab))
    if len(pairs) < MIN_VIEWS:
        raise CalibrationFailed(f"the board was found in both images of {len(pairs)} pairs; at least "
                                f"{MIN_VIEWS} are needed")

    flags, _ = _dist_flags(model)
    obj = board.object_points()
    n_total = len(pairs)
    n_dropped = 0
    K1, D1, K2, D2 = fl.K, fl.D, fr.K, fr.D
    while True:
        op = [obj[a.ids] for _, a, _ in pairs]
        ip1 = [a.corners.reshape(-1, 1, 2) for _, a, _ in pairs]
        ip2 = [b.corners.reshape(-1, 1, 2) for _, _, b in pairs]
        rms, K1s, D1s, K2s, D2s, R, T, E, F, _, _, per = cv2.stereoCalibrateExtended(
            op, ip1, ip2, fl.K.copy(), fl.D.copy(), fr.K.copy(), fr.D.copy(), image_size, None, None,
            flags=flags | (cv2.CALIB_USE_INTRINSIC_GUESS if refine_intrinsics else cv2.CALIB_FIX_INTRINSIC),
            criteria=_LM)
        per_pair = np.sqrt(np.mean(per ** 2, axis=1))
        worst = _outlier(per_pair, n_dropped, n_total) if reject_outliers else None
        if worst is None:
            K1, D1, K2, D2 = K1s, D1s.ravel(), K2s, D2s.ravel()
            break
        i = pairs[worst][0]
        reports[i].rms_stereo = float(per_pair[worst])
        reports[i].reason = f"stereo {_threshold_text(per_pair)}: {per_pair[worst]:.3f} px"
        n_dropped += 1
        del pairs[worst]
    for (i, _, _), e in zip(pairs, per_pair):
        reports[i].rms_stereo, reports[i].used = float(e), True

    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D1, K2, D2, image_size, R, T, alpha=0)
    T = T.ravel()
    epi = _epipolar_rms(K1, D1, K2, D2, R, T, [a.corners for _, a, _ in pairs], [b.corners for _, _, b in pairs])
    extra = {"E": E, "F": F, "R1": R1, "R2": R2, "P1": P1, "P2": P2, "Q": Q,
             "rms_left": round(fl.rms, 4), "rms_right": round(fr.rms, 4),
             "epipolar_px": round(epi, 4), "distortion_model": model,
             "board": board.to_dict(), "per_view_rms": [v.to_dict() for v in reports],
             "views_rejected": [{"name": v.name, "reason": v.reason} for v in reports if not v.used]}
    calib = StereoCalibration(image_size, K1, D1, K2, D2, R, T, rms=float(rms), views_used=len(pairs), extra=extra)
    return StereoResult(calib, reports, fl, fr)


def _epipolar_rms(K1, D1, K2, D2, R, T, c1: list[np.ndarray], c2: list[np.ndarray]) -> float:
    """RMS distance (px, undistorted right image) of right corners from their epipolar lines."""
    if not c1:
        return float("nan")
    a = cv2.undistortPoints(np.vstack(c1).reshape(-1, 1, 2).astype(np.float64), K1, D1).reshape(-1, 2)
    b = cv2.undistortPoints(np.vstack(c2).reshape(-1, 1, 2).astype(np.float64), K2, D2, P=K2).reshape(-1, 2)
    tx = np.array([[0, -T[2], T[1]], [T[2], 0, -T[0]], [-T[1], T[0], 0]])
    F = np.linalg.inv(K2).T @ tx @ R               # x_b^T F [x_a;1] = 0 with a normalised
    la = np.hstack([a, np.ones((len(a), 1))]) @ F.T
    bh = np.hstack([b, np.ones((len(b), 1))])
    d = np.abs(np.sum(la * bh, axis=1)) / np.linalg.norm(la[:, :2], axis=1)
    return float(np.sqrt(np.mean(d ** 2)))


def natural_key(s: str):
    """Sort key that orders ``img2`` before ``img10``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]
