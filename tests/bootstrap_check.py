#!/usr/bin/env python3
"""An independent implementation of gaze's percentile bootstrap (src/analysis/compare.rs), in
numpy, for tests/bootstrap.rs.

gaze draws its resamples with its own random numbers (ChaCha8); this script cannot draw the
same ones, so the test hands it the indices gaze drew (`gaze::analysis::compare::
resample_indices`, the code the bootstrap draws through) together with the raw values. From
those it computes, on its own: the per-seed differences (matching the sides by seed itself),
each resample's mean, and the 2.5 % and 97.5 % points with numpy's percentile ("linear",
numpy's default, which is the definition gaze documents). It also gives the answers of
plausible wrong definitions (another percentile method, an index off by one) so that the
test can show that they differ from gaze's; the skewness of the resample means (the way a
percentile interval leans, where a mean ± 1.96 standard errors would not); a bootstrap of
its own random numbers (which must land close: a check that does not lean on gaze's
indices at all); and how often each index was drawn (resampling with replacement from n
values draws each about equally often).

Usage: bootstrap_check.py CASES.json  -> one JSON document on stdout, a result per case.
"""

import json
import sys

import numpy as np


def per_seed_differences(baseline, active):
    """active − baseline for each seed, in the baseline's order (the order gaze pairs in)."""
    by_seed = {seed: value for seed, value in active}
    assert sorted(by_seed) == sorted(s for s, _ in baseline), "the sides hold other seeds"
    return np.array([by_seed[seed] - value for seed, value in baseline])


def interval(means):
    return [float(x) for x in np.percentile(means, [2.5, 97.5], method="linear")]


def wrong_intervals(means):
    """Plausible mistakes: another percentile definition, or the index of q·N (not q·(N−1))
    without interpolation, and that index one lower."""
    s = np.sort(means)
    n = len(s)
    out = {}
    for method in ["lower", "higher", "nearest", "hazen", "weibull"]:
        out[method] = [float(x) for x in np.percentile(means, [2.5, 97.5], method=method)]
    out["index q*N"] = [float(s[int(0.025 * n)]), float(s[min(int(0.975 * n), n - 1)])]
    out["index q*N - 1"] = [float(s[int(0.025 * n) - 1]), float(s[int(0.975 * n) - 1])]
    return out


def one(case):
    kind = case["kind"]
    # indices[k][side] is the k-th resample of one side: a (samples × sides × n) array per
    # side, since the sides may differ in length.
    indices = case["indices"]
    sides = [np.array([r[j] for r in indices]) for j in range(len(indices[0]))]
    rng = np.random.default_rng(12345)
    samples = len(indices)
    if kind == "paired":
        d = per_seed_differences(case["baseline"], case["active"])
        (idx,) = sides
        means = d[idx].mean(axis=1)
        point = float(d.mean())
        own = d[rng.integers(0, len(d), size=idx.shape)].mean(axis=1)
        drawn = [np.bincount(idx.ravel(), minlength=len(d))]
    elif kind == "unpaired":
        b = np.array([v for _, v in case["baseline"]])
        a = np.array([v for _, v in case["active"]])
        ia, ib = sides  # gaze draws the active side first, then the baseline
        means = a[ia].mean(axis=1) - b[ib].mean(axis=1)
        point = float(a.mean() - b.mean())
        own = (
            a[rng.integers(0, len(a), size=(samples, len(a)))].mean(axis=1)
            - b[rng.integers(0, len(b), size=(samples, len(b)))].mean(axis=1)
        )
        drawn = [
            np.bincount(ia.ravel(), minlength=len(a)),
            np.bincount(ib.ravel(), minlength=len(b)),
        ]
    elif kind == "mean":
        v = np.array(case["values"])
        (idx,) = sides
        means = v[idx].mean(axis=1)
        point = float(v.mean())
        own = v[rng.integers(0, len(v), size=idx.shape)].mean(axis=1)
        drawn = [np.bincount(idx.ravel(), minlength=len(v))]
    else:
        raise SystemExit(f"unknown case kind {kind!r}")
    return {
        "name": case["name"],
        "point": point,
        "ci95": interval(means),
        "wrong": wrong_intervals(means),
        "own_draws_ci95": interval(own),
        # The third standardised moment of the resample means: which way the interval leans.
        "skewness": float(((means - means.mean()) ** 3).mean() / means.std() ** 3),
        "drawn": [[int(c) for c in counts] for counts in drawn],
    }


def main():
    if len(sys.argv) != 2:
        raise SystemExit("usage: bootstrap_check.py CASES.json")
    with open(sys.argv[1]) as f:
        cases = json.load(f)["cases"]
    json.dump({"results": [one(c) for c in cases]}, sys.stdout)


if __name__ == "__main__":
    main()
