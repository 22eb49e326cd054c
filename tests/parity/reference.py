"""Vectorized numpy/scipy reference of RVLoss, following shared/spec/SEMANTICS.md.

Everything is float64. Bin indices are int32 (the key type): a motion whose
quantized index falls outside [-2**31, 2**31 - 1] is an input error ("step").
Quantization is `floor(m / step + 0.5)` and a candidate flow is `ix * step`,
both evaluated in double exactly as written.
"""

import operator

import numpy as np
from scipy.spatial import cKDTree

WORKERS = 1  # cKDTree query threads (the baseline is single-threaded)

_LO, _HI = -(1 << 31), (1 << 31) - 1  # int32 bin index range
_OFF = 1 << 31  # shifts an int32 index to [0, 2**32)
_LOW32 = (1 << 32) - 1
# 3x3 neighbours; those before (0, 0) have the smaller key and win count ties.
_NEIGHBOURS = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]


# ----------------------------------------------------------------- validation
def _cloud(name, X, rows=None):
    """float64 (N, 3) finite array; `rows` None means it must be non-empty."""
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not a numeric array") from None
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {X.shape}")
    if rows is None and len(X) == 0:
        raise ValueError(f"{name}: empty point cloud")
    if rows is not None and len(X) != rows:
        raise ValueError(f"{name}: {len(X)} rows, expected {rows}")
    if not np.isfinite(X).all():
        raise ValueError(f"{name}: NaN or infinite value")
    return X


def _labels(name, c, rows):
    """1-D integer label array with `rows` entries."""
    c = np.asarray(c)
    if c.ndim != 1 or c.dtype.kind not in "iu":
        raise ValueError(f"{name}: expected a 1-D integer array, got {c.dtype} {c.shape}")
    if len(c) != rows:
        raise ValueError(f"{name}: {len(c)} labels, expected {rows}")
    return c


def _params(step, k):
    """Validated (step, k)."""
    try:
        step = float(step)
    except (TypeError, ValueError):
        raise ValueError("step: not a number") from None
    if not np.isfinite(step) or step <= 0:
        raise ValueError(f"step: must be finite and > 0, got {step}")
    try:
        k = operator.index(k)
    except TypeError:
        raise ValueError(f"k: must be an integer, got {k!r}") from None
    if k < 1:
        raise ValueError(f"k: must be >= 1, got {k}")
    return step, k


# ------------------------------------------------------------------- voting
def _dense_clusters(c):
    """Dense cluster ids 0..n-1; every label < 0 becomes a cluster of its own."""
    neg = c < 0
    ids = np.empty(len(c), np.int64)
    uniq, inv = np.unique(c[~neg], return_inverse=True)
    ids[~neg] = inv.reshape(-1)
    ids[neg] = len(uniq) + np.arange(np.count_nonzero(neg))
    return ids, len(uniq) + int(np.count_nonzero(neg))


def _quantize(M, step):
    """int64 bin indices (ix, iy) of motions M (x and y only)."""
    q = np.floor(M[:, :2] / step + 0.5)
    if q.size and (q.min() < _LO or q.max() > _HI):
        raise ValueError(
            "step: a motion's bin index does not fit int32 (motion too large for step)"
        )
    q = q.astype(np.int64)
    return q[:, 0], q[:, 1]


class _Bins:
    """Sparse histogram of (cluster, ix, iy) votes, sorted by cluster then key.

    Two-level int64 keys: rank of (cluster, ix), then (rank, iy); always exact.
    """

    def __init__(self, cl, ix, iy):
        self.u1, r1 = np.unique((cl << 32) | (ix + _OFF), return_inverse=True)
        self.u2, self.count = np.unique((r1.reshape(-1) << 32) | (iy + _OFF), return_counts=True)
        k1 = self.u1[self.u2 >> 32]
        self.cl = k1 >> 32
        self.ix = (k1 & _LOW32) - _OFF
        self.iy = (self.u2 & _LOW32) - _OFF

    def lookup(self, cl, ix, iy):
        """Vote counts of bins (cl, ix, iy); 0 where absent."""
        ok = (ix >= _LO) & (ix <= _HI) & (iy >= _LO) & (iy <= _HI)
        k1 = (cl << 32) | (np.clip(ix, _LO, _HI) + _OFF)
        p1 = np.minimum(np.searchsorted(self.u1, k1), len(self.u1) - 1)
        ok &= self.u1[p1] == k1
        k2 = (p1 << 32) | (np.clip(iy, _LO, _HI) + _OFF)
        p2 = np.minimum(np.searchsorted(self.u2, k2), len(self.u2) - 1)
        ok &= self.u2[p2] == k2
        return np.where(ok, self.count[p2], 0)


def _group_starts(sorted_ids):
    """Indices where a run of equal ids begins."""
    return np.flatnonzero(np.r_[True, sorted_ids[1:] != sorted_ids[:-1]])


def _candidates(cl, ix, iy, k):
    """GRF steps 3-5: votes -> NMS survivors -> top-k per cluster.

    Returns (cl, ix, iy) of the candidates, grouped by cluster, each group in
    (count desc, key asc) order.
    """
    b = _Bins(cl, ix, iy)
    keep = np.ones(len(b.count), bool)
    for dx, dy in _NEIGHBOURS:
        cn = b.lookup(b.cl, b.ix + dx, b.iy + dy)
        keep &= (cn < b.count) if (dx, dy) < (0, 0) else (cn <= b.count)
    s = np.flatnonzero(keep)
    s = s[np.lexsort((-b.count[s], b.cl[s]))]  # stable: key order kept on ties
    scl = b.cl[s]
    starts = _group_starts(scl)
    rank = np.arange(len(s)) - np.repeat(starts, np.diff(np.r_[starts, len(s)]))
    s = s[rank < k]
    return b.cl[s], b.ix[s], b.iy[s]


def _flows(ix, iy, step):
    """Bin indices -> flows (ix * step, iy * step, 0)."""
    return np.stack([ix * step, iy * step, np.zeros(len(ix))], axis=1)


# ------------------------------------------------------------------- runoff
def _runoff(P, Q, G, c, step, k):
    """Runoff vote on validated inputs."""
    tree = cKDTree(Q)

    def nn(X):
        return Q[tree.query(X, workers=WORKERS)[1]]

    cl, ncl = _dense_clusters(c)
    # Stage 1: guided NN motion -> candidates per cluster.
    ccl, cix, ciy = _candidates(cl, *_quantize(nn(P + G) - P, step), k)
    n = np.bincount(ccl, minlength=ncl)  # k_eff per cluster (>= 1)
    start = np.cumsum(n) - n
    # Stage 2: point i votes once per candidate of its cluster.
    reps = n[cl]
    pt = np.repeat(np.arange(len(P)), reps)
    row = np.repeat(start[cl] - (np.cumsum(reps) - reps), reps) + np.arange(len(pt))
    Pp = P[pt]
    b = _Bins(cl[pt], *_quantize(nn(Pp + _flows(cix[row], ciy[row], step)) - Pp, step))
    # Argmax per cluster; bins are key-sorted within a cluster, so first max wins.
    starts = _group_starts(b.cl)
    best = np.maximum.reduceat(b.count, starts)
    top = np.flatnonzero(b.count == np.repeat(best, np.diff(np.r_[starts, len(b.cl)])))
    top = top[_group_starts(b.cl[top])]  # one per cluster, in cluster order 0..ncl-1
    T = _flows(b.ix[top], b.iy[top], step)[cl]
    FF = nn(P + T) - P
    return T, FF


def runoff(P, Q, G, c, step=0.01, k=10):
    """Rigid flow T (L x 3, z = 0) and free-form flow FF (L x 3) of P towards Q."""
    P = _cloud("P", P)
    Q = _cloud("Q", Q)
    G = _cloud("G", G, len(P))
    c = _labels("c", c, len(P))
    step, k = _params(step, k)
    return _runoff(P, Q, G, c, step, k)


# --------------------------------------------------------------------- loss
def _norm(v):
    return np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])


def _unit(v):
    """v / |v| row-wise, 0 for zero rows."""
    n = _norm(v)
    out = np.zeros_like(v)
    nz = n > 0
    out[nz] = v[nz] / n[nz, None]
    return out


def _term(T, FF, F, w_r, w_f):
    """(mean loss, per-point gradient w.r.t. F) of one direction."""
    L = len(F)
    loss = np.sum(w_r * _norm(T - F) + w_f * _norm(FF - F)) / L
    grad = (w_r * _unit(F - T) + w_f * _unit(F - FF)) / L
    return loss, grad


def compute(P0, P1, F0, c0, c1, step=0.01, k=10, bidirectional=True, w_r=1.0, w_f=1.0):
    """RVLoss value, gradient w.r.t. F0, and pseudo labels (see SEMANTICS)."""
    P0 = _cloud("P0", P0)
    P1 = _cloud("P1", P1)
    F0 = _cloud("F0", F0, len(P0))
    c0 = _labels("c0", c0, len(P0))
    c1 = _labels("c1", c1, len(P1))
    step, k = _params(step, k)
    w_r, w_f = float(w_r), float(w_f)

    T0, FF0 = _runoff(P0, P1, F0, c0, step, k)
    loss, grad = _term(T0, FF0, F0, w_r, w_f)
    empty = np.zeros((0, 3))
    F1, T1, FF1 = empty, empty, empty
    if bidirectional:
        nn = cKDTree(P0 + F0).query(P1, workers=WORKERS)[1]
        F1 = -F0[nn]
        T1, FF1 = _runoff(P1, P0, F1, c1, step, k)
        loss1, g1 = _term(T1, FF1, F1, w_r, w_f)
        loss += loss1
        for d in range(3):
            grad[:, d] -= np.bincount(nn, weights=g1[:, d], minlength=len(P0))
    return {
        "loss": float(loss),
        "grad": grad,
        "rigid0": T0,
        "free0": FF0,
        "flow1": F1,
        "rigid1": T1,
        "free1": FF1,
    }


def load_inputs(directory):
    """(P0, P1, F0, c0, c1) from P0.npy, P1.npy, F0.npy, c0.npy, c1.npy; clouds as float64."""

    def load(name):
        return np.load(f"{directory}/{name}.npy")

    return (*(load(n).astype(np.float64) for n in ("P0", "P1", "F0")), load("c0"), load("c1"))


# ---------------------------------------------------------------- self-test
def _self_test():
    rng = np.random.default_rng(0)
    step = 0.01

    # NMS tie rule and top-k order on hand-made votes of one cluster.
    votes = [(0, 0)] * 3 + [(1, 0)] * 3 + [(5, 5), (5, 6)] + [(10, 10)] * 2 + [(12, 12)] * 2
    ix, iy = (np.array(v, np.int64) for v in zip(*votes))
    zero = np.zeros(len(ix), np.int64)
    _, cx, cy = _candidates(zero, ix, iy, 10)
    assert list(zip(cx, cy)) == [(0, 0), (10, 10), (12, 12), (5, 5)], list(zip(cx, cy))
    _, cx, cy = _candidates(zero, ix, iy, 3)
    assert list(zip(cx, cy)) == [(0, 0), (10, 10), (12, 12)]
    # Diagonal neighbour with equal count and smaller key suppresses.
    _, cx, cy = _candidates(np.zeros(2, np.int64), np.array([3, 4]), np.array([7, 6]), 10)
    assert list(zip(cx, cy)) == [(3, 7)]
    # Stage-2 tie (2 votes each for bins (1, 0) and (3, 0)): the smaller key wins.
    P = np.array([[0.0, 0, 0], [100.0, 0, 0]])
    T, FF = runoff(P, P + [[1.0, 0, 0], [3.0, 0, 0]], np.zeros((2, 3)), [5, 5], step=1.0)
    assert np.array_equal(T, [[1.0, 0, 0]] * 2) and np.array_equal(FF, [[1.0, 0, 0], [3.0, 0, 0]])

    # Two boxes moving rigidly, a static box, unclustered static points.
    def box(centre, size, n):
        return centre + (rng.random((n, 3)) - 0.5) * size

    moves = [(0.30, -0.12, 0.0), (-0.55, 0.21, 0.0), (0.0, 0.0, 0.0)]
    boxes = [
        box(np.array(ctr), np.array([4.0, 2.0, 1.5]), 300)
        for ctr in [(0, 0, 1), (10, 5, 1), (-8, -6, 1)]
    ]
    noise = box(np.array([0.0, 20.0, 1.0]), np.array([30.0, 5.0, 2.0]), 50)
    P0 = np.concatenate(boxes + [noise])
    t = np.concatenate(
        [np.tile(m, (len(b), 1)) for m, b in zip(moves, boxes)] + [np.zeros((len(noise), 3))]
    )
    c0 = np.concatenate(
        [np.full(len(b), lab) for lab, b in zip([7, 3, 100], boxes)] + [np.full(len(noise), -1)]
    )
    P1 = P0 + t
    G = t + rng.normal(0, 0.003, t.shape)
    T, FF = runoff(P0, P1, G, c0, step)
    bins = np.round(t / step)
    assert np.array_equal(T, _flows(bins[:, 0], bins[:, 1], step)), "rigid flow not recovered"
    assert np.allclose(FF, t, atol=1e-12), "free-form flow not recovered"

    # Static scene: zero rigid and free-form flow; exact guidance: zero loss.
    T, FF = runoff(P0, P0, rng.normal(0, 0.002, P0.shape), c0, step)
    assert not T.any() and not FF.any()
    out = compute(P0, P1, t, c0, c0, step)
    assert out["loss"] < 1e-12
    assert np.array_equal(out["flow1"], -t)

    # A uniform offset of the guidance: loss 2|d| per direction, gradient along d.
    d = np.array([0.002, 0.0, 0.0])
    out = compute(P0, P1, t + d, c0, c0, step, bidirectional=False)
    assert abs(out["loss"] - 2 * 0.002) < 1e-9, out["loss"]
    assert np.allclose(out["grad"], 2 * np.array([1.0, 0, 0]) / len(P0))
    assert out["flow1"].shape == (0, 3)
    out = compute(P0, P1, t + d, c0, c0, step)
    assert abs(out["loss"] - 4 * 0.002) < 1e-9, out["loss"]
    assert np.allclose(out["grad"], 4 * np.array([1.0, 0, 0]) / len(P0))  # F1 = -F0 adds up
    out = compute(P0, P1, t + d, c0, c0, step, w_r=1.0, w_f=0.0)
    assert abs(out["loss"] - 2 * 0.002) < 1e-9

    # Input errors name the argument.
    bad = [
        (dict(P0=P0[:0]), "P0"),
        (dict(P1=np.zeros((0, 3))), "P1"),
        (dict(F0=t[:-1]), "F0"),
        (dict(c0=c0[:-1]), "c0"),
        (dict(c1=c0[1:]), "c1"),
        (dict(P1=np.where(P1 == P1[0, 0], np.nan, P1)), "P1"),
        (dict(F0=np.where(t == t[0, 0], np.inf, t)), "F0"),
        (dict(step=0.0), "step"),
        (dict(step=np.nan), "step"),
        (dict(k=0), "k"),
        (dict(step=1e-12), "step"),
    ]
    for kw, name in bad:
        args = dict(P0=P0, P1=P1, F0=t, c0=c0, c1=c0, step=step) | kw
        try:
            compute(**args)
        except ValueError as e:
            assert str(e).startswith(name + ":"), (name, e)
        else:
            raise AssertionError(f"no error for bad {name}")
    print("reference self-test: OK")


if __name__ == "__main__":
    _self_test()
