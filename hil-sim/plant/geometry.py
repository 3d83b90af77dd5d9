"""Planar geometry of the support polygon: convex hull and the signed margin of a point.

Written independently of aplomb's `balance` crate (same definitions: the hull of the contact
points seen from above, counter-clockwise; the margin is the distance of the CoM's ground
projection to the nearest hull edge, positive inside, negative outside).
"""

from __future__ import annotations

import math

import numpy as np


def convex_hull(points) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain) of 2-D points, as an (n, 2) array.

    Collinear points on an edge are dropped; duplicates are merged. Returns fewer than three
    rows when the points are degenerate (a point or a segment).
    """
    pts = sorted({(round(float(p[0]), 12), round(float(p[1]), 12)) for p in points})
    if len(pts) <= 2:
        return np.array(pts, dtype=float).reshape(-1, 2)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 1e-15:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 1e-15:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=float)


def _segment_distance(p, a, b) -> float:
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0.0 else min(1.0, max(0.0, float((p - a) @ ab) / denom))
    return float(np.linalg.norm(p - (a + t * ab)))


def signed_margin(hull: np.ndarray, point) -> float:
    """Signed distance of `point` (x, y) to the polygon `hull` (counter-clockwise), m.

    Positive inside (distance to the nearest edge), negative outside (minus the distance to
    the polygon). An empty hull gives -inf; a point or segment hull gives minus the distance.
    """
    p = np.asarray(point, dtype=float)[:2]
    n = len(hull)
    if n == 0:
        return -math.inf
    if n == 1:
        return -float(np.linalg.norm(p - hull[0]))
    if n == 2:
        return -_segment_distance(p, hull[0], hull[1])
    inside = True
    nearest = math.inf
    for k in range(n):
        a, b = hull[k], hull[(k + 1) % n]
        edge = b - a
        if edge[0] * (p[1] - a[1]) - edge[1] * (p[0] - a[0]) < 0.0:
            inside = False
        nearest = min(nearest, _segment_distance(p, a, b))
    return nearest if inside else -nearest


def reduce_points(points: np.ndarray, limit: int) -> np.ndarray:
    """At most `limit` points of `points` (m, 3) that keep their top-view convex hull.

    The hull vertices (in x, y) are kept; when there are more than `limit`, every k-th of
    them. Interior points are dropped: they do not change the support polygon.
    """
    if len(points) <= limit:
        return points
    hull = convex_hull(points[:, :2])
    keep = []
    for h in hull:
        k = int(np.argmin(np.linalg.norm(points[:, :2] - h, axis=1)))
        if k not in keep:
            keep.append(k)
    if len(keep) > limit:
        step = len(keep) / limit
        keep = [keep[int(i * step)] for i in range(limit)]
    return points[keep]
