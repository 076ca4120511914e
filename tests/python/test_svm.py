"""vmsoft.LinearSVM, cross_validate, select_c and stratified_folds against
scikit-learn's LinearSVC(loss="hinge", dual=True) on the same standardised data."""

from __future__ import annotations

import numpy as np
import pytest
import vmsoft

sklearn = pytest.importorskip("sklearn")
from sklearn.model_selection import PredefinedSplit, cross_val_score  # noqa: E402
from sklearn.pipeline import make_pipeline  # noqa: E402
from sklearn.preprocessing import StandardScaler  # noqa: E402
from sklearn.svm import LinearSVC  # noqa: E402

TOL = 1e-4
MAX_ITER = 1_000_000


def softness_like(
    n: int, d: int = 34, seed: int = 0, separation: float = 1.7
) -> tuple[np.ndarray, np.ndarray]:
    """Two overlapping Gaussian classes like softness training data: balanced,
    correlated features (AR(1) plus a common part), class means a Mahalanobis
    distance ``separation`` apart (Bayes accuracy Phi(separation / 2), 80% for
    1.7), raw features on scales 1e-2 .. 1e2 with offsets."""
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


def sklearn_svc(c: float) -> LinearSVC:
    return LinearSVC(loss="hinge", C=c, tol=TOL, max_iter=MAX_ITER, dual=True, random_state=0)


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def compare_fit(x: np.ndarray, y: np.ndarray, c: float) -> tuple[float, float]:
    """Cosine of (w, b) between sklearn and vmsoft, and the agreement of predictions."""
    z = StandardScaler().fit_transform(x)
    ref = sklearn_svc(c).fit(z, y)
    ours = vmsoft.LinearSVM(C=c, tol=TOL, max_iter=MAX_ITER).fit(z, y)
    assert ours.converged_
    assert ours.coef_.shape == ref.coef_.shape == (1, x.shape[1])
    assert ours.intercept_.shape == ref.intercept_.shape == (1,)
    w_ref = np.r_[ref.coef_[0], ref.intercept_]
    w_ours = np.r_[ours.coef_[0], ours.intercept_]
    return cosine(w_ref, w_ours), float(np.mean(ours.predict(z) == ref.predict(z)))


@pytest.fixture(scope="module")
def realistic() -> tuple[np.ndarray, np.ndarray]:
    return softness_like(8000, 34, seed=1)


@pytest.mark.parametrize("c", [0.01, 1.0])
def test_weights_match_sklearn_on_realistic_data(realistic, c):
    x, y = realistic
    cos, agreement = compare_fit(x, y, c)
    assert cos > 0.999
    assert agreement > 0.995
    z = StandardScaler().fit_transform(x)
    accuracy = vmsoft.LinearSVM(C=c).fit(z, y).score(z, y)
    assert 0.75 < accuracy < 0.86, "softness-like difficulty"


@pytest.mark.parametrize(
    ("n", "d", "separation", "c"),
    [(100, 3, 2.0, 0.1), (300, 5, 1.0, 1.0), (600, 10, 3.0, 10.0), (1000, 20, 1.5, 0.03)],
)
def test_weights_match_sklearn_on_small_problems(n, d, separation, c):
    x, y = softness_like(n, d, seed=n + d, separation=separation)
    cos, agreement = compare_fit(x, y, c)
    assert cos > 0.999
    assert agreement > 0.99


def test_without_intercept_matches_sklearn():
    x, y = softness_like(500, 6, seed=3)
    z = StandardScaler().fit_transform(x) + 0.3
    ref = LinearSVC(
        loss="hinge",
        C=0.5,
        tol=TOL,
        max_iter=MAX_ITER,
        dual=True,
        fit_intercept=False,
        random_state=0,
    ).fit(z, y)
    ours = vmsoft.LinearSVM(C=0.5, max_iter=MAX_ITER, fit_intercept=False).fit(z, y)
    assert ours.intercept_[0] == 0.0
    assert cosine(ref.coef_[0], ours.coef_[0]) > 0.999


def test_cross_validation_matches_sklearn_on_the_same_folds(realistic):
    x, y = realistic
    c = 0.1
    folds = vmsoft.stratified_folds(y, folds=10, seed=4)
    ours = vmsoft.cross_validate(x, y, C=c, folds=10, seed=4, max_iter=MAX_ITER)
    pipeline = make_pipeline(StandardScaler(), sklearn_svc(c))
    ref = cross_val_score(pipeline, x, y, cv=PredefinedSplit(folds))
    assert abs(ours["accuracy"] - ref.mean()) < 0.005
    assert np.allclose(ours["fold_accuracy"], ref, atol=0.01)
    assert ours["accuracy_std"] == pytest.approx(np.std(ref), abs=0.005)
    assert 0.75 < ours["accuracy"] < 0.86
    assert sum(ours["fold_n_test"]) == len(y)
    assert ours["fold_n_test"] == [int(np.sum(folds == k)) for k in range(10)]


def test_cross_validate_dict_is_consistent():
    x, y = softness_like(1000, 8, seed=5)
    cv = vmsoft.cross_validate(x, y, C=1.0, folds=5, seed=1)
    assert cv["C"] == 1.0
    for key in ("accuracy", "balanced_accuracy", "recall_rearranging"):
        per_fold = np.array(cv["fold_" + key])
        assert per_fold.shape == (5,)
        assert cv[key] == pytest.approx(per_fold.mean())
        assert cv[key + "_std"] == pytest.approx(per_fold.std())
    balanced = 0.5 * (np.array(cv["fold_recall_rearranging"]) + cv["fold_recall_non_rearranging"])
    assert np.allclose(balanced, cv["fold_balanced_accuracy"])
    assert cv == vmsoft.cross_validate(x, y, C=1.0, folds=5, seed=1), "deterministic"


def test_select_c_picks_the_best_mean_accuracy():
    x, y = softness_like(600, 6, seed=6)
    result = vmsoft.select_c(x, y, folds=5, seed=0)
    grid = [g["C"] for g in result["grid"]]
    assert len(grid) == 11
    assert grid[0] == pytest.approx(1e-3) and grid[-1] == pytest.approx(1e2)
    accuracies = [g["accuracy"] for g in result["grid"]]
    best = max(accuracies)
    assert result["best_c"] == min(c for c, a in zip(grid, accuracies) if a == best)
    custom = vmsoft.select_c(x, y, grid=[0.1, 1.0], folds=5, seed=0)
    assert [g["C"] for g in custom["grid"]] == [0.1, 1.0]
    with pytest.raises(ValueError, match="empty"):
        vmsoft.select_c(x, y, grid=[], folds=5)


def test_stratified_folds_are_balanced():
    y = np.arange(310) % 3 == 0
    folds = vmsoft.stratified_folds(y, folds=10, seed=2)
    assert folds.dtype == np.int64 and folds.shape == (310,)
    assert np.all(np.bincount(folds) == 31)
    assert set(np.bincount(folds[y])) <= {10, 11}
    assert np.array_equal(folds, vmsoft.stratified_folds(y, folds=10, seed=2))
    assert not np.array_equal(folds, vmsoft.stratified_folds(y, folds=10, seed=3))
    with pytest.raises(ValueError, match="at least 10 samples of each class"):
        vmsoft.stratified_folds(np.arange(30) < 5, folds=10)


@pytest.mark.parametrize(
    ("negative", "positive"),
    [(-1, 1), (0, 1), (False, True), (2.5, 7.0), ("non-rearranging", "rearranging")],
)
def test_label_encodings_round_trip(negative, positive):
    x, y = softness_like(400, 4, seed=7, separation=3.0)
    labels = np.where(y, positive, negative)
    svm = vmsoft.LinearSVM().fit(x, labels)
    assert list(svm.classes_) == sorted([negative, positive])
    predicted = svm.predict(x)
    assert predicted.dtype == labels.dtype
    assert set(np.unique(predicted)) <= {negative, positive}
    larger = max(negative, positive)
    assert np.array_equal(predicted == larger, svm.decision_function(x) > 0)
    assert svm.score(x, labels) > 0.85
    # The same machine whatever the encoding (positive = larger label).
    reference = vmsoft.LinearSVM().fit(x, labels == larger)
    assert np.array_equal(svm.coef_, reference.coef_)


def test_list_inputs_and_attributes():
    x = [[0.0, 1.0], [1.0, 0.0], [2.0, 2.0], [3.0, 1.0]]
    y = [0, 0, 1, 1]
    svm = vmsoft.LinearSVM(C=10.0, random_state=3)
    assert svm.fit(x, y) is svm
    assert svm.n_features_in_ == 2
    assert isinstance(svm.n_iter_, int) and svm.n_iter_ >= 1
    assert list(svm.predict(x)) == y
    assert svm.decision_function(x).shape == (4,)
    assert (svm.C, svm.tol, svm.max_iter, svm.random_state) == (10.0, 1e-4, 1000, 3)
    assert "LinearSVM(C=10" in repr(svm)


def test_errors():
    x, y = softness_like(50, 3, seed=8)
    with pytest.raises(ValueError, match="C must be positive"):
        vmsoft.LinearSVM(C=0.0)
    with pytest.raises(ValueError, match="tolerance"):
        vmsoft.LinearSVM(tol=-1.0)
    svm = vmsoft.LinearSVM()
    with pytest.raises(AttributeError, match="not fitted"):
        _ = svm.coef_
    with pytest.raises(AttributeError, match="not fitted"):
        svm.predict(x)
    bad = x.copy()
    bad[4, 2] = np.nan
    with pytest.raises(ValueError, match=r"row 4, column 2"):
        svm.fit(bad, y)
    with pytest.raises(ValueError, match="exactly two classes"):
        svm.fit(x, np.ones(50))
    with pytest.raises(ValueError, match="exactly two classes"):
        svm.fit(x, np.arange(50) % 3)
    with pytest.raises(ValueError, match="2-d"):
        svm.fit(x[:, 0], y)
    with pytest.raises(ValueError, match=r"shape \(50,\)"):
        svm.fit(x, y[:40])
    svm.fit(x, y)
    with pytest.raises(ValueError, match="X has 2 features, but this LinearSVM was fitted with 3"):
        svm.predict(x[:, :2])
    with pytest.raises(ValueError, match="at least 2 folds"):
        vmsoft.cross_validate(x, y, folds=1)
    with pytest.raises(ValueError, match="C must be positive"):
        vmsoft.cross_validate(x, y, C=-1.0)
    with pytest.raises(ValueError, match=r"row 4, column 2"):
        vmsoft.cross_validate(bad, y, folds=5)
