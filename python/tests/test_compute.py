"""rvloss.compute, rvloss.refine and rvloss.Workspace: bit-identical to the C++ (rvloss_dump),
parity with the numpy reference, layouts, ownership, threads and the GIL."""

import sys
import threading
import time

import numpy as np
import pytest
import rvloss
from conftest import REPO, load_pair
from rvloss import _core

OUTPUTS = ("grad", "rigid0", "free0", "flow1", "rigid1", "free1")

# (name, scene size, seed, dtype, options as keywords, the same options as rvloss_dump flags)
CASES = [
    ("double", 20000, 3, np.float64, {}, []),
    ("float", 20000, 4, np.float32, {}, ["--float"]),
    (
        "forward-k3",
        10000,
        5,
        np.float64,
        {"k": 3, "voting_step": 0.05, "bidirectional": False},
        ["--k", "3", "--step", "0.05", "--no-bidirectional"],
    ),
    (
        "consistency-se2",
        20000,
        6,
        np.float64,
        {"selection": "consistency", "rigid_model": "se2"},
        ["--selection", "consistency", "--rigid-model", "se2"],
    ),
]


def dumped(tools, indir, outdir, flags):
    tools.run("rvloss_dump", "compute", indir, outdir, *flags)
    out = {n: np.load(outdir / f"{n}.npy") for n in (*OUTPUTS, "loss", "nn")}
    out["loss"] = float(out["loss"][0])
    return out


def assert_identical(result, expected):
    """Every output of `result` equals the C++ tool's, bit for bit (the tool writes float64)."""
    assert result.loss == expected["loss"]
    for name in OUTPUTS:
        got = getattr(result, name)
        assert got.shape == expected[name].shape, name
        assert np.array_equal(got.astype(np.float64), expected[name]), name
    assert result.nn.dtype == np.int32
    assert np.array_equal(result.nn, expected["nn"].reshape(-1))


@pytest.mark.parametrize("name,n,seed,dtype,options,flags", CASES, ids=[c[0] for c in CASES])
def test_compute_bit_identical_to_cpp(
    tools, synthetic, tmp_path, name, n, seed, dtype, options, flags
):
    indir = synthetic(n, seed)
    expected = dumped(tools, indir, tmp_path, flags)
    P0, P1, F0, c0, c1 = load_pair(indir, dtype)
    result = rvloss.compute(P0, P1, F0, c0, c1, **options)
    assert result.grad.dtype == dtype
    assert_identical(result, expected)
    assert_identical(rvloss.Workspace().compute(P0, P1, F0, c0, c1, **options), expected)


def test_compute_bit_identical_on_av2(tools, av2_pair, tmp_path):
    expected = dumped(tools, av2_pair, tmp_path, [])
    assert_identical(rvloss.compute(*load_pair(av2_pair)), expected)


@pytest.mark.parametrize(
    "dtype,flags,options",
    [
        (np.float64, [], {}),
        (np.float32, ["--float"], {}),
        (np.float64, ["--selection", "consistency"], {"selection": "consistency"}),
        (np.float32, ["--float", "--rigid-model", "se2"], {"rigid_model": "se2"}),
    ],
)
def test_refine_bit_identical_to_cpp(tools, synthetic, tmp_path, dtype, flags, options):
    indir = synthetic(20000, 3)
    tools.run("rvloss_dump", "refine", indir, tmp_path, "--k", "5", *flags)
    P0, P1, F0, c0, _ = load_pair(indir, dtype)
    rigid, free = rvloss.refine(P0, P1, F0, c0, k=5, **options)
    assert rigid.dtype == free.dtype == dtype
    assert np.array_equal(rigid.astype(np.float64), np.load(tmp_path / "rigid.npy"))
    assert np.array_equal(free.astype(np.float64), np.load(tmp_path / "free.npy"))
    ws_rigid, ws_free = rvloss.Workspace().refine(P0, P1, F0, c0, k=5, **options)
    assert np.array_equal(ws_rigid, rigid) and np.array_equal(ws_free, free)


def test_refine_bit_identical_on_av2(tools, av2_pair, tmp_path):
    tools.run("rvloss_dump", "refine", av2_pair, tmp_path)
    P0, P1, F0, c0, _ = load_pair(av2_pair)
    rigid, free = rvloss.refine(P0, P1, F0, c0)
    assert np.array_equal(rigid, np.load(tmp_path / "rigid.npy"))
    assert np.array_equal(free, np.load(tmp_path / "free.npy"))


def reference():
    sys.path.insert(0, str(REPO / "tests" / "parity"))
    import reference as ref

    return ref


def test_compute_matches_numpy_reference(synthetic):
    P0, P1, F0, c0, c1 = load_pair(synthetic(4000, 7))
    want = reference().compute(P0, P1, F0, c0, c1)
    got = rvloss.compute(P0, P1, F0, c0, c1)
    for name in OUTPUTS:
        np.testing.assert_allclose(getattr(got, name), want[name], rtol=0, atol=1e-9, err_msg=name)
    assert got.loss == pytest.approx(want["loss"], rel=1e-9)


def test_refine_matches_numpy_reference(synthetic):
    P0, P1, F0, c0, _ = load_pair(synthetic(4000, 8))
    want_rigid, want_free = reference().runoff(P0, P1, F0, c0, step=0.02, k=4)
    rigid, free = rvloss.refine(P0, P1, F0, c0, voting_step=0.02, k=4)
    np.testing.assert_allclose(rigid, want_rigid, rtol=0, atol=1e-9)
    np.testing.assert_allclose(free, want_free, rtol=0, atol=1e-9)


def same_result(a, b):
    return a.loss == b.loss and all(
        np.array_equal(getattr(a, n), getattr(b, n)) for n in (*OUTPUTS, "nn")
    )


def test_layouts_and_dlpack_inputs_give_the_same_result(synthetic):
    P0, P1, F0, c0, c1 = load_pair(synthetic(5000, 3))
    base = rvloss.compute(P0, P1, F0, c0, c1)
    fortran = [np.asfortranarray(a) for a in (P0, P1, F0)]
    assert same_result(rvloss.compute(*fortran, c0, c1), base)
    wide = [np.hstack([a, np.ones((len(a), 2))]) for a in (P0, P1, F0)]  # strided (N, 3) views
    assert same_result(rvloss.compute(*(w[:, :3] for w in wide), c0, c1), base)
    assert same_result(rvloss.compute(P0, P1, F0, c0.astype(np.int64), c1.astype(np.int16)), base)
    read_only = [a.copy() for a in (P0, P1, F0, c0, c1)]
    for a in read_only:
        a.flags.writeable = False
    assert same_result(rvloss.compute(*read_only), base)

    class ArrayInterface:  # numpy's array protocol only (no buffer, no DLPack)
        def __init__(self, a):
            self.__array_interface__ = a.__array_interface__
            self.keep = a

    assert same_result(rvloss.compute(*(ArrayInterface(a) for a in (P0, P1, F0, c0, c1))), base)
    torch = pytest.importorskip("torch")
    tensors = [torch.from_numpy(a) for a in (P0, P1, F0, c0, c1)]
    assert same_result(rvloss.compute(*tensors), base)


def test_thread_count_does_not_change_results(synthetic):
    pair = load_pair(synthetic(5000, 3))
    assert same_result(rvloss.compute(*pair, num_threads=1), rvloss.compute(*pair, num_threads=2))


def test_contiguous_inputs_are_not_copied_and_strided_ones_are(synthetic):
    P0, P1, F0, c0, c1 = load_pair(synthetic(5000, 3))
    before = _core._input_copies()
    rvloss.compute(P0, P1, F0, c0, c1)
    rvloss.compute(*(np.asfortranarray(a) for a in (P0, P1, F0)), c0, c1)
    rvloss.refine(P0, P1, F0, c0)
    rvloss.Workspace().compute(P0, P1, F0, c0, c1)
    assert _core._input_copies() == before  # C and F order, int32 labels: read in place
    rvloss.compute(P0[::1, :], P1, np.hstack([F0, F0])[:, ::2], c0, c1)
    assert _core._input_copies() == before + 1  # only the strided f0
    rvloss.compute(P0, P1, F0, c0.astype(np.int64), c1)
    assert _core._input_copies() == before + 2  # labels of another dtype are converted once


def test_outputs_own_their_buffers(synthetic):
    P0, P1, F0, c0, c1 = load_pair(synthetic(5000, 3))
    ws = rvloss.Workspace()
    first = ws.compute(P0, P1, F0, c0, c1)
    kept = {n: getattr(first, n).copy() for n in (*OUTPUTS, "nn")}
    second = ws.compute(P0[:3000], P1, F0[:3000], c0[:3000], c1, k=3)  # reuses the storage
    for name, value in kept.items():
        assert np.array_equal(getattr(first, name), value), name
        assert not np.shares_memory(getattr(first, name), getattr(second, name)), name
        assert not np.shares_memory(getattr(first, name), P0)
    grad = first.grad
    del first
    assert np.array_equal(grad, kept["grad"])  # the array keeps its C++ buffer alive
    empty = rvloss.compute(P0, P1, F0, c0, c1, bidirectional=False)
    assert empty.flow1.shape == (0, 3) and empty.nn.shape == (0,)


def test_workspace_matches_compute_across_sizes_and_dtypes(synthetic):
    ws = rvloss.Workspace()
    for n, seed, dtype in [(5000, 3, np.float64), (2000, 9, np.float32), (8000, 10, np.float64)]:
        pair = load_pair(synthetic(n, seed), dtype)
        assert same_result(ws.compute(*pair), rvloss.compute(*pair))
        rigid, free = ws.refine(*pair[:4])
        want = rvloss.refine(*pair[:4])
        assert np.array_equal(rigid, want[0]) and np.array_equal(free, want[1])
    with pytest.raises(ValueError):
        ws.compute(*pair, k=0)
    assert same_result(ws.compute(*pair), rvloss.compute(*pair))  # usable after an error


@pytest.mark.parametrize("shared_workspace", [False, True])
def test_two_threads_at_once_give_the_sequential_results(synthetic, shared_workspace):
    pairs = [load_pair(synthetic(5000, 3)), load_pair(synthetic(8000, 11), np.float32)]
    sequential = [rvloss.compute(*p) for p in pairs]
    ws = rvloss.Workspace()
    call = ws.compute if shared_workspace else rvloss.compute
    results = [[None] * 3 for _ in pairs]
    start = threading.Barrier(len(pairs))

    def work(i):
        start.wait()
        for r in range(3):
            results[i][r] = call(*pairs[i])

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(pairs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i, want in enumerate(sequential):
        assert all(same_result(r, want) for r in results[i])


def test_compute_releases_the_gil(synthetic):
    pair = load_pair(synthetic(20000, 3))
    ticks = 0
    worker = threading.Thread(target=lambda: rvloss.compute(*pair, num_threads=1))
    worker.start()
    while worker.is_alive():  # runs only while the worker's C++ call has let go of the GIL
        ticks += 1
        time.sleep(0.001)
    worker.join()
    assert ticks >= 10


def test_result_fields_and_timings(synthetic):
    P0, P1, F0, c0, c1 = load_pair(synthetic(5000, 3))
    r = rvloss.compute(P0, P1, F0, c0, c1)
    assert isinstance(r, rvloss.Result) and isinstance(r.loss, float)
    assert r.grad.shape == r.rigid0.shape == r.free0.shape == P0.shape
    assert r.flow1.shape == r.rigid1.shape == r.free1.shape == P1.shape
    assert set(r.timings) == {
        "trees",
        "stage1",
        "vote1",
        "stage2",
        "free",
        "se2",
        "backward_nn",
        "loss",
        "total",
        "nn_queries",
    }
    assert set(r.terms) == {"rigid0", "free0", "rigid1", "free1"}
    assert r.timings["total"] > 0 and r.timings["nn_queries"] > 0
    assert repr(r).startswith("Result(loss=") and f"L0={len(P0)}," in repr(r)
    assert np.array_equal(r.flow1, -F0[r.nn])
