"""The options schema of the core (rvloss.options_schema): every face exposes every option with
the schema's default and the schema's checks; the loss terms and their gradient come from the
core and equal today's numpy/torch derivation to the bit."""

from __future__ import annotations

import inspect
import re

import numpy as np
import pytest
import rvloss
from torch_scenes import make_pair

SCHEMA = rvloss.options_schema()
DEFAULTS = {o["name"]: o["default"] for o in SCHEMA}

# A non-default allowed value of every option, and one out of its range (None: no such value).
OTHER = {
    "voting_step": (0.02, 0.0),
    "k": (3, 0),
    "bidirectional": (False, None),
    "rigid_weight": (0.5, -1.0),
    "free_weight": (2.0, float("inf")),
    "selection": ("consistency", "most"),
    "rigid_model": ("se2", "se3"),
    "yaw_step": (0.01, 4.0),
    "se2_gate": (0.3, 0.0),
    "se2_iterations": (3, 0),
    "num_threads": (1, -1),
    "max_votes": (10**7, -1),
}


def signature_defaults(fn) -> dict:
    """{option: default repr} from a nanobind function's signature (first line of __doc__)."""
    first = fn.__doc__.splitlines()[0]
    return dict(re.findall(r"(\w+): [^=,]+(?:\[[^\]]*\])?[^=,]* = ([^,)]+)", first))


def test_schema_lists_every_option_once_with_its_checks():
    names = [o["name"] for o in SCHEMA]
    assert len(names) == len(set(names))
    assert set(names) == set(OTHER)  # a new option needs a row in OTHER: its value and range
    assert rvloss.check_options() == DEFAULTS
    for name, (good, bad) in OTHER.items():
        assert rvloss.check_options(**{name: good})[name] == good
        if bad is not None:
            with pytest.raises((ValueError, TypeError), match=f"^{name}: ") as e:
                rvloss.check_options(**{name: bad})
            assert e.value.argument == name
    with pytest.raises(TypeError, match="unexpected keyword argument 'kk'"):
        rvloss.check_options(kk=1)
    o = {s["name"]: s for s in SCHEMA}
    assert (
        o["voting_step"]["min"] == 0 and o["voting_step"]["min_open"] and o["voting_step"]["finite"]
    )
    assert o["k"]["min"] == 1 and o["k"]["type"] == "int"
    assert o["selection"]["choices"] == ("votes", "consistency")


@pytest.mark.parametrize(
    "fn", [rvloss.compute, rvloss.refine, rvloss.Workspace.compute, rvloss.Workspace.refine]
)
def test_every_binding_has_every_option_with_the_schema_default(fn):
    sig = signature_defaults(fn)
    for o in SCHEMA:
        assert sig[o["name"]] == repr(o["default"]), o["name"]
    assert all(o["name"] in fn.__doc__ for o in SCHEMA)


def test_torch_faces_have_every_option_with_the_schema_default():
    torch = pytest.importorskip("torch")  # noqa: F841
    import rvloss.torch as rt

    assert rt.DEFAULTS == DEFAULTS
    assert rt.RVLoss().options == DEFAULTS
    for fn in (rt.rvloss, rt.RVLoss):
        params = inspect.signature(fn).parameters
        for o in SCHEMA:
            assert params[o["name"]].default == o["default"], (fn, o["name"])
            assert params[o["name"]].kind is inspect.Parameter.KEYWORD_ONLY
        assert all(o["name"] in rt.rvloss.__doc__ for o in SCHEMA)
    for name, (good, bad) in OTHER.items():
        assert rt.RVLoss(**{name: good}).options[name] == good
        if bad is not None:
            with pytest.raises((ValueError, TypeError), match=f"^{name}: "):
                rt.RVLoss(**{name: bad})
    with pytest.raises(TypeError, match=r"^RVLoss\(\) got an unexpected keyword argument 'kk'"):
        rt.RVLoss(kk=1)


@pytest.mark.parametrize("name", sorted(OTHER))
def test_each_option_reaches_the_core_from_every_face(name):
    """The non-default value of each option gives compute(), Workspace.compute() and
    rvloss.torch the same result."""
    torch = pytest.importorskip("torch")
    import rvloss.torch as rt

    P0, P1, F0, c0, c1 = make_pair(600, 7)
    opt = {name: OTHER[name][0]}
    r = rvloss.compute(P0, P1, F0, c0, c1, **opt)
    w = rvloss.Workspace().compute(P0, P1, F0, c0, c1, **opt)
    t = [torch.from_numpy(a) for a in (P0, P1, F0, c0, c1)]
    loss, aux = rt.rvloss(*t, **opt)
    loss_m, _ = rt.RVLoss(**opt)(*t)
    assert r.loss == w.loss == loss.item() == loss_m.item()
    assert np.array_equal(aux["pseudo_labels"].rigid0.numpy(), r.rigid0)


def test_max_votes_is_reachable_and_names_k():
    torch = pytest.importorskip("torch")
    import rvloss.torch as rt

    P0, P1, F0, c0, c1 = make_pair(600, 7)
    with pytest.raises(ValueError, match="^k: ") as e:
        rvloss.compute(P0, P1, F0, c0, c1, max_votes=10)
    assert e.value.argument == "k"
    t = [torch.from_numpy(a) for a in (P0, P1, F0, c0, c1)]
    with pytest.raises(ValueError, match="^k: "):
        rt.rvloss(*t, max_votes=10)


def test_hdbscan_schema_and_presets():
    schema = rvloss.options_schema("hdbscan")
    sig = signature_defaults(rvloss.hdbscan)
    for o in schema:
        assert sig[o["name"]] == repr(o["default"]), o["name"]
    osf = {
        o["name"]: o["default"] for o in rvloss.options_schema("hdbscan", preset="opensceneflow")
    }
    assert osf["min_cluster_size"] == 20 and osf["cluster_selection_epsilon"] == 0.7
    assert osf["alpha"] == 1.0 and osf["min_samples"] is None
    cl = rvloss.check_options("hdbscan", preset="opensceneflow_cluster")
    assert cl["alpha"] == 1.1 and cl["min_cluster_size"] == 20
    assert (
        rvloss.check_options("hdbscan", preset="opensceneflow", min_samples=5)["min_samples"] == 5
    )
    with pytest.raises(ValueError, match="^min_samples: must be >= 1 or None"):
        rvloss.check_options("hdbscan", min_samples=0)
    with pytest.raises(ValueError, match="^preset: "):
        rvloss.options_schema("hdbscan", preset="seflow")
    with pytest.raises(ValueError, match="^preset: "):
        rvloss.check_options(preset="opensceneflow")
    with pytest.raises(ValueError, match="^kind: "):
        rvloss.options_schema("dbscan")
    P = make_pair(300, 2)[0]
    assert np.array_equal(
        rvloss.hdbscan(P, **cl),
        rvloss.hdbscan(P, min_cluster_size=20, cluster_selection_epsilon=0.7, alpha=1.1),
    )


def _mean_norm_np(a, b):
    """The numpy derivation of a term rvloss.torch used before the core gave the terms."""
    s = None
    for c in range(3):
        d = np.subtract(a[:, c], b[:, c], dtype=np.float64)
        np.multiply(d, d, out=d)
        s = d if s is None else np.add(s, d, out=s)
    return float(np.sqrt(s, out=s).mean())


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n", [300, 9000, 20000])
def test_terms_equal_numpy_means_to_the_bit(dtype, n):
    P0, P1, F0, c0, c1 = (a.astype(dtype) if a.dtype.kind == "f" else a for a in make_pair(n, 3))
    r = rvloss.compute(P0, P1, F0, c0, c1, rigid_weight=0.7)
    assert r.terms["rigid0"] == _mean_norm_np(F0, r.rigid0)
    assert r.terms["free0"] == _mean_norm_np(F0, r.free0)
    assert r.terms["rigid1"] == _mean_norm_np(r.flow1, r.rigid1)
    assert r.terms["free1"] == _mean_norm_np(r.flow1, r.free1)
    t = r.terms
    assert r.loss == pytest.approx(
        0.7 * (t["rigid0"] + t["rigid1"]) + t["free0"] + t["free1"], rel=1e-6
    )
    one = rvloss.compute(P0, P1, F0, c0, c1, bidirectional=False)
    assert set(one.terms) == {"rigid0", "free0"}


def test_terms_gradient_is_the_cores():
    P0, P1, F0, c0, c1 = make_pair(2000, 4)
    r = rvloss.compute(P0, P1, F0, c0, c1, rigid_weight=0.7, free_weight=1.3)
    g = rvloss.terms_gradient(F0, r, rigid0=0.7, free0=1.3, rigid1=0.7, free1=1.3)
    assert g.dtype == np.float64 and np.array_equal(g, r.grad)
    # One term: its gradient against central differences with the labels held fixed.
    g = rvloss.terms_gradient(F0, r, free1=1.0)
    nn = r.nn

    def free1(F):
        return _mean_norm_np(-F[nn], r.free1)

    h = 1e-6
    for i in range(0, 2000, 97):
        for c in range(3):
            a, b = F0.copy(), F0.copy()
            a[i, c] += h
            b[i, c] -= h
            assert g[i, c] == pytest.approx((free1(a) - free1(b)) / (2 * h), rel=1e-4, abs=1e-9)
    with pytest.raises(ValueError, match="^rigid1: "):
        rvloss.terms_gradient(F0, rvloss.compute(P0, P1, F0, c0, c1, bidirectional=False), rigid1=1)
    with pytest.raises(TypeError, match="^F0: "):
        rvloss.terms_gradient(F0.astype(np.float32), r, rigid0=1)
    with pytest.raises(ValueError, match="^rigid0: has 2000 rows but F0 has 3"):
        rvloss.terms_gradient(F0[:3], r, rigid0=1)


def test_timings_are_complete_and_refine_returns_them():
    P0, P1, F0, c0, c1 = make_pair(800, 5)
    r = rvloss.compute(P0, P1, F0, c0, c1, rigid_model="se2")
    assert {
        "trees",
        "stage1",
        "vote1",
        "stage2",
        "free",
        "se2",
        "backward_nn",
        "loss",
        "total",
    } <= set(r.timings)
    assert r.timings["se2"] > 0
    out = rvloss.refine(P0, P1, F0, c0)
    rigid, free = out
    assert len(out) == 2 and out[0] is out.rigid and out[-1] is out.free
    assert np.array_equal(rigid, out.rigid) and np.array_equal(free, out.free)
    assert out.timings["total"] > 0 and out.timings["nn_queries"] > 0
    w = rvloss.Workspace().refine(P0, P1, F0, c0)
    assert np.array_equal(w.rigid, rigid) and w.timings["total"] > 0
