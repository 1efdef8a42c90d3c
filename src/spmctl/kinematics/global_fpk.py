"""The global forward solve of a coaxial SPM (``CoaxialSPM.fpk``'s fallback, ``fpk_all``):
every proper-rotation pose for each set of actuator angles, by a sweep of limb 0's cone."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["GLOBAL_SAMPLES", "global_solutions"]

_EZ = np.array([0.0, 0.0, 1.0])
# Samples of the first limb's cone in the global solve (0.5° apart).
GLOBAL_SAMPLES = 720


def global_solutions(spm, theta: np.ndarray) -> list[np.ndarray]:
    """All proper-rotation solutions for each actuator set (N,3) -> list of (k,3,3).

    Limb 0's platform axis v0 lies on the cone of half-angle alpha2 about w0; for each point
    of that cone, v1 lies on the cone about w1 at the fixed angle from v0 (0, 1 or 2
    points), which fixes the rotation R = [v0, v1, v0 x v1] H^-1; the roots of limb 2's
    closure along these curves are bracketed on a grid and polished by Newton on SO(3).
    Along the sweep everything is a scalar function of dot products, so the grid costs a few
    element-wise operations per sample.
    """
    n = len(theta)
    w = spm.intermediate_axes(theta)  # (n, 3, 3)
    w0, w1, w2 = w[:, 0], w[:, 1], w[:, 2]
    e1 = np.cross(_EZ, w0)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(w0, e1)
    s2, c2, cg = math.sin(spm.alpha2), spm._c2, spm._cos_v01
    # R v20 = ka v0 + kb v1 + kc (v0 x v1)
    ka, kb, kc = spm._home_basis_inv @ spm.v_home[2]
    ts = np.linspace(0.0, 2.0 * np.pi, GLOBAL_SAMPLES, endpoint=False)
    ct, st = np.cos(ts)[None, :], np.sin(ts)[None, :]

    def dots(x):  # x . v0(t) for a per-set vector x (n, 3) -> (n, T)
        return (c2 * np.einsum("ni,ni->n", x, w0)[:, None]
                + s2 * (ct * np.einsum("ni,ni->n", x, e1)[:, None]
                        + st * np.einsum("ni,ni->n", x, e2)[:, None]))

    d = dots(w1)  # w1 . v0
    p = dots(w2)  # w2 . v0
    r = dots(np.cross(w2, w1))  # w2 . (w1 x v0) = v0 . (w2 x w1)
    q = np.einsum("ni,ni->n", w2, w1)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        den = 1.0 - d * d
        a = (c2 - d * cg) / den
        b = (cg - d * c2) / den
        disc = 1.0 - (a * a + b * b + 2.0 * a * b * d)
        valid = (disc >= 0.0) & (den > 1e-12)
        c = np.sqrt(np.where(valid, disc, 0.0) / np.where(valid, den, 1.0))
    fvals = []
    for sign in (1.0, -1.0):
        cs = sign * c
        # w2 . v1 = a q + b p + c r;  w2 . (v0 x v1) = -a r + c (q - d p)
        f = (ka * p + kb * (a * q + b * p + cs * r) + kc * (-a * r + cs * (q - d * p)) - c2)
        fvals.append(np.where(valid, f, np.nan))
    # candidate brackets: (set, fractional sample index, branch sign; 0 = where they meet)
    cand = []
    for br, sign in ((0, 1.0), (1, -1.0)):
        f = fvals[br]
        fn = np.roll(f, -1, axis=1)
        hit = (f * fn <= 0.0) & np.isfinite(f) & np.isfinite(fn)
        i, j = np.nonzero(hit)
        if len(i):
            fa, fb = f[i, j], fn[i, j]
            same = fa == fb
            frac = np.where(same, 0.5, fa / np.where(same, 1.0, fa - fb))
            cand.append((i, j + frac, np.full(len(i), sign)))
    vn = np.roll(valid, -1, axis=1)
    vp = np.roll(valid, 1, axis=1)
    edge = valid & ~(vn & vp)
    i, j = np.nonzero(edge & (fvals[0] * fvals[1] <= 0.0))
    if len(i):
        cand.append((i, j.astype(float), np.zeros(len(i))))
    if not cand:
        return [np.empty((0, 3, 3)) for _ in range(n)]
    cn = np.concatenate([x[0] for x in cand])
    tc = np.concatenate([x[1] for x in cand]) * (2.0 * np.pi / GLOBAL_SAMPLES)
    sg = np.concatenate([x[2] for x in cand])
    # the rotation at each candidate
    w1c = w1[cn]
    v0 = c2 * w0[cn] + s2 * (np.cos(tc)[:, None] * e1[cn] + np.sin(tc)[:, None] * e2[cn])
    dc = np.einsum("ni,ni->n", w1c, v0)
    denc = np.maximum(1.0 - dc * dc, 1e-300)
    ac = (c2 - dc * cg) / denc
    bc = (cg - dc * c2) / denc
    cc = sg * np.sqrt(np.maximum(1.0 - (ac * ac + bc * bc + 2 * ac * bc * dc), 0.0) / denc)
    v1 = ac[:, None] * w1c + bc[:, None] * v0 + cc[:, None] * np.cross(w1c, v0)
    cm = np.stack([v0, v1, np.cross(v0, v1)], axis=-1) @ spm._home_basis_inv
    # project onto SO(3): the interpolated cone point is only near the closure
    u_, _, vt = np.linalg.svd(cm)
    cm = u_ @ vt
    flip = np.linalg.det(cm) < 0
    if np.any(flip):
        u_[flip, :, 2] *= -1.0
        cm[flip] = u_[flip] @ vt[flip]
    sol = spm._newton(theta[cn], cm)
    out: list[np.ndarray] = []
    order = np.argsort(cn, kind="stable")
    bounds = np.searchsorted(cn[order], np.arange(n + 1))
    for k in range(n):
        idx = order[bounds[k]:bounds[k + 1]]
        uniq: list[np.ndarray] = []
        for mk in sol.matrix[idx[sol.converged[idx]]]:
            if all(np.abs(mk - u).max() > 1e-7 for u in uniq):
                uniq.append(mk)
        out.append(np.array(uniq).reshape(-1, 3, 3))
    return out
