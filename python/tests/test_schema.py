"""The options schema of the core (rvloss.options_schema): every face exposes every option with
the schema's default and the schema's checks; the loss terms and their gradient come from the
core and equal today's numpy/torch derivation to the bit."""

from __future__ import annotations

import dataclasses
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


def test_scene_schema_presets_and_the_python_face():
    from rvloss.datasets import synthetic

    plain = {o["name"]: o["default"] for o in rvloss.options_schema("scene")}
    drive = {o["name"]: o["default"] for o in rvloss.options_schema("scene", preset="drive")}
    assert plain["ego_speed"] == 0.0 and plain["keep_ground"] is False and plain["beams"] == 64
    assert drive["ego_speed"] == 8.0 and drive["keep_ground"] is True and drive["arcs"] is True
    # SceneSpec has every scene option with the 'drive' default, then the writer's fields.
    fields = {f.name: f.default for f in dataclasses.fields(synthetic.SceneSpec)}
    assert {k: fields[k] for k in drive} == drive
    assert set(fields) - set(drive) == {
        "frames", "predicted_noise", "predicted_speed_error", "ground_truth", "eval_mask"
    }  # fmt: skip
    # Every option reaches the simulator: one changed option changes the sweeps.
    small = {"beams": 8, "azimuth_steps": 120, "frames": 2}
    base = synthetic.scene_frames(synthetic.SceneSpec(**small))
    for name, value in (("seed", 5), ("ego_speed", 3.0), ("max_range", 30.0), ("map_x", 0.0)):
        other = synthetic.scene_frames(synthetic.SceneSpec(**small, **{name: value}))
        changed = any(
            not np.array_equal(a[k], b[k]) for a, b in zip(base, other) for k in ("lidar", "pose")
        )
        assert changed, name
    with pytest.raises(ValueError, match="^beams: must be >= 1, got 0") as e:
        synthetic.scene_frames(synthetic.SceneSpec(beams=0))
    assert e.value.argument == "beams"
    with pytest.raises(ValueError, match="^frames: must be >= 1") as e:
        synthetic.scene_frames(synthetic.SceneSpec(frames=0))
    assert e.value.argument == "frames"
    with pytest.raises(TypeError, match="unexpected keyword argument 'turn_rate'"):
        rvloss.check_options("scene", turn_rate=0.6)
    with pytest.raises(ValueError, match="^preset: "):
        rvloss.options_schema("scene", preset="fast")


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
    assert r.timings["se2"] > 0  # the key set: test_compute.py
    out = rvloss.refine(P0, P1, F0, c0)
    rigid, free = out
    assert len(out) == 2 and out[0] is out.rigid and out[-1] is out.free
    assert np.array_equal(rigid, out.rigid) and np.array_equal(free, out.free)
    assert out.timings["total"] > 0 and out.timings["nn_queries"] > 0
    w = rvloss.Workspace().refine(P0, P1, F0, c0)
    assert np.array_equal(w.rigid, rigid) and w.timings["total"] > 0


# A non-default allowed value of every HDBSCAN option, and one out of its range.
HDB_OTHER = {
    "min_cluster_size": (30, 1),
    "min_samples": (5, 0),
    "cluster_selection_epsilon": (0.5, -1.0),
    "alpha": (1.1, 0.0),
    "cluster_selection_method": ("leaf", "best"),
    "allow_single_cluster": (True, None),
    "num_threads": (2, -1),
}

#: The schema options that are not flags of the dataset tools: changing this list is a decision.
NOT_FLAGS = {"num_threads", "bidirectional", "rigid_weight", "free_weight"}


def _cli_rows(command: str) -> list[tuple[str, dict]]:
    """(kind, row) of every schema option that ``command`` of the dataset tools reads."""
    from rvloss.datasets import commands

    rows = [
        ("hdbscan", r) for r in rvloss.options_schema("hdbscan", preset=commands.CLUSTER_PRESET)
    ]
    if command == "refine":
        rows += [("compute", r) for r in SCHEMA]
    return rows


def _subparser(command: str):
    import argparse

    from rvloss.datasets import cli

    sub = next(a for a in cli.parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[command]


def _argv(command: str, *flags: str) -> list[str]:
    return [command, "DATA", *(["--flow-key", "flow"] if command == "refine" else []), *flags]


def _cli_text(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def test_hdbscan_other_lists_every_option():
    assert set(HDB_OTHER) == {o["name"] for o in rvloss.options_schema("hdbscan")}
    for name, (good, bad) in HDB_OTHER.items():
        assert rvloss.check_options("hdbscan", **{name: good})[name] == good
        if bad is not None:
            with pytest.raises((ValueError, TypeError), match=f"^{name}: "):
                rvloss.check_options("hdbscan", **{name: bad})


@pytest.mark.parametrize("command", ["cluster", "refine"])
def test_dataset_cli_flags_are_the_schema_rows_with_their_defaults(command):
    """Every schema option the command reads is a flag ``--name-with-dashes`` with the schema's
    default (the opensceneflow preset for HDBSCAN) and doc, but for NOT_FLAGS; and the
    parser's option flags are exactly these and the command's own."""
    from rvloss.datasets import cli

    assert set(cli.NOT_FLAGS) == NOT_FLAGS
    p = _subparser(command)
    actions = {a.dest: a for a in p._actions}
    args = vars(p.parse_args(_argv(command)[1:]))
    rows = _cli_rows(command)
    for _, row in rows:
        name = row["name"]
        if name in NOT_FLAGS:
            assert name not in actions
            continue
        a = actions[name]
        assert "--" + name.replace("_", "-") in a.option_strings
        assert args[name] == row["default"], name
        assert row["doc"] in a.help.replace("%%", "%")
    own = {"help", "data_dir", "scenes", "workers", "ray", "threads", "quiet", "overwrite"}
    own |= {"flow_key", "cluster_key"} if command == "refine" else set()
    assert set(actions) == own | {r["name"] for _, r in rows} - NOT_FLAGS
    if command == "refine":
        assert actions["voting_step"].option_strings == ["--voting-step", "--step"]


@pytest.mark.parametrize("command", ["cluster", "refine"])
def test_dataset_cli_values_are_checked_as_the_api_checks_them(command, capsys):
    """A value given on the command line reaches the options as given; one out of range exits
    2 with rvloss.check_options' message, naming the option."""
    from rvloss.datasets import cli

    other = {("hdbscan", n): v for n, v in HDB_OTHER.items()}
    if command == "refine":
        other |= {("compute", n): v for n, v in OTHER.items()}
    for (kind, name), (good, bad) in other.items():
        if name in NOT_FLAGS:
            continue
        flag = "--" + name.replace("_", "-")
        if isinstance(good, bool):
            given = [flag if good else "--no-" + flag[2:]]
        else:
            given = [flag, _cli_text(good)]
        args = cli.parser().parse_args(_argv(command, *given))
        assert getattr(args, name) == good, name
        assert cli._options(args)[name] == good
        if bad is None:
            continue
        with pytest.raises((ValueError, TypeError)) as e:
            rvloss.check_options(kind, **{name: bad})
        with pytest.raises(SystemExit) as exit_:
            cli.parser().parse_args(_argv(command, flag, _cli_text(bad)))
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert f"argument {flag}" in err and f": {e.value}\n" in err, name
    with pytest.raises(SystemExit):
        cli.parser().parse_args(_argv(command, "--threads", "-1"))
    assert "argument --threads: num_threads: must be >= 0, got -1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.parser().parse_args(_argv(command, "--min-cluster-size", "2.5"))
    assert "min_cluster_size: expected an integer, got '2.5'" in capsys.readouterr().err
    assert cli.parser().parse_args(_argv(command, "--min-samples", "none")).min_samples is None


def test_a_new_schema_row_is_a_flag_of_the_dataset_cli(monkeypatch):
    """The parser is built from the schema: a row added to it is a flag, with its default."""
    from rvloss.datasets import cli

    schema = rvloss.options_schema

    def with_new_row(kind="compute", *, preset=None):
        rows = schema(kind, preset=preset)
        new = {**rows[1], "name": f"new_{kind}_option", "default": 7, "doc": "A new option."}
        return (*rows, new)

    monkeypatch.setattr(rvloss, "options_schema", with_new_row)
    r = vars(cli.parser().parse_args(_argv("refine")))
    assert r["new_compute_option"] == 7 and r["new_hdbscan_option"] == 7
    c = vars(cli.parser().parse_args(_argv("cluster")))
    assert c["new_hdbscan_option"] == 7 and "new_compute_option" not in c


def test_dataset_commands_take_the_schema_defaults():
    """What ``cluster`` and ``refine`` pass to rvloss when an option is not given: the
    schema's defaults (HDBSCAN: the opensceneflow preset), num_threads from ``threads``."""
    from rvloss.datasets import commands

    osf = rvloss.check_options("hdbscan", preset="opensceneflow")
    assert commands.cluster_params({}) == {k: v for k, v in osf.items() if k != "num_threads"}
    assert commands.cluster_params({"alpha": 1.1, "threads": 3})["alpha"] == 1.1
    want = {k: v for k, v in DEFAULTS.items() if k not in commands.LOSS_ONLY}
    assert commands.refine_params({}) == want
    assert commands.refine_params({"threads": 2, "k": 4}) == {**want, "num_threads": 2, "k": 4}
    with pytest.raises(ValueError, match="^k: must be >= 1"):
        commands.refine_params({"k": 0})
    prov = commands.make("refine", {"flow_key": "flow"}).provenance()
    assert {k: prov[k] for k in want if k != "num_threads"} == {
        k: v for k, v in want.items() if k != "num_threads"
    }
    assert "num_threads" not in prov and prov["min_cluster_size"] == 20


def test_hdbscan_class_has_every_option_with_the_schema_default():
    params = inspect.signature(rvloss.HDBSCAN).parameters
    schema = rvloss.options_schema("hdbscan")
    assert list(params) == [o["name"] for o in schema]
    for o in schema:
        assert params[o["name"]].default == o["default"], o["name"]
    assert rvloss.HDBSCAN().get_params() == rvloss.check_options("hdbscan")
    P = make_pair(300, 2)[0]
    for name, (good, bad) in HDB_OTHER.items():
        m = rvloss.HDBSCAN(**{name: good})
        assert m.get_params()[name] == good
        assert np.array_equal(m.fit_predict(P), rvloss.hdbscan(P, **{name: good}))
        if bad is not None:
            with pytest.raises((ValueError, TypeError), match=f"^{name}: "):
                rvloss.HDBSCAN(**{name: bad}).fit(P)


@pytest.mark.parametrize("face", ["compute", "Workspace.compute"])
def test_inputs_written_during_a_call_never_give_a_silent_nan(face):
    """A cloud written to by another thread while a call reads it (the GIL is released) gives
    either a finite result or a ValueError naming the inputs, never a NaN loss."""
    import threading
    import time

    P0, P1, F0, c0, c1 = make_pair(30000, 11)
    ws = rvloss.Workspace()
    fn = rvloss.compute if face == "compute" else ws.compute
    start = time.perf_counter()
    ref = fn(P0, P1, F0, c0, c1, num_threads=1)
    took = time.perf_counter() - start
    outcomes = set()
    for trial in [t % 4 for t in range(20)]:  # until a write lands mid-call (bounded)
        if "P0, P1, F0" in outcomes:
            break
        for victim in (P0, P1, F0):
            a = victim.copy()
            args = [a if v is victim else v for v in (P0, P1, F0)]
            go = threading.Event()

            def write(a=a, delay=took * trial / 4, go=go):
                go.wait()
                time.sleep(delay)
                a[:] = np.nan

            t = threading.Thread(target=write)
            t.start()
            go.set()
            try:
                r = fn(*args, c0, c1, num_threads=1)
                assert np.isfinite(r.loss) and np.isfinite(r.grad).all()
                outcomes.add("finite")
            except ValueError as e:
                assert e.argument in ("P0", "P1", "F0", "P0, P1, F0"), str(e)
                outcomes.add(e.argument)
            finally:
                t.join()
    assert "P0, P1, F0" in outcomes  # the writes landed during calls: the case is exercised
    assert np.isfinite(fn(P0, P1, F0, c0, c1, num_threads=1).loss) and np.isfinite(ref.loss)
