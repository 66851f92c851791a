"""Boxes and the paper's search area: which detection continues which track (III-A).

A box is ``(x0, y0, x1, y1)`` in pixels (``xyxy``, x to the right, y down, the image
convention of OpenCV and dlib), with ``x1 > x0`` and ``y1 > y0``.

**Search area.** The paper: "the face tracker is a rectangular bounding box which searches
the area of twice the face size in the previous frame". Here that is: a detection *may*
continue a track when the detection's centre lies in the track's last box scaled by
``search_scale`` (2 by default, i.e. twice the face's width and twice its height) about
that box's centre, boundary included. For a last box of width ``w`` and height ``h``
centred at ``(cx, cy)`` the area is ``|x - cx| <= search_scale * w / 2`` and
``|y - cy| <= search_scale * h / 2``.

**Competition.** When several detections lie in a track's area, or a detection lies in
several tracks' areas, the association is solved optimally with the Hungarian algorithm
(:func:`gazesel.assign.linear_sum_assignment`) rather than greedily: it continues the
*largest number* of tracks, and among those associations the one with the smallest total
normalised squared centre distance
``((x - cx) / (search_scale * w / 2))**2 + ((y - cy) / (search_scale * h / 2))**2``
(each term lies in ``[0, 1]`` inside the area). A greedy nearest-first matcher can leave a
track unmatched that an optimal matching continues; the tests show such a case.

**Size gate** (not in the paper, off by default): with ``max_size_ratio=r`` a detection may
continue a track only when its width is within a factor ``r`` of the track's last box
(``1/r <= w_det / w_track <= r``). Without it, maximising the number of continued tracks can
swap a face with a false positive: a small false-positive box inside a near face's large
box continues the face's track, while the face continues a small stale track whose search
area holds the face's centre.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import as_real_array, check_finite, check_number

__all__ = ["as_boxes", "box_centres", "search_area", "in_search_area", "association_cost", "associate"]


def as_boxes(value: Any, name: str = "boxes") -> NDArray[np.float64]:
    """Validate boxes and return a new float64 array of shape ``(n, 4)``.

    Accepts an ``(n, 4)`` array-like, an empty sequence (no boxes) or any object with an
    ``xyxy`` attribute (e.g. ``gazesel.vision`` detections, supervision's ``Detections``).
    Each box must be finite with ``x1 > x0`` and ``y1 > y0``.
    """
    if hasattr(value, "xyxy") and not isinstance(value, np.ndarray):
        value = value.xyxy
        name = f"{name}.xyxy"
    arr = check_finite(as_real_array(value, name), name)
    if arr.size == 0 and arr.ndim <= 2 and (arr.ndim < 2 or arr.shape[-1] in (0, 4)):
        return np.zeros((0, 4), dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"{name}: expected boxes of shape (n, 4) = (x0, y0, x1, y1), got shape {arr.shape}")
    bad = np.flatnonzero((arr[:, 2] <= arr[:, 0]) | (arr[:, 3] <= arr[:, 1]))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{name}: expected x1 > x0 and y1 > y0 in every box (x0, y0, x1, y1), "
            f"got {arr[i].tolist()} at index {i}"
        )
    return arr


def _check_scale(search_scale: Any) -> float:
    return check_number(search_scale, "search_scale")


def box_centres(boxes: Any) -> NDArray[np.float64]:
    """Centres ``(n, 2)`` of boxes ``(n, 4)``."""
    b = as_boxes(boxes)
    return np.stack([(b[:, 0] + b[:, 2]) * 0.5, (b[:, 1] + b[:, 3]) * 0.5], axis=1)


def search_area(boxes: Any, search_scale: float = 2.0) -> NDArray[np.float64]:
    """The search areas ``(n, 4)`` of boxes: each box scaled by ``search_scale`` about its centre."""
    b = as_boxes(boxes)
    s = _check_scale(search_scale)
    c = box_centres(b)
    half = (b[:, 2:] - b[:, :2]) * (0.5 * s)
    return np.concatenate([c - half, c + half], axis=1)


def _normalised_offsets(track_boxes: NDArray[np.float64], det_boxes: NDArray[np.float64],
                        s: float) -> NDArray[np.float64]:
    tc = np.stack([(track_boxes[:, 0] + track_boxes[:, 2]) * 0.5, (track_boxes[:, 1] + track_boxes[:, 3]) * 0.5],
                  axis=1)
    dc = np.stack([(det_boxes[:, 0] + det_boxes[:, 2]) * 0.5, (det_boxes[:, 1] + det_boxes[:, 3]) * 0.5], axis=1)
    half = (track_boxes[:, 2:] - track_boxes[:, :2]) * (0.5 * s)  # (T, 2)
    return (dc[None, :, :] - tc[:, None, :]) / half[:, None, :]  # (T, n, 2)


def in_search_area(track_boxes: Any, det_boxes: Any, search_scale: float = 2.0) -> NDArray[np.bool_]:
    """``gate[t, d]``: the centre of detection ``d`` lies in track ``t``'s search area."""
    t = as_boxes(track_boxes, "track_boxes")
    d = as_boxes(det_boxes, "det_boxes")
    s = _check_scale(search_scale)
    off = _normalised_offsets(t, d, s)
    return np.all(np.abs(off) <= 1.0, axis=2)


def check_size_ratio(value: Any, name: str = "max_size_ratio") -> float:
    """A size ratio ``>= 1`` (``math.inf``: no size gate)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name}: expected a number >= 1 (inf: off), got {type(value).__name__}")
    r = float(value)
    if math.isnan(r) or r < 1.0:
        raise ValueError(f"{name}: expected a width ratio >= 1 (inf: off), got {value!r}")
    return r


def association_cost(track_boxes: Any, det_boxes: Any, search_scale: float = 2.0,
                     max_size_ratio: float = math.inf) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``(cost, gate)``, both ``(T, n)``: normalised squared centre distance and the search-area test.

    ``cost[t, d]`` lies in ``[0, 2]`` wherever ``gate[t, d]`` holds. With a finite
    ``max_size_ratio`` the gate also needs the widths within that factor (module doc).
    """
    t = as_boxes(track_boxes, "track_boxes")
    d = as_boxes(det_boxes, "det_boxes")
    s = _check_scale(search_scale)
    r = check_size_ratio(max_size_ratio)
    off = _normalised_offsets(t, d, s)
    gate = np.all(np.abs(off) <= 1.0, axis=2)
    if r < math.inf:
        ratio = (d[None, :, 2] - d[None, :, 0]) / (t[:, None, 2] - t[:, None, 0])
        gate &= (ratio <= r) & (ratio * r >= 1.0)
    cost = np.sum(off * off, axis=2)
    return cost, gate


def associate(track_boxes: Any, det_boxes: Any, search_scale: float = 2.0,
              max_size_ratio: float = math.inf) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Optimal association of detections to tracks: ``(track_index, detection_index)`` arrays.

    Only pairs whose detection centre lies in the track's search area (and, with a finite
    ``max_size_ratio``, whose widths agree within that factor) are matched. The result
    continues the largest possible number of tracks and, among such associations, has the
    smallest total :func:`association_cost`. Pairs come sorted by track index. Neither
    input is modified.
    """
    from ..assign import linear_sum_assignment

    cost, gate = association_cost(track_boxes, det_boxes, search_scale, max_size_ratio)
    empty = np.zeros(0, dtype=np.int64)
    if not gate.any():
        return empty, empty.copy()
    rows_keep = np.flatnonzero(gate.any(axis=1))
    cols_keep = np.flatnonzero(gate.any(axis=0))
    g = gate[np.ix_(rows_keep, cols_keep)]
    c = cost[np.ix_(rows_keep, cols_keep)]
    k = min(g.shape)
    # Infeasible pairs cost more than any feasible assignment can (feasible costs are <= 2
    # each, at most k of them), so the solver first maximises the number of feasible pairs.
    big = 2.0 * k + 2.0
    weights = np.where(g, c, big)
    rows, cols = linear_sum_assignment(weights)
    ok = g[rows, cols]
    t_idx = rows_keep[rows[ok]].astype(np.int64)
    d_idx = cols_keep[cols[ok]].astype(np.int64)
    order = np.argsort(t_idx, kind="stable")
    return t_idx[order], d_idx[order]
