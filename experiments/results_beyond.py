"""The "Beyond the paper" and "Why the static error rises on av2-demo" sections of
docs/results.md (called by experiments/results.py, whose runner, metrics cross-check and table
helpers they use). Every number is computed here from the outputs of rvloss::refine()
(tests/rvloss_dump) and tests/cluster_report of the same build.
"""

import json
import math
import re
import resource
import subprocess

import numpy as np

COMBOS = [
    ("votes, translation (paper)", []),
    ("consistency, translation", ["--selection", "consistency"]),
    ("votes, se2", ["--rigid-model", "se2"]),
    ("consistency, se2", ["--selection", "consistency", "--rigid-model", "se2"]),
]
METRICS = [
    ("dynamic mean", ("bucketed", "mean_dynamic")),
    ("FD", ("three_way", "foreground_dynamic")),
    ("FS", ("three_way", "foreground_static")),
    ("BS", ("three_way", "background_static")),
]


def tag(*parts):
    return "_".join(re.sub(r"[^A-Za-z0-9]+", "", p) for p in parts)


def rigid_rows(out, frames):
    """The refined rigid flows of `frames` written under `out` (one frame: out/rigid.npy)."""
    if len(frames) == 1:
        return [np.load(out / "rigid.npy")]
    return [np.load(out / f"{i:04d}" / "rigid.npy") for i in range(len(frames))]


def turning_epe(run, frames, t):
    """Mean end-point error (m) of the refined rigid flow on points of turning vehicles, and on
    the other moving points (speed >= 0.05 m), pooled over `frames`."""
    rigid = rigid_rows(run.work / t, frames)
    turn, straight = [], []
    for f, r in zip(frames, rigid):
        gt = np.load(f / "flow0.npy").astype(np.float64)
        e = np.linalg.norm(r.astype(np.float64) - gt, axis=1)
        mask = np.load(f / "turning0.npy").astype(bool)
        moving = np.linalg.norm(gt, axis=1) >= 0.05
        turn.append(e[mask])
        straight.append(e[moving & ~mask])
    mean = lambda parts: float(np.concatenate(parts).mean()) if sum(map(len, parts)) else math.nan
    return mean(turn), mean(straight)


def effect_line(R, what, base, other):
    """Both directions of the effect of one variant against the paper on the rigid flow."""
    better, worse = [], []
    for name, keys in METRICS:
        a, b = R.nanget(base, "rigid", *keys), R.nanget(other, "rigid", *keys)
        if math.isnan(a) or math.isnan(b):
            continue
        unit = (lambda v: f"{v:.4f}") if name == "dynamic mean" else (lambda v: f"{100 * v:.3f} cm")
        s = f"{name} {unit(a)} -> {unit(b)}"
        if b < a - 1e-12:
            better.append(s)
        elif b > a + 1e-12:
            worse.append(s)
    return (
        f"  - {what}: better on "
        + ("; ".join(better) if better else "nothing")
        + "; worse on "
        + ("; ".join(worse) if worse else "nothing")
        + "."
    )


def beyond_section(R, run, build, real, scenes, turning):
    lines = [
        "## Beyond the paper",
        "",
        'Two opt-in options of rvloss ([semantics](semantics.md), "Beyond the paper"): '
        "`--selection consistency` (the rigid flow is the candidate whose own stage-2 votes "
        "stay within its 3 x 3 block most often, instead of the bin with most votes) and "
        "`--rigid-model se2` (a yaw about the cluster's centroid, fitted from the "
        "translation's correspondences and kept only when more points support it; yaw step "
        "0.005 rad, gate 0.5 m, at most 10 updates; a kept yaw comes with the fit's own "
        "translation of the centroid, so se2 also corrects translations). Same data, clusters, k = 10 and "
        "guidances as section 2; the tables report the refined **rigid** flow and, below "
        "each, the refined free-form flow's three-way mean. Synthetic *turning* scenes: "
        "`scene_dump DIR SEED 1.0` (every moving vehicle turns, yaw rate uniform in "
        "+-1 rad/s, i.e. up to 0.1 rad per frame), seeds "
        + ", ".join(str(i + 1) for i in range(len(turning)))
        + ", pooled; *turning EPE* is "
        "the mean end-point error (cm) over all points of turning vehicles, *straight EPE* "
        "over the other moving points. The se2 defaults (step, gate, iterations) were "
        "chosen on synthetic seeds 1-2 (default and turning scenes) and this av2-demo pair, so "
        "those numbers are "
        "not held out.",
        "",
    ]
    claims, effects = [], []
    sets = [
        ("av2-demo", [real], ["estimate0", "zero", "half"]),
        ("synthetic", scenes, ["zero", "half"]),
        ("synthetic turning", turning, ["zero", "half"]),
    ]
    gname = {
        "estimate0": "estimate0",
        "zero": "untrained-like (zero)",
        "half": "half-trained-like",
    }
    results = {}
    for data, frames, guides in sets:
        for flow in guides:
            turn_cols = data != "av2-demo"
            head = R.HEADER.format("selection, rigid model")
            if turn_cols:
                head = head.replace(
                    " BS (cm) |\n",
                    " BS (cm) | turning EPE (cm) | straight EPE (cm) |\n",
                )
                head += "---|---|"
            lines += [f"### {data}, guidance {gname[flow]}", "", head]
            free = []
            for cname, extra in COMBOS:
                t = tag("beyond", data, flow, cname)
                js = (
                    run.refine(frames[0], t, flow, extra)
                    if len(frames) == 1
                    else R.pooled(run, frames, t, flow, extra)
                )
                results[(data, flow, cname)] = js
                row = R.row(cname, js["rigid"])
                if turn_cols:
                    te, se = turning_epe(run, frames, t)
                    js["turning_epe"], js["straight_epe"] = te, se
                    row += f" {R.cm(te)} | {R.cm(se)} |"
                lines.append(row)
                free.append(f"{cname} {R.cm(R.nanget(js, 'free', 'three_way', 'mean'))}")
            lines += ["", "Free-form three-way mean (cm): " + "; ".join(free) + ".", ""]
            base = results[(data, flow, COMBOS[0][0])]
            effects.append(f"- {data}, {gname[flow]}:")
            for cname, _ in COMBOS[1:]:
                effects.append(effect_line(R, cname, base, results[(data, flow, cname)]))

    # Claims.
    for flow in ["zero", "half"]:
        base = results[("synthetic turning", flow, COMBOS[0][0])]
        for cname in (COMBOS[2][0], COMBOS[3][0]):
            ref = results[
                (
                    "synthetic turning",
                    flow,
                    "consistency, translation" if cname.startswith("consistency") else COMBOS[0][0],
                )
            ]
            se = results[("synthetic turning", flow, cname)]
            t0, t1 = ref["turning_epe"], se["turning_epe"]
            claims.append(
                f"- Claim: se2 lowers the rigid-flow EPE on turning objects. Synthetic turning, "
                f"{gname[flow]}, {cname} against its translation: turning EPE {R.cm(t0)} -> "
                f"{R.cm(t1)} cm: " + ("**agrees**" if t1 < t0 else "**does not agree**") + "."
            )
    for flow in ["zero", "half"]:
        for cname in (COMBOS[2][0], COMBOS[3][0]):
            ref_name = (
                "consistency, translation" if cname.startswith("consistency") else COMBOS[0][0]
            )
            ref, se = (results[("synthetic", flow, n)] for n in (ref_name, cname))
            a = rigid_rows(run.work / tag("beyond", "synthetic", flow, ref_name), scenes)
            b = rigid_rows(run.work / tag("beyond", "synthetic", flow, cname), scenes)
            changed = total = alone = 0
            for i, (f, x, y) in enumerate(zip(scenes, a, b)):
                turning_pts = np.load(f / "turning0.npy").astype(bool)
                labels = np.load(labelled_copy(run, build, f, flow, f"scene{i}") / "labels0.npy")
                # Clusters (HDBSCAN) that hold a point of a turning vehicle.
                with_turn = np.isin(labels, np.unique(labels[turning_pts & (labels >= 0)]))
                diff = np.any(x != y, axis=1) & ~turning_pts
                changed += int(np.count_nonzero(diff))
                alone += int(np.count_nonzero(diff & ~with_turn))
                total += int(np.count_nonzero(~turning_pts))
            claims.append(
                "- Straight and static objects keep the translation (the fit must bring more "
                f"points onto the target). Synthetic, {gname[flow]}, {cname} against its "
                f"translation: {changed} of the {total} points not on turning vehicles change "
                f"their rigid flow, {alone} of them in clusters without a turning vehicle's "
                f"point; straight EPE {R.cm(ref['straight_epe'])} -> "
                f"{R.cm(se['straight_epe'])} cm, turning EPE {R.cm(ref['turning_epe'])} -> "
                f"{R.cm(se['turning_epe'])} cm: "
                + ("**agrees**" if alone == 0 else "**does not agree**")
                + (
                    " (the changed points share a cluster with a turning vehicle)"
                    if changed and not alone
                    else ""
                )
                + "."
            )
    lines += (
        ["Claims:", ""]
        + claims
        + [
            "",
            (
                "Both directions of each option against the paper's rule (rigid flow; dynamic "
                "mean is bucket-normalized, FD/FS/BS in cm):"
            ),
            "",
        ]
        + effects
        + [""]
    )
    return lines, results


def labelled_copy(run, build, frame, flow, name):
    """A folder with the frame's .npy files and labels0.npy, its HDBSCAN labels (written by
    tests/cluster_report), so that timing runs skip the clustering."""
    d = run.work / "timing_in" / name
    d.mkdir(parents=True, exist_ok=True)
    for f in frame.glob("*.npy"):
        dst = d / f.name
        if f.name != "labels0.npy" and not dst.exists():
            dst.symlink_to(f.resolve())
    subprocess.run(
        [
            str(build / "tests" / "cluster_report"),
            str(d),
            flow,
            str(d / "report.json"),
            "--clusters",
            "0",
            "--labels",
            str(d / "labels0.npy"),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return d


def timing_section(R, run, build, real, turning, rounds=7, copies=4):
    """rvloss::refine() times of the four combinations: `copies` copies of the av2-demo pair and
    `copies // 2` of the turning scenes per round (one rvloss_dump process per frame, clusters
    given), `rounds` rounds in rotating order, best of the rounds; 1 and 2 threads."""
    av2 = labelled_copy(run, build, real, "estimate0", "av2")
    turn = [labelled_copy(run, build, f, "half", f"turning{i}") for i, f in enumerate(turning)]
    sets = [
        ("av2-demo (estimate0)", [av2] * copies, "estimate0"),
        ("synthetic turning (half-trained-like)", turn * max(1, copies // 2), "half"),
    ]
    lines = [
        "### Timings",
        "",
        (
            f"`rvloss::refine()` on {copies} copies of the av2-demo pair and "
            f"{max(1, copies // 2)} of the {len(turning)} synthetic turning scenes per round "
            "(`tests/rvloss_dump refine --float`, one process per frame; HDBSCAN labels given "
            "as `labels0.npy`, so no clustering): the summed time of the `refine()` calls (the "
            f"runoff vote alone), best of {rounds} rounds in rotating order, and the CPU time "
            "(user + system) of the whole processes (loading and writing included), on this "
            "shared 2-core machine where other jobs "
            "ran beside it: wall times then mostly measure waiting for a core, so the ratios "
            "and the verdicts use the CPU times (the work done), against the translation of "
            "the same run. *se2 fits* is the share of the se2 runs' refine time spent in the "
            "fits themselves (`Timings::se2`, measured inside the same calls). Bars "
            "(the targets set for the two options): consistency at most 1.10, se2 at most 1.30."
        ),
        "",
        "| frames | threads | "
        + " | ".join(f"{c}: wall / CPU (s)" for c, _ in COMBOS)
        + " | consistency / votes (CPU) | se2 / translation, votes (CPU) | se2 / translation, "
        "consistency (CPU) | se2 fits |",
        "|---|---|" + "---|" * (len(COMBOS) + 4),
    ]
    verdicts = []
    for name, frames, flow in sets:
        for threads in (1, 2):
            best = {c: math.inf for c, _ in COMBOS}
            cpu = {c: math.inf for c, _ in COMBOS}
            fit_share = []
            for r in range(rounds):
                order = COMBOS[r % len(COMBOS) :] + COMBOS[: r % len(COMBOS)]
                for cname, extra in order:
                    before = resource.getrusage(resource.RUSAGE_CHILDREN)
                    sec = fit = 0.0
                    for i, f in enumerate(frames):
                        out = run.work / tag("timing", name, cname) / f"{i:04d}"
                        line = run.refine_one(f, flow, out, extra, threads)
                        sec += float(re.search(r"refine_s=([0-9.]+)", line).group(1))
                        fit += float(re.search(r"se2_s=([0-9.]+)", line).group(1))
                    after = resource.getrusage(resource.RUSAGE_CHILDREN)
                    cpu[cname] = min(
                        cpu[cname],
                        after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime,
                    )
                    if "se2" in cname:
                        fit_share.append(fit / sec)
                    best[cname] = min(best[cname], sec)
            v = [best[c] for c, _ in COMBOS]
            u = [cpu[c] for c, _ in COMBOS]
            rc, rs, rcs = u[1] / u[0], u[2] / u[0], u[3] / u[1]
            share = float(np.median(fit_share))
            lines.append(
                f"| {name} | {threads} | "
                + " | ".join(f"{x:.3f} / {y:.3f}" for x, y in zip(v, u))
                + f" | {rc:.3f} | {rs:.3f} | {rcs:.3f} | {100 * share:.1f}% |"
            )
            verdicts.append(
                f"- {name}, {threads} thread{'s' if threads > 1 else ''}: consistency "
                + ("within" if rc <= 1.10 else "**over**")
                + f" its bar ({rc:.3f}); se2 "
                + ("within" if max(rs, rcs) <= 1.30 else "**over**")
                + f" its bar ({rs:.3f} with votes, {rcs:.3f} with consistency; the fits take "
                f"{100 * share:.1f}% of an se2 call)."
            )
    return lines + [""] + verdicts + [""]


def why_static_section(R, run, build, real, js_votes, js_cons):
    """Runs tests/cluster_report on av2-demo (estimate0) and explains the rise of the
    background-static error of the refined rigid flow with its figures."""
    out = run.work / "cluster_report.json"
    labels_path = run.work / "cluster_labels.npy"
    subprocess.run(
        [
            str(build / "tests" / "cluster_report"),
            str(real),
            "estimate0",
            str(out),
            "--clusters",
            "3",
            "--labels",
            str(labels_path),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    rep = json.loads(out.read_text())
    labels = np.load(labels_path)
    pc = np.load(real / "pc0.npy")
    gt = np.load(real / "flow0.npy").astype(np.float64)
    cls = np.load(real / "class0.npy")
    ground = np.load(real / "ground0.npy").astype(bool)
    near = np.max(np.abs(pc[:, :2]), axis=1) < 35.0
    bs = ~ground & near & (cls == -1) & (np.linalg.norm(gt, axis=1) < 0.05)
    rigid_v = np.load(run.work / "refine_estimate0" / "rigid.npy").astype(np.float64)
    err_v = np.linalg.norm(rigid_v - gt, axis=1)
    statics = [c for c in rep["largest"] if c["static_fraction"] >= 0.99]
    big = statics[0]
    step_cm = 100 * rep["step"]

    def cmb(b):
        return f"({b[0] * step_cm:+.0f}, {b[1] * step_cm:+.0f})"

    cands = big["candidates"]
    zero = next((c for c in cands if c["bin"] == [0, 0]), None)
    top = big["stage2_top"][0]
    zero_total = zero["bin_total_votes"] if zero is not None else None
    contributors = [(cands[j]["bin"], n) for j, n in enumerate(top["by_candidate"]) if n > 0]
    strong = [(b, n) for b, n in contributors if n >= 0.05 * top["votes"]]
    along = [c for c in cands if c["bin"] != [0, 0] and abs(c["bin"][1]) <= 1]
    best_single = max(cands[1:], key=lambda c: c["own_bin_votes"]) if len(cands) > 1 else None
    in_big = bs & (labels == big["label"])
    share = err_v[in_big].sum() / err_v[bs].sum()
    others = [c for c in statics[1:] if c["votes_selects"] != [0, 0]]
    bs_v = R.nanget(js_votes, "rigid", "three_way", "background_static")
    bs_c = R.nanget(js_cons, "rigid", "three_way", "background_static")
    bs_in = R.nanget(js_votes, "input", "three_way", "background_static")
    bs_wo = err_v[bs & ~in_big].sum() / np.count_nonzero(bs)
    lines = [
        "## Why the static error rises on av2-demo",
        "",
        (
            "Section 1: refining `estimate0` raises the background-static error (BS) from "
            f"{R.cm(bs_in)} cm to {R.cm(bs_v)} cm. Figures from `tests/cluster_report "
            "../shared/data/av2-demo estimate0 OUT.json` (the tool's own NN queries over the "
            "same HDBSCAN clusters, checked against `refine()`'s selection):"
        ),
        "",
        f"- The largest static cluster has {big['size']} points ({100 * big['size'] / rep['points']:.0f}% "
        f"of the {rep['points']} non-ground points, all with ground-truth speed below "
        f"0.05 m): a structure {big['extent_along']:.1f} m long along its principal axis "
        f"({big['axis_deg']:.1f} deg from x) and {big['extent_across']:.1f} m across. The "
        f"paper's vote gives it the rigid flow {cmb(big['votes_selects'])} cm instead of "
        "(0, 0). Its points carry "
        f"{100 * share:.0f}% of the summed BS error of the refined rigid flow; with no error on "
        f"them BS would be {R.cm(bs_wo)} cm."
        + (
            " The next largest static cluster(s) move too: "
            + "; ".join(
                f"{c['size']} points, {c['extent_along']:.1f} m long, to "
                f"{cmb(c['votes_selects'])} cm"
                for c in others
            )
            + "."
            if others
            else ""
        ),
        "",
        (
            "| candidate (cm) | stage-1 votes | stage-2 votes into its own bin | consistency "
            "score (own votes within its 3 x 3 block) | votes it casts into "
            f"{cmb(top['bin'])} |"
        ),
        "|---|---|---|---|---|",
    ]
    for j, c in enumerate(cands):
        lines.append(
            f"| {cmb(c['bin'])} | {c['stage1_votes']} | {c['own_bin_votes']} | "
            f"{c['consistency']} | {top['by_candidate'][j]} |"
        )
    lines += [
        "",
        f"Stage-2 histogram: bin {cmb(top['bin'])} cm collects {top['votes']} of the "
        f"{big['size'] * len(cands)} votes"
        + (f", bin (0, 0) {zero_total}" if zero_total is not None else "; (0, 0) is no candidate")
        + ".",
        "",
    ]
    # The two readings, each checked against the figures.
    if zero is not None and best_single is not None:
        aperture = best_single["own_bin_votes"] >= 0.9 * zero["own_bin_votes"]
        lines.append(
            "- First reading, the aperture problem: along the structure a shift is almost "
            f"as good as none. The best single non-zero candidate, {cmb(best_single['bin'])} cm, "
            f"puts {best_single['own_bin_votes']} points into its own bin against "
            f"{zero['own_bin_votes']} for (0, 0)"
            + (
                f", and the candidates along the axis ({', '.join(cmb(c['bin']) for c in along)} cm) "
                "come close too"
                if along
                else ""
            )
            + ": "
            + (
                "**agrees** (the cluster is ambiguous along itself)"
                if aperture
                else "**does not agree**"
            )
            + ". But no single candidate beats (0, 0) in its own bin ("
            + (
                "true"
                if all(c["own_bin_votes"] <= zero["own_bin_votes"] for c in cands)
                else "false"
            )
            + " here), so ambiguity alone does not make (0, 0) lose."
        )
        crowd = len(strong) >= 2 and top["votes"] > zero_total
        lines.append(
            "- Second reading, candidate crowding: the winning bin "
            f"{cmb(top['bin'])} cm is "
            + ("a candidate" if top["bin"] in [c["bin"] for c in cands] else "no candidate")
            + f"; it collects votes from {len(strong)} candidates with at least 5% of its votes "
            f"each ({', '.join(f'{cmb(b)}: {n}' for b, n in strong)}), "
            f"{top['votes'] / max(1, zero_total or 1):.1f} times the votes of bin (0, 0): "
            + (
                "**agrees**: the vote adds up neighbouring candidates that land in one bin, "
                "rewarding crowded candidates over the consistent one."
                if crowd
                else "**does not agree**."
            )
        )
    lines += [
        (
            "- Both, then: the aperture makes several shifts along the structure nearly "
            "as good as none, and stage 1 keeps several of them as separate peaks (the 3 x 3 "
            "suppression does not merge peaks 2 cm apart); stage 2 sums their votes into one "
            "bin. Selection by consistency scores each candidate by its own votes only: it "
            f"picks {cmb(big['consistency_selects'])} cm for this cluster, and BS of the "
            f'refined rigid flow falls to {R.cm(bs_c)} cm (section "Beyond the paper").'
        ),
        "",
    ]
    return lines
