"""Baseline for docs/benchmarks.md ("Linear SVM"): scikit-learn's
LinearSVC(loss="hinge", dual=True) against vmsoft.LinearSVM on identical
softness-sized data (8000 x 34, two overlapping Gaussian classes, ~80%
accuracy), same C and tol, timed from Python in one run:

* fit: standardise (StandardScaler) + fit on all samples;
* fit + 10-fold CV: that plus 10-fold cross-validation with the scaler fitted
  inside each fold (sklearn: cross_val_score of a StandardScaler + LinearSVC
  pipeline on vmsoft's stratified folds via PredefinedSplit; vmsoft:
  vmsoft.cross_validate, folds in parallel on all cores).

Each task is timed with max_iter = 1000 (both libraries' default) and with
max_iter = 10**6 (run to the tolerance). Prints medians over the repeats and
the ratio sklearn / vmsoft, plus the agreement of the two solutions.

Run: .venv/bin/python benches/svm_reference.py [repeats]
"""

from __future__ import annotations

import os
import platform
import sys
import time
import warnings

import numpy as np
import sklearn
import vmsoft
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import PredefinedSplit, cross_val_score
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import LinearSVC

C = 1.0
TOL = 1e-4
FOLDS = 10
SEED = 0


def softness_like(n: int = 8000, d: int = 34, seed: int = 1, separation: float = 1.7):
    """The data of tests/python/test_svm.py: AR(1) + common correlations,
    class means a Mahalanobis distance `separation` apart, mixed scales."""
    rng = np.random.default_rng(seed)
    idx = np.arange(d)
    cov = 0.6 ** np.abs(idx[:, None] - idx[None, :]) + 0.3
    direction = np.cos(0.7 * idx + 0.3)
    shift = separation / np.sqrt(direction @ np.linalg.solve(cov, direction)) * direction
    y = np.zeros(n, dtype=bool)
    y[: n // 2] = True
    rng.shuffle(y)
    x = rng.standard_normal((n, d)) @ np.linalg.cholesky(cov).T
    x += np.where(y, 0.5, -0.5)[:, None] * shift
    return x * 10.0 ** rng.uniform(-2, 2, size=d) + rng.uniform(-5, 5, size=d), y


def median_time(fn, repeats: int) -> tuple[float, object]:
    times = []
    result = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), result


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    warnings.simplefilter("ignore", ConvergenceWarning)
    x, y = softness_like()
    folds = vmsoft.stratified_folds(y, folds=FOLDS, seed=SEED)
    print(
        f"# {x.shape[0]} x {x.shape[1]}, C = {C}, tol = {TOL}, {repeats} repeats; "
        f"scikit-learn {sklearn.__version__}, numpy {np.__version__}, "
        f"Python {platform.python_version()}, {os.cpu_count()} CPUs"
    )
    print("| task | max_iter | scikit-learn | vmsoft | ratio |")
    print("| --- | --- | --- | --- | --- |")
    for max_iter in (1000, 10**6):

        def sk_fit(max_iter=max_iter):
            z = StandardScaler().fit_transform(x)
            return LinearSVC(
                loss="hinge", C=C, tol=TOL, max_iter=max_iter, dual=True, random_state=SEED
            ).fit(z, y)

        def vm_fit(max_iter=max_iter):
            z = StandardScaler().fit_transform(x)
            return vmsoft.LinearSVM(C=C, tol=TOL, max_iter=max_iter, random_state=SEED).fit(z, y)

        def sk_cv(max_iter=max_iter):
            svc = LinearSVC(
                loss="hinge", C=C, tol=TOL, max_iter=max_iter, dual=True, random_state=SEED
            )
            scores = cross_val_score(
                make_pipeline(StandardScaler(), svc), x, y, cv=PredefinedSplit(folds)
            )
            return sk_fit(max_iter), float(scores.mean())

        def vm_cv(max_iter=max_iter):
            cv = vmsoft.cross_validate(
                x, y, C=C, folds=FOLDS, seed=SEED, tol=TOL, max_iter=max_iter
            )
            return vm_fit(max_iter), cv["accuracy"]

        t_sk, sk_model = median_time(sk_fit, repeats)
        t_vm, vm_model = median_time(vm_fit, repeats)
        print(
            f"| fit | {max_iter} | {t_sk * 1e3:.1f} ms | {t_vm * 1e3:.1f} ms | {t_sk / t_vm:.1f}x |"
        )
        t_sk_cv, (_, sk_acc) = median_time(sk_cv, repeats)
        t_vm_cv, (_, vm_acc) = median_time(vm_cv, repeats)
        print(
            f"| fit + {FOLDS}-fold CV | {max_iter} | {t_sk_cv * 1e3:.0f} ms "
            f"| {t_vm_cv * 1e3:.0f} ms | {t_sk_cv / t_vm_cv:.1f}x |"
        )
        w_sk = np.r_[sk_model.coef_[0], sk_model.intercept_]
        w_vm = np.r_[vm_model.coef_[0], vm_model.intercept_]
        cosine = w_sk @ w_vm / (np.linalg.norm(w_sk) * np.linalg.norm(w_vm))
        print(
            f"#   max_iter {max_iter}: passes sklearn {int(sk_model.n_iter_)}, "
            f"vmsoft {vm_model.n_iter_} (converged {vm_model.converged_}); "
            f"cosine(w, b) {cosine:.7f}; CV accuracy sklearn {sk_acc:.4f}, vmsoft {vm_acc:.4f}"
        )


if __name__ == "__main__":
    main()
