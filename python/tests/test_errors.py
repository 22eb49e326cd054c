"""Bad input from Python: each case raises TypeError (wrong type, dtype or shape) or ValueError
(bad value) whose message starts with the argument's name; nothing else escapes, nothing
crashes."""

import itertools

import numpy as np
import pytest
import rvloss

rng = np.random.default_rng(0)
P = rng.uniform(-5, 5, (300, 3))
Q = P + [0.2, 0.0, 0.0]
F = np.zeros_like(P)
C = (np.arange(300) // 50).astype(np.int32)


def with_nan(a, row=7):
    a = a.copy()
    a[row, 1] = np.nan
    return a


def replaced(position, value, base=(P, Q, F, C, C)):
    args = list(base)
    args[position] = value
    return args


# (id, function, positional args, keyword args, exception, message pattern at the start)
CASES = [
    (
        "int-dtype",
        rvloss.compute,
        replaced(0, P.astype(np.int64)),
        {},
        TypeError,
        r"P0: expected float32 or float64, got int64",
    ),
    (
        "float16",
        rvloss.compute,
        replaced(2, F.astype(np.float16)),
        {},
        TypeError,
        r"F0: expected float32 or float64, got float16",
    ),
    ("complex", rvloss.compute, replaced(1, Q.astype(np.complex128)), {}, TypeError, r"P1: "),
    (
        "mixed-float32-float64",
        rvloss.compute,
        replaced(1, Q.astype(np.float32)),
        {},
        TypeError,
        r"P1: must have P0's dtype: P0, P1, F0 are float64, float32 and float64",
    ),
    (
        "shape-N-2",
        rvloss.compute,
        replaced(0, P[:, :2]),
        {},
        TypeError,
        r"P0: expected shape \(N, 3\), got \(300, 2\)",
    ),
    (
        "3-D-array",
        rvloss.compute,
        replaced(2, F[None]),
        {},
        TypeError,
        r"F0: expected shape \(N, 3\), got \(1, 300, 3\)",
    ),
    ("1-D-cloud", rvloss.compute, replaced(1, Q.ravel()), {}, TypeError, r"P1: expected shape"),
    ("list", rvloss.compute, replaced(0, P.tolist()), {}, TypeError, r"P0: expected an array"),
    ("none", rvloss.compute, replaced(1, None), {}, TypeError, r"P1: expected an array"),
    ("string-labels", rvloss.compute, replaced(3, "abc"), {}, TypeError, r"c0: expected an array"),
    (
        "nan",
        rvloss.compute,
        replaced(1, with_nan(Q)),
        {},
        ValueError,
        r"P1: non-finite value in row 7",
    ),
    (
        "inf",
        rvloss.compute,
        replaced(2, np.where(F == 0, np.inf, F)),
        {},
        ValueError,
        r"F0: non-finite",
    ),
    ("empty", rvloss.compute, [P[:0], Q, F[:0], C[:0], C], {}, ValueError, r"P0: is empty"),
    ("empty-target", rvloss.compute, [P, Q[:0], F, C, C[:0]], {}, ValueError, r"P1: is empty"),
    (
        "mismatched-rows",
        rvloss.compute,
        replaced(2, F[:-1]),
        {},
        ValueError,
        r"F0: has 299 rows but P0 has 300",
    ),
    (
        "labels-wrong-length",
        rvloss.compute,
        replaced(4, C[:10]),
        {},
        ValueError,
        r"c1: has 10 entries but P1 has 300",
    ),
    (
        "bool-labels",
        rvloss.compute,
        replaced(3, C > 2),
        {},
        TypeError,
        r"c0: expected integer labels, got bool",
    ),
    (
        "float-labels",
        rvloss.compute,
        replaced(4, C.astype(float)),
        {},
        TypeError,
        r"c1: expected integer labels, got float64",
    ),
    (
        "2-D-labels",
        rvloss.compute,
        replaced(3, C[:, None]),
        {},
        TypeError,
        r"c0: expected a 1-D integer array",
    ),
    (
        "labels-beyond-int32",
        rvloss.compute,
        replaced(3, C.astype(np.int64) + 2**40),
        {},
        ValueError,
        r"c0: label at 0 does not fit in int32",
    ),
    ("negative-k", rvloss.compute, [P, Q, F, C, C], {"k": -1}, ValueError, r"k: must be >= 1"),
    ("k-zero", rvloss.compute, [P, Q, F, C, C], {"k": 0}, ValueError, r"k: "),
    ("k-float", rvloss.compute, [P, Q, F, C, C], {"k": 2.0}, TypeError, r"k: expected an int"),
    ("k-string", rvloss.compute, [P, Q, F, C, C], {"k": "3"}, TypeError, r"k: expected an int"),
    ("k-huge", rvloss.compute, [P, Q, F, C, C], {"k": 2**40}, ValueError, r"k: must fit"),
    (
        "voting-step-zero",
        rvloss.compute,
        [P, Q, F, C, C],
        {"voting_step": 0},
        ValueError,
        r"voting_step: ",
    ),
    (
        "voting-step-nan",
        rvloss.compute,
        [P, Q, F, C, C],
        {"voting_step": float("nan")},
        ValueError,
        r"voting_step: ",
    ),
    (
        "voting-step-too-fine",
        rvloss.compute,
        [P * 1e6, Q * 1e6, F, C, C],
        {"voting_step": 1e-12},
        ValueError,
        r"voting_step: ",
    ),
    (
        "voting-step-none",
        rvloss.compute,
        [P, Q, F, C, C],
        {"voting_step": None},
        TypeError,
        r"voting_step: expected a float",
    ),
    (
        "negative-weight",
        rvloss.compute,
        [P, Q, F, C, C],
        {"rigid_weight": -1.0},
        ValueError,
        r"rigid_weight: ",
    ),
    (
        "negative-threads",
        rvloss.compute,
        [P, Q, F, C, C],
        {"num_threads": -2},
        ValueError,
        r"num_threads: ",
    ),
    (
        "bidirectional-int",
        rvloss.compute,
        [P, Q, F, C, C],
        {"bidirectional": 1},
        TypeError,
        r"bidirectional: expected a bool",
    ),
    (
        "unknown-option",
        rvloss.compute,
        [P, Q, F, C, C],
        {"kk": 3},
        TypeError,
        r"compute\(\) got an unexpected keyword argument 'kk'",
    ),
    ("refine-nan", rvloss.refine, [with_nan(P), Q, F, C], {}, ValueError, r"P0: non-finite"),
    (
        "refine-mixed",
        rvloss.refine,
        [P, Q, F.astype(np.float32), C],
        {},
        TypeError,
        r"F0: must have P0's dtype",
    ),
    ("refine-labels", rvloss.refine, [P, Q, F, C[:3]], {}, ValueError, r"c0: has 3 entries"),
    ("refine-k", rvloss.refine, [P, Q, F, C], {"k": 0}, ValueError, r"k: "),
    (
        "refine-unknown",
        rvloss.refine,
        [P, Q, F, C],
        {"selection_mode": 1},
        TypeError,
        r"refine\(\) got an unexpected keyword argument 'selection_mode'",
    ),
    (
        "refine-selection",
        rvloss.refine,
        [P, Q, F, C],
        {"selection": "crowd"},
        ValueError,
        r"selection: must be votes or consistency, got 'crowd'",
    ),
    ("refine-yaw-step", rvloss.refine, [P, Q, F, C], {"yaw_step": 0.0}, ValueError, r"yaw_step: "),
    (
        "compute-rigid-model",
        rvloss.compute,
        [P, Q, F, C, C],
        {"rigid_model": 2},
        TypeError,
        r"rigid_model: ",
    ),
    ("hdbscan-one-point", rvloss.hdbscan, [P[:1]], {}, ValueError, r"points: "),
    ("hdbscan-nan", rvloss.hdbscan, [with_nan(P)], {}, ValueError, r"points: non-finite"),
    ("hdbscan-shape", rvloss.hdbscan, [P[:, :2]], {}, TypeError, r"points: expected shape"),
    (
        "hdbscan-min-cluster-size",
        rvloss.hdbscan,
        [P],
        {"min_cluster_size": 1},
        ValueError,
        r"min_cluster_size: must be >= 2",
    ),
    (
        "hdbscan-min-samples-zero",
        rvloss.hdbscan,
        [P],
        {"min_samples": 0},
        ValueError,
        r"min_samples: must be >= 1 or None",
    ),
    (
        "hdbscan-method",
        rvloss.hdbscan,
        [P],
        {"cluster_selection_method": "best"},
        ValueError,
        r"cluster_selection_method: must be eom or leaf, got 'best'",
    ),
    (
        "hdbscan-method-type",
        rvloss.hdbscan,
        [P],
        {"cluster_selection_method": 1},
        TypeError,
        r"cluster_selection_method: ",
    ),
    ("hdbscan-alpha", rvloss.hdbscan, [P], {"alpha": 0.0}, ValueError, r"alpha: "),
    (
        "hdbscan-epsilon",
        rvloss.hdbscan,
        [P],
        {"cluster_selection_epsilon": -1},
        ValueError,
        r"cluster_selection_epsilon: ",
    ),
    (
        "hdbscan-unknown",
        rvloss.hdbscan,
        [P],
        {"metric": "l1"},
        TypeError,
        r"hdbscan\(\) got an unexpected keyword argument 'metric'",
    ),
    ("dbscan-eps", rvloss.dbscan, [P, 0.0, 5], {}, ValueError, r"eps: "),
    ("dbscan-eps-type", rvloss.dbscan, [P, "0.5", 5], {}, TypeError, r"eps: expected a float"),
    ("dbscan-min-points", rvloss.dbscan, [P, 0.5, 0], {}, ValueError, r"min_points: "),
    ("dbscan-nan", rvloss.dbscan, [with_nan(P), 0.5, 5], {}, ValueError, r"points: non-finite"),
    ("dbscan-list", rvloss.dbscan, [[[0, 0, 0]], 0.5, 5], {}, TypeError, r"points: "),
    (
        "metrics-convention",
        rvloss.metrics.evaluate,
        [P, F, F, C],
        {"convention": "av2"},
        ValueError,
        r"convention: expected 'official' or 'opensceneflow', got 'av2'",
    ),
    ("metrics-class", rvloss.metrics.evaluate, [P, F, F, C + 30], {}, ValueError, r"classes: "),
    (
        "metrics-dtypes",
        rvloss.metrics.evaluate,
        [P, F.astype(np.float32), F, C],
        {},
        TypeError,
        r"flow, gt: must share one dtype",
    ),
    ("metrics-rows", rvloss.metrics.evaluate, [P, F[:5], F, C], {}, ValueError, r"flow: has 5"),
    (
        "metrics-nan",
        rvloss.metrics.evaluate,
        [P, F, with_nan(F), C],
        {},
        ValueError,
        r"gt: non-finite",
    ),
    (
        "metrics-valid",
        rvloss.metrics.evaluate,
        [P, F, F, C],
        {"valid": C[:3] > 0},
        ValueError,
        r"valid: ",
    ),
    (
        "metrics-valid-float",
        rvloss.metrics.evaluate,
        [P, F, F, C],
        {"valid": F[:, 0]},
        TypeError,
        r"valid: expected integer labels",
    ),
]


@pytest.mark.parametrize("name,fn,args,kwargs,error,pattern", CASES, ids=[c[0] for c in CASES])
def test_bad_input_raises_named_error(name, fn, args, kwargs, error, pattern):
    with pytest.raises(error, match="^" + pattern):
        fn(*args, **kwargs)


def test_workspace_and_accumulator_raise_the_same_errors():
    ws = rvloss.Workspace()
    with pytest.raises(ValueError, match="^k: "):
        ws.compute(P, Q, F, C, C, k=0)
    with pytest.raises(TypeError, match="^P1: must have P0's dtype"):
        ws.refine(P, Q.astype(np.float32), F, C)
    with pytest.raises(ValueError, match="^convention: "):
        rvloss.metrics.Accumulator("av3")
    acc = rvloss.metrics.Accumulator()
    with pytest.raises(ValueError, match="^classes: "):
        acc.add(P, F, F, C - 5)
    assert acc.frames == 0


def test_tensor_requiring_grad_is_read_like_its_detached_values():
    torch = pytest.importorskip("torch")
    f0 = torch.zeros(300, 3, dtype=torch.float64, requires_grad=True)
    assert rvloss.compute(P, Q, f0, C, C).loss == rvloss.compute(P, Q, F, C, C).loss


ODD_VALUES = [
    None,
    0,
    1.5,
    "x",
    [],
    [[0.0, 0.0, 0.0]],
    (1, 2, 3),
    {},
    object(),
    b"abc",
    np.float64(1.0),
    np.zeros(0),
    np.zeros((0, 3)),
    np.zeros((2, 3), np.float32),
    np.full((4, 3), np.nan),
    np.zeros((3, 3, 3)),
    np.zeros(3, np.int8),
    np.array(["a", "b"]),
    np.zeros((5, 3))[::2],
    np.zeros(5, bool),
    np.ones((2, 3)) * 1e300,
]


def test_nothing_but_type_and_value_errors_escape():
    """Every argument of every function replaced by odd values: only TypeError/ValueError."""
    calls = [
        (rvloss.compute, [P, Q, F, C, C]),
        (rvloss.refine, [P, Q, F, C]),
        (rvloss.hdbscan, [P]),
        (rvloss.dbscan, [P, 0.5, 5]),
        (rvloss.metrics.evaluate, [P, F, F, C]),
        (rvloss.Workspace().compute, [P, Q, F, C, C]),
    ]
    for fn, base in calls:
        for position, value in itertools.product(range(len(base)), ODD_VALUES):
            args = list(base)
            args[position] = value
            try:
                fn(*args)
            except (TypeError, ValueError):
                pass


# ------------------------------------------------------------------ options and arrays from numpy


def test_numpy_bool_is_a_bool_option():
    a = rvloss.compute(P, Q, F, C, C, bidirectional=np.bool_(False))
    b = rvloss.compute(P, Q, F, C, C, bidirectional=False)
    assert a.loss == b.loss and a.nn.shape == (0,)
    with pytest.raises(TypeError, match="^k: expected an int, got numpy.bool_"):
        rvloss.compute(P, Q, F, C, C, k=np.bool_(True))


@pytest.mark.parametrize(
    "options,error,pattern",
    [
        ({"voting_step": 10**400}, ValueError, r"voting_step: expected a float, got int \("),
        ({"rigid_weight": -(10**400)}, ValueError, r"rigid_weight: expected a float"),
        ({"k": 10**400}, ValueError, r"k: must fit in a 32-bit int, got 1000000000000000000"),
        ({"max_votes": 2**64}, ValueError, r"max_votes: must be a non-negative 64-bit int"),
        (
            {"voting_step": np.array([0.1, 0.2])},
            TypeError,
            r"voting_step: expected a float, got numpy.ndarray of shape \(2,\)",
        ),
        (
            {"voting_step": np.array([0.1])},
            TypeError,
            r"voting_step: expected a float, got numpy.ndarray of shape \(1,\)",
        ),
        ({"k": np.array([3])}, TypeError, r"k: expected an int, got numpy.ndarray"),
        ({"bidirectional": np.array([True])}, TypeError, r"bidirectional: expected a bool"),
        (
            {"selection": np.array(["votes"])},
            TypeError,
            r"selection: expected votes or consistency",
        ),
    ],
)
def test_odd_option_values_raise_errors_naming_the_option(options, error, pattern):
    with pytest.raises(error, match="^" + pattern) as e:
        rvloss.compute(P, Q, F, C, C, **options)
    assert e.value.argument == next(iter(options))


def test_zero_dimensional_arrays_are_scalars():
    a = rvloss.compute(P, Q, F, C, C, voting_step=np.array(0.02), k=np.int64(4))
    assert a.loss == rvloss.compute(P, Q, F, C, C, voting_step=0.02, k=4).loss


def test_big_endian_and_structured_views_are_read_like_native_arrays():
    want = rvloss.compute(P, Q, F, C, C)
    rec = np.zeros(300, dtype=[("xyz", "f8", 3), ("i", "i4")])
    rec["xyz"] = P
    rec["i"] = C
    for args in (
        [P.astype(">f8"), Q.astype(">f8"), F.astype(">f8"), C.astype(">i4"), C.astype(">i8")],
        [rec["xyz"], Q, F, rec["i"], C],
    ):
        got = rvloss.compute(*args)
        assert got.loss == want.loss
        assert np.array_equal(got.grad, want.grad) and np.array_equal(got.rigid1, want.rigid1)


def test_object_and_string_arrays_are_refused_by_name():
    with pytest.raises(TypeError, match="^P0: expected a numeric array, got dtype object"):
        rvloss.compute(P.astype(object), Q, F, C, C)
    with pytest.raises(TypeError, match="^c1: expected a numeric array, got dtype <U"):
        rvloss.compute(P, Q, F, C, C.astype(str))
    with pytest.raises(TypeError, match="^P1: expected a numeric array"):
        rvloss.compute(P, np.zeros(300, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")]), F, C, C)


def test_meta_tensors_are_refused_by_name():
    torch = pytest.importorskip("torch")
    with pytest.raises(TypeError, match="^F0: got a torch.Tensor on the meta device"):
        rvloss.compute(P, Q, torch.zeros(300, 3, dtype=torch.float64, device="meta"), C, C)


def test_errors_carry_the_argument_name():
    with pytest.raises(ValueError) as e:
        rvloss.compute(with_nan(P), Q, F, C, C)
    assert e.value.argument == "P0" and str(e.value).startswith("P0: ")
    with pytest.raises(TypeError) as e:
        rvloss.compute(P, Q, F, C, C.astype(float))
    assert e.value.argument == "c1"
