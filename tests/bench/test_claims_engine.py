"""The claims engine on synthetic results whose answers are known by hand: every claim kind,
the three-way decision, degenerate inputs (never a pass), readings, seeds, recording."""

import dataclasses
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.claims import engine as claims
from bench.claims import verdicts
from bench.claims.kinds import CORE
from bench.claims.paper import ExperimentMetric, Paper, Values
from bench.claims.verdicts import (
    DEVIATES,
    INCONCLUSIVE,
    REPRODUCES,
    SEED_SENSITIVE,
    Band,
    Part,
    tolerance_band,
)
from bench.papers.engel2014.paper import ArmCell
from bench.papers.shaping.paper import NavCell

TARGET, START = math.pi / 2, math.pi
S, DT = 100, 0.02

HEAD = """paper = "engel2014"
title = "synthetic"
grid = "engel2014"
experiments = {n}
seeds = [2014, 77]
[reading]
normalisation = "minmax"
greedy_in_curve = false
"""


def claim(cid, kind, metric, cells, **extra):
    lines = ["[[claim]]", f'id = "{cid}"', f'kind = "{kind}"', f'metric = "{metric}"',
             f"cells = {cells}", 'reason = "test"']
    lines += [f"{k} = {v!r}" for k, v in extra.items()]
    return "\n".join(lines) + "\n"


def claims_file(tmp_path, *claim_texts, n=40, head=HEAD):
    path = tmp_path / "claims.toml"
    path.write_text(head.format(n=n) + "\n".join(claim_texts))
    return claims.load_claims("engel2014", path)


Q = '{ "reward.name" = "quadratic" }'
A = '{ "reward.name" = "absolute" }'
R = '{ "reward.name" = "sqrt" }'


def arm(reward, sse=None, reach=None, returns=None, n=None, base_seed=2014, diverged=None):
    """An arm cell with chosen per-experiment steady-state errors (the final angle sits at
    target + sse), reach times (the response jumps at that time; NaN: it never gets there) and
    learning curves."""
    n = n or len(next(v for v in (sse, reach, returns) if v is not None))
    phi = np.full((n, S + 1), START)
    if sse is not None:
        phi[:, :] = TARGET + np.asarray(sse)[:, None]
    if reach is not None:
        for i, t in enumerate(reach):
            k = S + 1 if np.isnan(t) else int(round(t / DT))
            phi[i, :k] = START
            phi[i, k:] = TARGET + (0.0 if sse is None else sse[i])
            if np.isnan(t):  # stays at 50 % of the way: never reaches 90 %
                phi[i, 1:] = (START + TARGET) / 2
    if returns is None:
        returns = np.tile(-np.linspace(100.0, 1.0, 21), (n, 1))
    document = {"reward": {"name": reward, "config": {"target": [TARGET, 0.0]}},
                "plant": {"name": "arm", "config": {"phi0": START}},
                "schedule": {"base_seed": base_seed}}
    return ArmCell(key=reward, axes={"reward.name": reward}, document=document,
                   seeds=np.arange(n), diverged=np.zeros(n, bool) if diverged is None
                   else diverged, returns=np.asarray(returns, float), final_phi=phi, dt=DT,
                   steps=S, greedy_final=True)


def one(cf, cells, seed=2014, **kw):
    return claims.evaluate(cf, cells, seed, **kw)


rng = np.random.default_rng(7)


# ---------------------------------------------------------------- the decision core

def test_band_and_part_decisions():
    band = Band(1.0, 2.0)
    assert Part("x", 1.5, 1.2, 1.8, band, 30).verdict == REPRODUCES
    assert Part("x", 3.0, 2.5, 3.5, band, 30).verdict == DEVIATES
    p = Part("x", 1.9, 1.6, 2.2, band, 30)
    # half-width 0.3, distance to the nearest end 0.1: n * (0.3/0.1)^2 = 270
    assert p.verdict == INCONCLUSIVE and p.needs == 270
    assert Part("x", 2.0, 1.8, 2.2, band, 30).needs is None  # on the edge: no n decides it
    above = verdicts.ABOVE_ZERO
    assert Part("d", 0.0, 0.0, 0.0, above, 30).verdict == DEVIATES  # identical cells
    assert Part("d", 0.5, 0.1, 0.9, above, 30).verdict == REPRODUCES
    assert Part("d", 0.5, 0.1, 0.9, above, 30, defined=0.9).verdict == INCONCLUSIVE
    assert Part("d", 0.5, 0.1, 0.9, above, 30, defined=0.9, defined_of="pairs").verdict == \
        REPRODUCES
    assert Part("d", math.inf, math.inf, math.inf, Band(68, 204), 30).verdict == DEVIATES
    assert Part("d", 150, 100, math.inf, Band(68, 204), 30).verdict == INCONCLUSIVE
    assert tolerance_band(-0.5, 0.2) == Band(-0.6, -0.4)


def test_combine_and_seeds():
    r = Part("a", 1.5, 1.2, 1.8, Band(1, 2), 10)
    d = Part("b", 3.0, 2.5, 3.5, Band(1, 2), 10)
    i = Part("c", 1.9, 1.6, 2.2, Band(1, 2), 10)
    assert verdicts.combine([r, r]) == (REPRODUCES, None)
    assert verdicts.combine([r, d, i])[0] == DEVIATES
    assert verdicts.combine([r, i]) == (INCONCLUSIVE, 90)
    assert verdicts.across_seeds([DEVIATES, DEVIATES]) == DEVIATES
    assert verdicts.across_seeds([DEVIATES, INCONCLUSIVE]) == SEED_SENSITIVE


# ---------------------------------------------------------------- kinds

def test_within_three_ways(tmp_path):
    cf = claims_file(tmp_path, claim("T3", "within", "steady_state_error", Q, paper=0.1416,
                                     tolerance=0.5, unit="rad"))
    near = 0.14 + rng.normal(0, 0.01, 40)
    far = 0.40 + rng.normal(0, 0.01, 40)
    wide = 0.20 + rng.normal(0, 0.10, 40)
    assert one(cf, [arm("quadratic", near)])[0].verdict == REPRODUCES
    v = one(cf, [arm("quadratic", far)])[0]
    assert v.verdict == DEVIATES and v.parts[0].low > 0.2124
    v = one(cf, [arm("quadratic", wide)])[0]
    assert v.verdict == INCONCLUSIVE and v.needs > 40
    assert v.parts[0].estimate == pytest.approx(np.abs(wide).mean())


def test_within_a_negative_paper_value(tmp_path):
    # A paper module whose metric takes negative values (e.g. a return).
    cf = claims_file(tmp_path, claim("neg", "within", "steady_state_error", Q, paper=-0.5,
                                     tolerance=0.2))
    metric = ExperimentMetric("steady_state_error", "", lambda c, r: Values(c.x))
    paper = Paper("synthetic", cf.module.module, metrics={"steady_state_error": metric})
    cf = dataclasses.replace(cf, module=paper)
    cell = arm("quadratic", np.zeros(40))
    cell.x = -0.5 + rng.normal(0, 0.01, 40)
    v = one(cf, [cell])[0]
    assert v.parts[0].band == Band(-0.6, -0.4) and v.verdict == REPRODUCES
    cell.x = -0.9 + rng.normal(0, 0.01, 40)
    assert one(cf, [cell])[0].verdict == DEVIATES


def test_less_greater_and_order_on_paired_differences(tmp_path):
    cf = claims_file(tmp_path,
                     claim("lt", "less", "steady_state_error", f"[{A}, {Q}]"),
                     claim("gt", "greater", "steady_state_error", f"[{A}, {Q}]"),
                     claim("ord", "order", "steady_state_error", f"[{A}, {Q}, {R}]"))
    base = rng.uniform(0.05, 0.1, 40)
    cells = [arm("absolute", base), arm("quadratic", base + 0.2), arm("sqrt", base + 0.1)]
    lt, gt, order = one(cf, cells)
    assert lt.verdict == REPRODUCES and lt.parts[0].estimate == pytest.approx(-0.2)
    assert gt.verdict == DEVIATES
    # quadratic − absolute = +0.2 reproduces, sqrt − quadratic = −0.1 deviates
    assert [p.verdict for p in order.parts] == [REPRODUCES, DEVIATES]
    assert order.verdict == DEVIATES


def test_identical_cells_are_not_a_pass(tmp_path):
    cf = claims_file(tmp_path, claim("lt", "less", "steady_state_error", f"[{A}, {Q}]"))
    same = rng.uniform(0.05, 0.1, 40)
    v = one(cf, [arm("absolute", same), arm("quadratic", same)])[0]
    assert (v.parts[0].low, v.parts[0].high) == (0.0, 0.0) and v.verdict == DEVIATES


def test_f8_never_reaching_90_percent_in_either_cell_is_not_a_pass(tmp_path):
    cf = claims_file(tmp_path, claim("F8", "less", "reach_time", f"[{A}, {Q}]"))
    never = np.full(40, np.nan)
    v = one(cf, [arm("absolute", reach=never), arm("quadratic", reach=never)])[0]
    assert v.verdict == INCONCLUSIVE and "undefined in 100 % of the pairs" in v.reasons
    # One cell reaches 90 % at 0.3 s, the other never: faster, with the bound counted.
    soon = np.full(40, 0.3) + rng.uniform(0, 0.1, 40)
    v = one(cf, [arm("absolute", reach=soon), arm("quadratic", reach=never)])[0]
    assert v.verdict == REPRODUCES and "censored" in v.reasons
    assert v.parts[0].estimate == pytest.approx(np.mean(np.round(soon / DT) * DT) - S * DT)


def curves(n, tau, noise=0.0, trials=41):
    j = np.arange(1, trials + 1)
    return -100.0 * np.exp(-j / tau)[None, :] - 1.0 + rng.normal(0, noise, (n, trials))


def test_settling_time_never_settled_deviates_and_flat_curves_are_undefined(tmp_path):
    cf = claims_file(tmp_path,
                     claim("set", "within", "learning_settling_time", Q, paper=20.0,
                           tolerance=0.5),
                     claim("rise", "within", "learning_rise_time", Q, paper=20.0,
                           tolerance=0.5))
    # A curve that rises steadily until the last learning trial never enters the band.
    rising = np.tile(np.linspace(-100.0, -1.0, 41), (40, 1))
    settle, rise = one(cf, [arm("quadratic", np.zeros(40), returns=rising)])
    assert math.isinf(settle.parts[0].estimate) and settle.verdict == DEVIATES
    assert rise.verdict != REPRODUCES
    flat = np.full((40, 41), -5.0)
    settle, rise = one(cf, [arm("quadratic", np.zeros(40), returns=flat)])
    assert settle.verdict == INCONCLUSIVE and rise.verdict == INCONCLUSIVE
    assert "undefined in 100 % of the resamples" in rise.reasons


def test_readings_change_the_settling_time_as_defined(tmp_path):
    cf = claims_file(tmp_path, claim("set", "within", "learning_settling_time", Q, paper=20.0,
                                     tolerance=0.5))
    # Trial 1 dips to -10000, then the curve climbs from -100 to -1 with time constant 5.
    ret = curves(30, 5.0)
    ret[:, 0] = -10000.0
    cell = arm("quadratic", np.zeros(30), returns=ret)
    curve = ret.mean(axis=0)[:-1]  # the greedy last trial is not in the curve

    def expected(norm):  # Eq. (A.3) by hand: the last trial outside the band, inf if the last
        r_f = norm[-25:].mean()
        last = np.flatnonzero(np.abs(r_f - norm) >= 0.05 * abs(r_f))[-1] + 1
        return math.inf if last == norm.size else 2.0 * last

    mm = (curve - curve.min()) / (curve.max() - curve.min())
    rest = curve[1:]
    skip = (curve - rest.min()) / (rest.max() - rest.min())
    for reading, want in ((dict(normalisation="minmax", greedy_in_curve=False), expected(mm)),
                          (dict(normalisation="minmax-skip1", greedy_in_curve=False),
                           expected(skip)),
                          (dict(normalisation="final", greedy_in_curve=False),
                           expected(curve))):
        v = one(cf, [cell], reading=reading)[0]
        assert v.parts[0].estimate == want, reading
    assert expected(mm) < expected(skip) < math.inf
    # With the greedy trial in the curve and better than the rest, nothing settles.
    ret[:, -1] = 0.0
    v = one(cf, [arm("quadratic", np.zeros(30), returns=ret)],
            reading=dict(normalisation="final", greedy_in_curve=True))[0]
    assert math.isinf(v.parts[0].estimate)


def test_more_variable(tmp_path):
    cf = claims_file(tmp_path, claim("unstable", "more_variable", "steady_state_error",
                                     f"[{R}, {Q}, {A}]"))
    n = 40
    never = np.tile(np.linspace(-100.0, -1.0, 41), (n, 1))
    cells = [arm("sqrt", rng.uniform(0, 1.5, n), returns=never),
             arm("quadratic", 0.3 + rng.normal(0, 0.02, n), returns=curves(n, 3.0)),
             arm("absolute", 0.05 + rng.normal(0, 0.02, n), returns=curves(n, 3.0))]
    v = one(cf, cells)[0]
    assert v.verdict == REPRODUCES and len(v.parts) == 4
    cells[0] = arm("sqrt", 0.3 + rng.normal(0, 0.02, n), returns=never)
    assert one(cf, cells)[0].verdict in (DEVIATES, INCONCLUSIVE)


def test_fewer_experiments_than_the_claims_file_asks_for_warn_and_are_inconclusive(tmp_path):
    cf = claims_file(tmp_path, claim("T3", "within", "steady_state_error", Q, paper=0.1416,
                                     tolerance=0.5), n=60)
    v = one(cf, [arm("quadratic", 0.14 + rng.normal(0, 0.005, 40))])[0]
    assert v.parts[0].band.covers(v.parts[0].low, v.parts[0].high)  # the CI alone would pass
    assert v.verdict == INCONCLUSIVE and "only 40 of the 60" in v.warning
    # With more seeds stored than asked for, only the first n count.
    cf = claims_file(tmp_path, claim("T3", "within", "steady_state_error", Q, paper=0.1416,
                                     tolerance=0.5), n=20)
    sse = np.r_[np.full(20, 0.14), np.full(20, 5.0)] + rng.normal(0, 0.001, 40)
    v = one(cf, [arm("quadratic", sse)])[0]
    assert v.n == 20 and v.verdict == REPRODUCES


def test_a_claim_that_cannot_be_evaluated_is_inconclusive_with_its_error(tmp_path):
    cf = claims_file(tmp_path, claim("T3", "within", "steady_state_error", R, paper=0.2,
                                     tolerance=0.5))
    v = one(cf, [arm("quadratic", np.zeros(10))])[0]
    assert v.verdict == INCONCLUSIVE and "0 cells match" in v.error


def test_diverged_experiments_are_left_out(tmp_path):
    cf = claims_file(tmp_path, claim("T3", "within", "steady_state_error", Q, paper=0.1416,
                                     tolerance=0.5))
    sse = 0.14 + rng.normal(0, 0.005, 40)
    div = np.zeros(40, bool)
    div[:5] = True
    sse[:5] = np.nan
    v = one(cf, [arm("quadratic", sse, diverged=div)])[0]
    assert v.n == 35 and v.verdict == REPRODUCES and "5 diverged" in v.reasons


# ---------------------------------------------------------------- navigation kinds

NAV_HEAD = """paper = "shaping"
title = "synthetic"
grid = "shaping"
experiments = {n}
seeds = [1, 2]
"""
SH = '{ "reward.name" = "shaped" }'
SP = '{ "reward.name" = "sparse" }'


def nav(reward, goal_counts, rbar=None, returns=None, steps=1000):
    n, T = goal_counts.shape
    return NavCell(key=reward, axes={"reward.name": reward},
                   document={"reward": {"name": reward}, "schedule": {"base_seed": 1}},
                   seeds=np.arange(n), diverged=np.zeros(n, bool),
                   returns=np.zeros((n, T)) if returns is None else returns, dt=0.1,
                   steps=steps, counts={"goal": goal_counts, "collision": np.zeros((n, T))},
                   diagnostics={} if rbar is None else {"avg_reward": rbar})


def test_navigation_kinds(tmp_path):
    cf = claims_file(tmp_path,
                     claim("N1", "faster", "time_to_80pct_goal_rate", f"[{SH}, {SP}]",
                           tolerance=0.5),
                     claim("N2s", "settled", "avg_reward", SH, tolerance=0.05),
                     claim("N2m", "matches", "avg_reward", SH, tolerance=0.10),
                     claim("N3", "greater", "final_goal_rate", f"[{SH}, {SP}]"),
                     n=20, head=NAV_HEAD)
    T, n = 100, 20
    t = np.arange(T)
    fast = np.tile(np.minimum(10.0, 1.0 + t), (n, 1))         # rises in ~10 blocks
    slow = np.tile(np.minimum(10.0, 1.0 + t / 5.0), (n, 1))   # rises in ~45 blocks
    rbar = 0.01 + rng.normal(0, 1e-5, (n, T))
    returns = rbar * 1000 * (1 + rng.normal(0, 0.001, (n, T)))
    cells = [nav("shaped", fast + rng.uniform(0, 0.1, (n, T)), rbar, returns),
             nav("sparse", slow + rng.uniform(0, 0.1, (n, T)))]
    n1, n2s, n2m, n3 = one(cf, cells, seed=1)
    assert n1.verdict == REPRODUCES and n1.parts[0].estimate < 0
    assert n2s.verdict == REPRODUCES and n2m.verdict == REPRODUCES
    assert n3.verdict == INCONCLUSIVE or n3.parts[0].estimate == pytest.approx(0.0, abs=0.1)
    drifting = 0.01 * (1 + 0.02 * t)[None, :] + rng.normal(0, 1e-5, (n, T))
    cells[0] = nav("shaped", fast, drifting, drifting * 2000)
    _, n2s, n2m, _ = one(cf, cells, seed=1)
    assert n2s.verdict == DEVIATES and n2m.verdict == DEVIATES


# ---------------------------------------------------------------- seeds and recording

def test_seed_sensitive_and_recording_round_trip(tmp_path):
    cf = claims_file(tmp_path, claim("T3", "within", "steady_state_error", Q, paper=0.1416,
                                     tolerance=0.5))
    near = arm("quadratic", 0.14 + rng.normal(0, 0.01, 40))
    far = arm("quadratic", 0.40 + rng.normal(0, 0.01, 40), base_seed=77)
    mixed = claims.check_loaded(cf, tmp_path, cells_by_seed={2014: [near], 77: [far]})
    assert mixed.results[0].verdict == SEED_SENSITIVE
    assert not mixed.results[0].as_recorded  # nothing recorded yet

    stable = {2014: [near], 77: [dataclasses.replace(near, document={
        **near.document, "schedule": {"base_seed": 77}})]}
    chk = claims.check_loaded(cf, tmp_path, cells_by_seed=stable)
    written = claims.record(chk)
    again = claims.load_claims("engel2014", written)
    assert again.claims[0].recorded["verdict"] == REPRODUCES
    chk = claims.check_loaded(again, tmp_path, cells_by_seed=stable)
    assert chk.results[0].as_recorded, chk.unexpected
    # The same verdict, but the estimate left its recorded CI: not as recorded.
    moved = arm("quadratic", 0.18 + rng.normal(0, 0.005, 40))
    chk = claims.check_loaded(again, tmp_path, cells_by_seed={2014: [moved], 77: [moved]})
    assert chk.results[0].verdict == REPRODUCES and not chk.results[0].as_recorded
    assert any("left its recorded CI" in p for p in chk.unexpected)
    # Everything but the recorded tables is kept as written.
    text = written.read_text()
    assert text.startswith('paper = "engel2014"') and 'reason = "test"' in text


def test_the_paper_claims_files_load_and_name_known_kinds():
    for paper in claims.papers():
        cf = claims.load_claims(paper)
        assert cf.seeds and len(cf.seeds) >= 2 and cf.experiments
        for c in cf.claims:
            assert c.kind in cf.kinds and c.metric in cf.module.metrics
    assert set(CORE) == {"within", "less", "greater", "order"}


def test_typed_statuses_are_refused(tmp_path):
    path = Path(shutil.copy(claims.claims_path("engel2014"), tmp_path / "c.toml"))
    path.write_text(path.read_text().replace('reason = "learner parameters',
                                             'status = "reproduces"\nreason = "learner '
                                             'parameters', 1))
    with pytest.raises(claims.ClaimsError, match="Statuses are no longer typed"):
        claims.load_claims("engel2014", path)


def test_the_quick_budget_is_recorded_on_its_own(tmp_path):
    head = HEAD.replace("[reading]", "[quick]\nexperiments = 20\nseeds = [2014]\n[reading]")
    cf = claims_file(tmp_path, claim("T3", "within", "steady_state_error", Q, paper=0.1416,
                                     tolerance=0.5), head=head)
    quick = claims.load_claims("engel2014", cf.path, tier="quick")
    assert (quick.experiments, quick.seeds, quick.recorded_key) == (20, (2014,),
                                                                   "recorded_quick")
    # 40 experiments stored, the quick budget reads the first 20
    near = arm("quadratic", 0.14 + rng.normal(0, 0.01, 40))
    chk = claims.check_loaded(quick, tmp_path, cells_by_seed={2014: [near]})
    assert chk.results[0].by_seed[2014].n == 20
    assert "--quick --record" in chk.results[0].problems[0]
    claims.record(chk)
    full = claims.load_claims("engel2014", cf.path)
    assert full.claims[0].recorded is None  # the full budget's verdicts are not the quick's
    quick = claims.load_claims("engel2014", cf.path, tier="quick")
    assert quick.claims[0].recorded["verdict"] == REPRODUCES
    assert quick.claims[0].recorded["experiments"] == 20
    assert claims.check_loaded(quick, tmp_path, cells_by_seed={2014: [near]}).results[0] \
        .as_recorded
    # a budget the file does not define, or a malformed one, is a one-line error
    with pytest.raises(claims.ClaimsError, match="unknown claims budget"):
        claims.load_claims("engel2014", cf.path, tier="huge")
    bad = tmp_path / "bad.toml"
    bad.write_text(cf.path.read_text().replace("seeds = [2014]\n", "seed = [2014]\n", 1))
    with pytest.raises(claims.ClaimsError, match=r"\[quick\] takes experiments and seeds"):
        claims.load_claims("engel2014", bad)
    with pytest.raises(claims.ClaimsError, match="has no \\[quick\\] budget"):
        claims.load_claims("engel2014", claims_file(tmp_path, claim(
            "T3", "within", "steady_state_error", Q, paper=0.1416, tolerance=0.5)).path,
            tier="quick")


def test_an_estimate_outside_its_own_ci_is_as_recorded_when_unchanged(tmp_path):
    """A percentile CI of a skewed statistic may exclude the point estimate (seen on
    N2-settled-sparse: 0.0018, CI [0.0039, 0.33]); re-reading the recorded results must still
    be as recorded, and a moved estimate outside the CI and the recorded estimate is not."""
    cf = claims_file(tmp_path, claim("T3", "within", "steady_state_error", Q, paper=0.1416,
                                     tolerance=0.5))
    c = cf.claims[0]
    band = tolerance_band(0.1416, 0.5)

    def result(estimate):
        part = Part("mean", estimate, 0.0039, 0.33, band, 120)
        v = claims.Verdict(c, 2014, [part], INCONCLUSIVE, None, "0.1416")
        return claims.ClaimResult(dataclasses.replace(c, recorded=recorded), {2014: v},
                                  cf.reading, cf.experiments)

    recorded = {"verdict": INCONCLUSIVE, "experiments": cf.experiments,
                "reading": claims.reading_text(cf.reading),
                "seeds": [{"seed": 2014, "verdict": INCONCLUSIVE, "n": 120, "parts": ["mean"],
                           "estimate": [0.0018], "low": [0.0039], "high": [0.33]}]}
    assert claims.compare(result(0.0018)) == []
    assert claims.compare(result(0.0025)) == []  # between the estimate and the CI
    moved = claims.compare(result(0.0010))
    assert len(moved) == 1 and "left its recorded CI" in moved[0]


GOOD = {"paper": "0.1416", "tolerance": "0.5"}


@pytest.mark.parametrize("key, value, message", [
    ("tolerance", "inf", "'tolerance' must be a finite number"),
    ("tolerance", "nan", "'tolerance' must be a finite number"),
    ("tolerance", "-0.5", "'tolerance' must be > 0"),
    ("tolerance", "0", "'tolerance' must be > 0"),
    ("tolerance", '"wide"', "'tolerance' must be a finite number"),
    ("paper", "nan", "'paper' must be a finite number"),
    ("paper", "-inf", "'paper' must be a finite number"),
    ("paper", '"x"', "'paper' must be a finite number"),
    ("kind", "5", "'kind' must be a string"),
    ("cells", '"quadratic"', "'cells' must be a table"),
    ("cells", "[]", "'cells' must be a table"),
])
def test_a_claim_value_that_could_decide_a_verdict_by_itself_is_a_one_line_error(
        tmp_path, key, value, message):
    """A claims file from elsewhere: ``tolerance = inf`` would make the band everything (any
    result "reproduces"), NaN makes every comparison false; wrong types crashed later."""
    fields = {"id": '"T3"', "kind": '"within"', "metric": '"steady_state_error"', "cells": Q,
              "reason": '"test"', **GOOD, key: value}
    path = tmp_path / "claims.toml"
    path.write_text(HEAD.format(n=40) + "[[claim]]\n"
                    + "".join(f"{k} = {v}\n" for k, v in fields.items()))
    with pytest.raises(claims.ClaimsError, match=message) as err:
        claims.load_claims("engel2014", path)
    assert "\n" not in str(err.value)


def test_an_empty_seed_list_and_a_malformed_recorded_expectation_are_one_line_errors(tmp_path):
    path = tmp_path / "claims.toml"
    body = claim("T3", "within", "steady_state_error", Q, paper=0.1416, tolerance=0.5)
    path.write_text(HEAD.format(n=40).replace("seeds = [2014, 77]", "seeds = []") + body)
    with pytest.raises(claims.ClaimsError, match="'seeds' must be a list of distinct"):
        claims.load_claims("engel2014", path)
    recorded = ('[claim.recorded]\nverdict = "deviates"\n[[claim.recorded.seeds]]\nseed = 2014\n'
                'verdict = "deviates"\nparts = ["T3"]\nestimate = ["x"]\nlow = [0.1]\n'
                'high = [0.2]\n')
    path.write_text(HEAD.format(n=40) + body + recorded)
    with pytest.raises(claims.ClaimsError, match="estimate must be a list of numbers"):
        claims.load_claims("engel2014", path)
    # the same file with a number loads: the check is of the shape, not of the values
    path.write_text(HEAD.format(n=40) + body + recorded.replace('["x"]', "[0.15]"))
    assert claims.load_claims("engel2014", path).claims[0].recorded["verdict"] == "deviates"


def test_the_cli_exits_2_on_an_infinite_tolerance(tmp_path):
    path = tmp_path / "claims.toml"
    path.write_text(HEAD.format(n=40) + claim("T3", "within", "steady_state_error", Q,
                                              paper=0.1416).rstrip("\n")
                    + "\ntolerance = inf\n")
    done = subprocess.run([sys.executable, "-m", "bench", "claims", "engel2014",
                           "--claims-file", str(path), "--results", str(tmp_path / "r")],
                          capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "'tolerance' must be a finite number" in lines[0], lines
