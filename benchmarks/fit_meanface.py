"""Fit the "sfm68" mean 3-D face by rigid structure from motion on hand-annotated 2-D landmarks.

Run:  .venv/bin/python benchmarks/fit_meanface.py            (prints the constants of
                                                              gazesel/vision/headpose.py, ~10 s)
      .venv/bin/python benchmarks/fit_meanface.py --report   (also the fit's residuals)

Data (read at run time, never copied): ``../shared/data/3ddfa/test.configs/
AFLW2000-3D-Reannotated.pts68.npy``, 2000 x (2, 68) hand-re-annotated landmarks of AFLW2000-3D
in many poses. Rows 0..63 are the 64 images of the AFLW subset the head-pose benchmark is scored
on (and its held-back half, on which gazesel is evaluated): they are **excluded**, so the model is
independent of every image it is scored on. No pose label is used.

Method (every step a rule, nothing tuned on labelled faces):

1. Each of the 1936 annotations and its left-right mirror image (x -> -x, points renumbered by
   ``MIRROR_68``; a mirrored face is a valid view of the mirrored head, so the mean shape comes
   out symmetric) is a weak-perspective view ``x = s R S + t`` (``R`` 2x3, orthonormal rows) of
   one rigid shape ``S`` of the 51 inner points (17..67: the jaw line 0..16 is a contour that
   slides over the face with yaw, not a fixed point).
2. Initial ``S`` by Tomasi-Kanade factorisation of the centred landmarks (rank 3) with the
   metric upgrade (the rows of every ``s R`` orthogonal and of equal norm).
3. Alternating least squares: each view's pose ``(s, R, t)`` given ``S`` (affine fit projected on
   the nearest scaled rotation), then ``S`` given the poses; iteratively reweighted with Cauchy
   weights at 3x the median residual, so occluded or mis-annotated points count little.
4. The jaw points (0..16) are then triangulated from the fixed poses of the views whose yaw
   leaves them on the silhouette least (|yaw| <= 15 deg by the fitted poses), same weights.
5. Head frame: y (left) = mean direction of the symmetric point pairs, pointing from the
   person's right outer eye corner 36 to the left one 45; x (forward) = the normal of the
   least-squares plane of the inner points 17..67 (the face plane), made orthogonal to y, pointing
   toward the nose tip 30; z = x cross y (up). The depth-reversal ambiguity of weak perspective
   (the shape and its mirror fit the views equally) is resolved by requiring this frame to be
   right-handed with the brows above the mouth. Origin at the sellion 27; exact symmetry by
   averaging with the mirror image; scale 90 mm between the outer eye corners 36 and 45 (adult
   biocular width, the same as the "meanface" model).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / ".." / "shared" / "data"
sys.path.insert(0, str(ROOT))

from gazesel.vision.landmarks import MIRROR_68  # noqa: E402

ANNOTATIONS = Path("3ddfa") / "test.configs" / "AFLW2000-3D-Reannotated.pts68.npy"
EXCLUDED_ROWS = 64
"""Rows 0..63 are the images of ``aflw2000_subset`` (scored, or held back): never fitted."""
INNER = np.arange(17, 68)
JAW = np.arange(0, 17)
EYE_DISTANCE_MM = 90.0


def load_views(data: Path = DATA) -> np.ndarray:
    """``(2 n, 68, 2)``: the annotations of rows 64.. and their mirror images (x -> -x, y down)."""
    arr = np.load(data / ANNOTATIONS).astype(np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (2, 68):
        raise ValueError(f"{ANNOTATIONS}: expected shape (n, 2, 68), got {arr.shape}")
    views = np.transpose(arr[EXCLUDED_ROWS:], (0, 2, 1))
    mirrored = views[:, list(MIRROR_68), :] * np.array([-1.0, 1.0])
    return np.concatenate([views, mirrored])


def tomasi_kanade(x: np.ndarray) -> np.ndarray:
    """Initial rigid shape ``(p, 3)`` from views ``(f, p, 2)`` by rank-3 factorisation + metric upgrade."""
    xc = x - x.mean(axis=1, keepdims=True)
    w = np.concatenate([xc[:, :, 0], xc[:, :, 1]])  # (2f, p)
    u, sig, vt = np.linalg.svd(w, full_matrices=False)
    m = u[:, :3] * np.sqrt(sig[:3])
    s = (vt[:3].T * np.sqrt(sig[:3]))  # (p, 3)
    f = x.shape[0]
    m1, m2 = m[:f], m[f:]

    def row(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # coefficients of a L b^T in the 6 unknowns of L
        return np.stack([a[:, 0] * b[:, 0], a[:, 0] * b[:, 1] + a[:, 1] * b[:, 0], a[:, 0] * b[:, 2] + a[:, 2] * b[:, 0],
                         a[:, 1] * b[:, 1], a[:, 1] * b[:, 2] + a[:, 2] * b[:, 1], a[:, 2] * b[:, 2]], axis=1)

    eqs = np.concatenate([row(m1, m1) - row(m2, m2), row(m1, m2)])
    _, _, vt6 = np.linalg.svd(eqs)
    l6 = vt6[-1]
    big_l = np.array([[l6[0], l6[1], l6[2]], [l6[1], l6[3], l6[4]], [l6[2], l6[4], l6[5]]])
    if np.trace(big_l) < 0:
        big_l = -big_l
    ev, evec = np.linalg.eigh(big_l)
    if np.any(ev <= 0):
        raise RuntimeError(f"metric upgrade failed: the fitted metric is not positive definite ({ev})")
    q = evec * np.sqrt(ev)  # L = Q Q^T
    return s @ np.linalg.inv(q).T


def fit_poses(x: np.ndarray, shape: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted weak-perspective pose of every view: scales ``(f,)``, rotations ``(f, 2, 3)``, shifts ``(f, 2)``."""
    design = np.concatenate([shape, np.ones((shape.shape[0], 1))], axis=1)  # (p, 4)
    ata = np.einsum("fp,pi,pj->fij", w, design, design)
    atb = np.einsum("fp,pi,fpk->fik", w, design, x)
    sol = np.linalg.solve(ata, atb)  # (f, 4, 2)
    u, sig, vt = np.linalg.svd(np.transpose(sol[:, :3, :], (0, 2, 1)), full_matrices=False)
    scales = sig.mean(axis=1)
    rots = u @ vt  # (f, 2, 3)
    proj = np.einsum("fki,pi->fpk", scales[:, None, None] * rots, shape)
    shifts = ((x - proj) * w[..., None]).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-12)[:, None]
    return scales, rots, shifts


def fit_points(x: np.ndarray, scales: np.ndarray, rots: np.ndarray, shifts: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted least-squares 3-D points ``(p, 3)`` given every view's pose."""
    a = scales[:, None, None] * rots  # (f, 2, 3)
    ata = np.einsum("fp,fki,fkj->pij", w, a, a)
    atb = np.einsum("fp,fki,fpk->pi", w, a, x - shifts[:, None, :])
    return np.linalg.solve(ata, atb[..., None])[..., 0]


def residuals(x: np.ndarray, shape: np.ndarray, scales: np.ndarray, rots: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """``(f, p)`` reprojection distances divided by the view's scale (shape units)."""
    proj = np.einsum("fki,pi->fpk", scales[:, None, None] * rots, shape) + shifts[:, None, :]
    return np.linalg.norm(x - proj, axis=-1) / scales[:, None]


def cauchy(r: np.ndarray, c: float) -> np.ndarray:
    return 1.0 / (1.0 + (r / c) ** 2)


def _normalise(shape: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Fix the gauge: centred, unit outer-eye-corner distance (36, 45 given as positions in ``idx``)."""
    s = shape - shape.mean(axis=0)
    i36, i45 = int(np.flatnonzero(idx == 36)[0]), int(np.flatnonzero(idx == 45)[0])
    return s / np.linalg.norm(s[i45] - s[i36])


def rigid_sfm(views: np.ndarray, iterations: int = 30, robust: float = 3.0) -> dict:
    """Robust rigid SfM of the inner points, then the jaw triangulated from near-frontal views."""
    x = views[:, INNER, :]
    shape = _normalise(tomasi_kanade(x), INNER)
    w = np.ones(x.shape[:2])
    for _ in range(iterations):
        scales, rots, shifts = fit_poses(x, shape, w)
        shape = _normalise(fit_points(x, scales, rots, shifts, w), INNER)
        scales, rots, shifts = fit_poses(x, shape, w)
        r = residuals(x, shape, scales, rots, shifts)
        w = cauchy(r, robust * float(np.median(r)))
    full = np.full((68, 3), np.nan)
    full[INNER] = shape
    return {"shape": full, "scales": scales, "rots": rots, "shifts": shifts, "weights": w, "residuals": r}


def head_frame(shape68: np.ndarray, inner: np.ndarray = INNER) -> np.ndarray:
    """Rotation ``(3, 3)`` whose rows are the head axes (x forward, y left, z up) in the shape's frame.

    y: the mean direction of the symmetric pairs (sign: from 36 to 45); x: the normal of the
    least-squares plane of the ``inner`` points, made orthogonal to y, toward the nose tip 30;
    z = x cross y. Whether z then points up is checked by :func:`to_head_frame`.
    """
    s = shape68
    pairs = [(i, j) for i, j in enumerate(MIRROR_68) if i < j and i in inner and j in inner]
    ref = s[45] - s[36]
    d = np.array([s[j] - s[i] for i, j in pairs])
    d *= np.sign(d @ ref)[:, None]
    y = d.sum(axis=0)
    y /= np.linalg.norm(y)
    pts = s[inner] - s[inner].mean(axis=0)
    _, _, vt = np.linalg.svd(pts)  # least-squares plane of the inner points: the face plane
    n = vt[-1]
    n = n - (n @ y) * y
    n /= np.linalg.norm(n)
    eyes = (s[36] + s[45] + s[39] + s[42]) / 4.0
    if n @ (s[30] - eyes) < 0:
        n = -n
    z = np.cross(n, y)
    return np.stack([n, y, z])


def to_head_frame(shape68: np.ndarray, eye_distance_mm: float = EYE_DISTANCE_MM) -> tuple[np.ndarray, bool]:
    """The shape in the head frame, mm, origin at the sellion, exactly symmetric; and whether it was reflected."""
    s = shape68
    rot = head_frame(s)
    brows = s[17:27].mean(axis=0)
    mouth = s[48:68].mean(axis=0)
    reflected = bool(rot[2] @ (brows - mouth) < 0)
    if reflected:  # the depth-reversed (mirror) solution of weak perspective: reflect and redo
        s = s * np.array([1.0, 1.0, -1.0])
        rot = head_frame(s)
        if rot[2] @ (s[17:27].mean(axis=0) - s[48:68].mean(axis=0)) < 0:
            raise RuntimeError("could not make the head frame right-handed with the brows above the mouth")
    h = (s - s[27]) @ rot.T
    mirrored = h[list(MIRROR_68)] * np.array([1.0, -1.0, 1.0])
    h = (h + mirrored) / 2.0
    h = h - h[27]
    h *= eye_distance_mm / np.linalg.norm(h[45] - h[36])
    return h, reflected


def fit(data: Path = DATA, iterations: int = 30, jaw_max_yaw_deg: float = 15.0) -> dict:
    """The whole fit: returns the 68-point model (mm, head frame) and diagnostics."""
    views = load_views(data)
    out = rigid_sfm(views, iterations=iterations)
    inner_head, reflected = to_head_frame(out["shape"])
    # express the view rotations in the head frame to read each view's yaw
    shape = out["shape"].copy()
    if reflected:
        shape = shape * np.array([1.0, 1.0, -1.0])
        out["rots"] = out["rots"] * np.array([1.0, 1.0, -1.0])
    frame = head_frame(shape)
    r_head = out["rots"] @ frame.T  # (f, 2, 3): image axes in head coordinates
    # |yaw| of each view: the image's x axis in head coordinates has forward component sin(yaw)
    yaw = np.degrees(np.arcsin(np.clip(np.abs(r_head[:, 0, 0]), 0.0, 1.0)))
    # jaw: triangulated with the poses fixed, from near-frontal views only, robust weights
    sel = yaw <= jaw_max_yaw_deg
    xj = views[sel][:, JAW, :]
    sc, rt, sh = out["scales"][sel], out["rots"][sel], out["shifts"][sel]
    w = np.ones(xj.shape[:2])
    for _ in range(10):
        pj = fit_points(xj, sc, rt, sh, w)
        r = residuals(xj, pj, sc, rt, sh)
        w = cauchy(r, 3.0 * float(np.median(r)))
    shape[JAW] = pj
    model, reflected2 = to_head_frame(shape)
    if reflected2:
        raise RuntimeError("the jaw flipped the handedness of the fitted shape")
    inner_res = out["residuals"]
    return {"model": model, "reflected": reflected, "views": len(views), "yaw_deg": yaw,
            "jaw_views": int(sel.sum()), "residual_median": float(np.median(inner_res)),
            "point_residual": np.median(inner_res, axis=0), "weights": out["weights"]}


def print_constants(model: np.ndarray) -> None:
    print("_SFM_FACE_68 = np.array([")
    for i, (x, y, z) in enumerate(model):
        print(f"    ({x:.1f}, {y:.1f}, {z:.1f}),  # {i}")
    print("])")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", action="store_true", help="print the fit's residuals and view statistics too")
    args = ap.parse_args(argv)
    if not (DATA / ANNOTATIONS).is_file():
        print(f"fit_meanface: no annotations at {DATA / ANNOTATIONS}", file=sys.stderr)
        return 2
    res = fit(DATA)
    if args.report:
        eye = EYE_DISTANCE_MM
        print(f"views: {res['views']} (rows {EXCLUDED_ROWS}.. and their mirror images); depth-reversed solution "
              f"reflected: {res['reflected']}; jaw from {res['jaw_views']} views with |yaw| <= 15 deg")
        print(f"median inner-point residual: {res['residual_median'] * eye:.2f} mm (at the 90 mm eye scale)")
        print("|yaw| of the views (deg) by percentile 10/50/90:",
              np.round(np.percentile(res["yaw_deg"], [10, 50, 90]), 1).tolist())
        print("median residual by inner point (mm):",
              " ".join(f"{i}:{r * eye:.1f}" for i, r in zip(INNER, res["point_residual"])))
    print_constants(res["model"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
