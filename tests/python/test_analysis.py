"""The building blocks of vmsoft.analysis against NumPy / SciPy reference
implementations written here: hop indicator, T1 participation, binned rates,
histograms, entropies and information, isoconfigurational information,
correlations, the Arrhenius fit and the relaxation functions."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
import vmsoft

stats = pytest.importorskip("scipy.stats")
special = pytest.importorskip("scipy.special")


def entropy_bits(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -(p * np.log(p) + (1 - p) * np.log1p(-p)) / np.log(2)
    return np.where((p <= 0) | (p >= 1), 0.0, h)


# ---------------------------------------------------------------------------
# Rearrangements
# ---------------------------------------------------------------------------


def hop_reference(r: np.ndarray, t: np.ndarray, w: float) -> tuple[np.ndarray, np.ndarray]:
    """P_h straight from its definition, closed windows A = [t-w, t], B = [t, t+w]."""
    eps = 1e-9 * w
    frames, rows = [], []
    for f in range(len(t)):
        if t[f] - w < t[0] - eps or t[f] + w > t[-1] + eps:
            continue
        in_a = (t >= t[f] - w - eps) & (t <= t[f])
        in_b = (t >= t[f]) & (t <= t[f] + w + eps)
        ra, rb = r[in_a], r[in_b]
        mean_a, mean_b = ra.mean(axis=0), rb.mean(axis=0)
        spread_a = ((ra - mean_b) ** 2).sum(axis=-1).mean(axis=0)
        spread_b = ((rb - mean_a) ** 2).sum(axis=-1).mean(axis=0)
        frames.append(f)
        rows.append(np.sqrt(spread_a * spread_b))
    return np.array(frames), np.array(rows)


def test_hop_indicator_one_hop() -> None:
    rng = np.random.default_rng(3)
    t = 2.0 + 0.5 * np.arange(81)  # 40 time units, not starting at 0
    r = np.zeros((81, 3, 2))
    r[:, 1] = [5.0, 7.0]  # a cell far away that never moves
    r[:, 2] = [20.0, -3.0] + 0.01 * rng.standard_normal((81, 2))  # rattling in its cage
    hop = 30  # cell 0 hops by (1, 0.5) between frames 29 and 30 (t = 17)
    r[hop:, 0] = [1.0, 0.5]
    w = 5.0
    frames, values = vmsoft.hop_indicator(r, t, w)
    ref_frames, ref = hop_reference(r, t, w)
    np.testing.assert_array_equal(frames, ref_frames)
    assert frames[0] == 10 and frames[-1] == 70  # both windows inside the run
    np.testing.assert_allclose(values, ref, rtol=1e-12, atol=1e-15)
    assert np.all(values[:, 1] == 0.0)
    # The hop is where P_h peaks, and is far above the cage rattling.
    assert frames[np.argmax(values[:, 0])] in (hop - 1, hop)
    assert values[:, 0].max() > 100 * values[:, 2].max()
    # Windows must fit in the run.
    with pytest.raises(ValueError, match="shorter than the two windows"):
        vmsoft.hop_indicator(r, t, 30.0)
    with pytest.raises(ValueError, match=r"shape \(F, N, 2\)"):
        vmsoft.hop_indicator(r[:, :, 0], t)


def test_t1_participation_and_flip_backs() -> None:
    times = np.array([1.0, 1.2, 3.0, 5.0, 9.0])
    cells = np.array(
        [
            [0, 1, 2, 3],  # edge 0-1 -> 2-3
            [2, 3, 0, 1],  # flips back 0.2 later
            [4, 5, 0, 6],
            [1, 2, 3, -1],  # unpaired change: never a flip-back partner
            [0, 6, 4, 5],  # undoes event 2, but 6 later
        ],
        dtype=np.int32,
    )
    p = vmsoft.t1_participation(8, times, cells)
    assert p.flip_backs == 0 and p.kept.all()
    assert len(p) == 8 and p.start.shape == (9,)
    np.testing.assert_array_equal(p.times_of(0), [1.0, 1.2, 3.0, 9.0])
    np.testing.assert_array_equal(p.times_of(3), [1.0, 1.2, 5.0])
    np.testing.assert_array_equal(p.times_of(7), [])
    # Negative indices count from the end (start has N + 1 entries: -1 was
    # always empty and -5 gave the cell after the one asked for).
    np.testing.assert_array_equal(p.times_of(-5), p.times_of(3))
    with pytest.raises(IndexError, match="cell index 8 out of range for 8 cells"):
        p.times_of(8)
    filtered = vmsoft.t1_participation(8, times, cells, min_lifetime=0.5)
    assert filtered.flip_backs == 1
    np.testing.assert_array_equal(filtered.kept, [False, False, True, True, True])
    np.testing.assert_array_equal(filtered.times_of(0), [3.0, 9.0])
    np.testing.assert_array_equal(filtered.counts_in(0.0, 4.0), [1, 0, 0, 0, 1, 1, 1, 0])
    np.testing.assert_array_equal(
        filtered.rearranging_at(4.0, (0.0, 2.0)), [False, True, True, True] + [False] * 4
    )
    with pytest.raises(ValueError, match="names cell 8"):
        vmsoft.t1_participation(8, times, np.where(cells == 6, 8, cells))
    with pytest.raises(ValueError, match=r"shape \(E, 4\)"):
        vmsoft.t1_participation(8, times, cells[:, :3])


# ---------------------------------------------------------------------------
# Rates, histograms, information
# ---------------------------------------------------------------------------


def test_binary_entropy() -> None:
    p = np.array([0.0, 1e-12, 0.1, 0.5, 0.9, 1.0, -0.2, 1.3, np.nan])
    h = vmsoft.binary_entropy(p)
    np.testing.assert_allclose(h[:8], entropy_bits(p[:8]), rtol=1e-12, atol=0)
    assert np.isnan(h[8])
    assert vmsoft.binary_entropy(0.5) == 1.0
    assert isinstance(vmsoft.binary_entropy(0.5), float)
    np.testing.assert_allclose(
        vmsoft.binary_entropy([0.2, 0.7]), stats.entropy([[0.2, 0.7], [0.8, 0.3]], base=2)
    )


def test_binned_rate_counts() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=5000)
    r = rng.random(5000) < 1 / (1 + np.exp(-2 * x))
    edges = np.linspace(-2.0, 2.0, 9)
    rate = vmsoft.binned_rate(x, r, edges=edges)
    assert isinstance(rate, vmsoft.BinnedRate)
    counts, _ = np.histogram(x, edges)
    events, _ = np.histogram(x[r], edges)
    np.testing.assert_array_equal(rate.counts, counts)
    np.testing.assert_array_equal(rate.events, events)
    np.testing.assert_allclose(rate.rate, events / counts, rtol=1e-15)
    np.testing.assert_allclose(rate.centres, 0.5 * (edges[1:] + edges[:-1]))
    assert rate.out_of_range == np.sum((x < -2) | (x > 2))
    p, n = events / counts, counts
    np.testing.assert_allclose(rate.error, np.sqrt(p * (1 - p) / n), rtol=1e-12)
    # Wilson score interval at z = 1.
    centre = (p + 1 / (2 * n)) / (1 + 1 / n)
    half = np.sqrt(p * (1 - p) / n + 1 / (4 * n**2)) / (1 + 1 / n)
    np.testing.assert_allclose(rate.lower, centre - half, rtol=1e-9)
    np.testing.assert_allclose(rate.upper, centre + half, rtol=1e-9)
    # Default: equal-width bins over the data range, every value counted.
    default = vmsoft.binned_rate(x, r.astype(int), bins=7)
    assert default.counts.sum() == 5000 and default.out_of_range == 0
    np.testing.assert_allclose(
        default.edges, np.linspace(x.min(), x.max(), 8), rtol=1e-12, atol=1e-12
    )
    # Equal-count bins.
    quantile = vmsoft.binned_rate(x, r, bins=10, binning="quantile")
    assert np.all(np.abs(quantile.counts - 500) <= 1)
    with pytest.raises(ValueError, match=r"rearranged must have shape \(5000,\).*got \(4999,\)"):
        vmsoft.binned_rate(x, r[:-1])


def test_empty_bins_are_nan_and_records_are_read_only() -> None:
    rate = vmsoft.binned_rate([0.1, 0.2, 2.9], [True, False, False], edges=[0, 1, 2, 3])
    assert np.isnan(rate.rate[1]) and rate.counts[1] == 0
    assert rate.to_dict()["rate"][1] is None
    with pytest.raises(ValueError):
        rate.rate[0] = 1.0
    with pytest.raises(AttributeError):
        rate.counts = None
    with pytest.raises(AttributeError, match="no field"):
        _ = rate.density
    assert rate["events"].tolist() == [1, 0, 0]
    assert pickle.loads(pickle.dumps(rate)) == rate
    assert vmsoft.BinnedRate(rate.to_dict()) == rate


def test_histogram_matches_numpy() -> None:
    x = np.random.default_rng(2).gamma(2.0, size=3000)
    edges = np.linspace(0.0, 6.0, 13)
    h = vmsoft.histogram(x, edges=edges)
    counts, _ = np.histogram(x, edges)
    inside = counts.sum()
    np.testing.assert_array_equal(h.counts, counts)
    assert h.total == inside and h.out_of_range == 3000 - inside
    np.testing.assert_allclose(h.density, np.histogram(x[x <= 6], edges, density=True)[0])
    np.testing.assert_allclose(h.error, np.sqrt(counts) / (inside * 0.5))
    with pytest.raises(ValueError, match="none of"):
        vmsoft.histogram(x, edges=[100.0, 101.0])


def test_information_is_zero_for_a_flat_rate() -> None:
    x = np.arange(1000.0)
    r = np.arange(1000) % 10 == 0  # exactly 10 % in every block of 100
    info = vmsoft.information(x, r, bins=10)
    assert isinstance(info, vmsoft.Information)
    assert info.n == 1000 and info.excluded == 0
    assert info.mean_rate == 0.1
    assert abs(info.information) < 1e-15
    assert info.h_max == pytest.approx(entropy_bits(0.1), rel=1e-14)


def test_information_two_levels_exact() -> None:
    x = np.arange(1000.0)
    r = np.zeros(1000, dtype=bool)
    r[:500:10] = True  # p = 0.1 in the lower half
    r[500::2] = True  # p = 0.5 in the upper half
    expected = entropy_bits(0.3) - 0.5 * (entropy_bits(0.1) + entropy_bits(0.5))
    info = vmsoft.information(x, r, bins=2)
    assert info.mean_rate == pytest.approx(0.3)
    assert info.information == pytest.approx(expected, rel=1e-12)
    assert info.information_fraction == pytest.approx(expected / entropy_bits(0.3), rel=1e-12)
    # Finer bins over the same two levels carry the same information.
    assert vmsoft.information(x, r, bins=10).information == pytest.approx(expected, rel=1e-12)
    # information_of_rates with the exact per-cell rates agrees.
    rates = np.where(x < 500, 0.1, 0.5)
    assert vmsoft.information_of_rates(rates, 0.3) == pytest.approx(expected, rel=1e-12)


def test_percentile_ranks_match_scipy() -> None:
    x = np.round(np.random.default_rng(4).normal(size=200), 1)  # ties, and -0.0 == 0.0
    assert np.signbit(x[x == 0]).any()
    ranks = vmsoft.percentile_ranks(x)
    np.testing.assert_allclose(ranks, (stats.rankdata(x) - 1) / 199, rtol=1e-14)
    assert vmsoft.percentile_ranks([3.0]).tolist() == [0.5]
    by_rank = vmsoft.rate_by_percentile(x, x > 0.5, bins=4)
    assert by_rank.counts.sum() == 200
    assert by_rank.rate[0] == 0.0 and by_rank.rate[-1] > 0.5
    # NaN was ranked as the largest value.
    with pytest.raises(ValueError, match="x must be finite, got nan at index 1"):
        vmsoft.percentile_ranks([1.0, np.nan, 2.0])
    with pytest.raises(ValueError, match="finite"):
        vmsoft.rate_by_percentile([1.0, np.nan, 2.0], [True, False, True])


# ---------------------------------------------------------------------------
# Isoconfigurational information
# ---------------------------------------------------------------------------


def test_isoconf_information_correction_beats_plug_in() -> None:
    rng = np.random.default_rng(5)
    n, m = 4000, 20
    p = np.where(rng.random(n) < 0.1, 0.3, 0.02)  # two kinds of cells
    k = rng.binomial(m, p)
    truth = entropy_bits(p.mean()) - entropy_bits(p).mean()
    info = vmsoft.isoconf_information(k, m)
    assert isinstance(info, vmsoft.IsoconfInformation)
    assert info.replicas == m and info.n_cells == n
    # The plug-in estimate, straight from the counts.
    plug_in = entropy_bits(k.sum() / (n * m)) - entropy_bits(k / m).mean()
    assert info.plug_in == pytest.approx(plug_in, rel=1e-12)
    assert info.mean_rate == pytest.approx(k.mean() / m, rel=1e-14)
    # Finite M biases the plug-in value up; the recommended one is closer.
    assert info.plug_in > truth
    assert abs(info.recommended_information - truth) < abs(info.plug_in - truth)
    assert info.plug_in_bias_estimate == pytest.approx(info.plug_in - info.recommended_information)
    # Counts of any shape are flattened.
    assert vmsoft.isoconf_information(k.reshape(40, 100), m) == info
    with pytest.raises(ValueError, match="replicas"):
        vmsoft.isoconf_information([0, 3], 2)
    with pytest.raises(ValueError, match="non-negative"):
        vmsoft.isoconf_information([0, -1], 2)
    # Cast to uint32, inf became 0 and 2**32 + 3 became 3.
    with pytest.raises(ValueError, match="finite"):
        vmsoft.isoconf_information([np.inf, 1], 20)
    with pytest.raises(ValueError, match="at most replicas = 20"):
        vmsoft.isoconf_information([2**32 + 3], 20)


# ---------------------------------------------------------------------------
# Correlations
# ---------------------------------------------------------------------------


def test_pearson_spearman_match_scipy() -> None:
    rng = np.random.default_rng(6)
    x = rng.normal(size=500)
    y = 0.6 * x + rng.normal(size=500)
    assert vmsoft.pearson(x, y) == pytest.approx(stats.pearsonr(x, y)[0], rel=1e-12)
    xt, yt = np.round(x), np.round(y, 1)  # ties, with -0.0 tied to 0.0
    assert np.signbit(xt[xt == 0]).any()
    assert vmsoft.spearman(xt, yt) == pytest.approx(stats.spearmanr(xt, yt)[0], rel=1e-12)
    assert math.isnan(vmsoft.pearson(x, np.ones(500)))
    assert math.isnan(vmsoft.spearman([1.0], [2.0]))
    with pytest.raises(ValueError, match="same length"):
        vmsoft.pearson(x, y[:-1])


def test_bootstrap_correlation() -> None:
    rng = np.random.default_rng(7)
    n = 400
    x = rng.normal(size=n)
    y = 0.5 * x + rng.normal(size=n)
    c = vmsoft.bootstrap_correlation(x, y, resamples=400, seed=3)
    assert isinstance(c, vmsoft.Correlation)
    assert c.kind == "pearson" and c.resamples == c.valid_resamples == 400
    assert c.value == pytest.approx(stats.pearsonr(x, y)[0], rel=1e-12)
    # Reproducible from the seed, and close to a NumPy bootstrap's spread.
    assert vmsoft.bootstrap_correlation(x, y, resamples=400, seed=3) == c
    draws = rng.integers(0, n, size=(2000, n))
    reference = np.std([np.corrcoef(x[d], y[d])[0, 1] for d in draws], ddof=1)
    assert c.bootstrap_error == pytest.approx(reference, rel=0.15)
    s = vmsoft.bootstrap_correlation(x, y, kind="spearman", resamples=50)
    assert s.value == pytest.approx(stats.spearmanr(x, y)[0], rel=1e-12)
    with pytest.raises(ValueError, match="pearson"):
        vmsoft.bootstrap_correlation(x, y, kind="kendall")


# ---------------------------------------------------------------------------
# Arrhenius
# ---------------------------------------------------------------------------


def rate_dict(edges: np.ndarray, counts: np.ndarray, events: np.ndarray) -> dict:
    bins = len(edges) - 1
    return {
        "edges": edges.tolist(),
        "centres": (0.5 * (edges[1:] + edges[:-1])).tolist(),
        "counts": [int(c) for c in counts],
        "events": [int(e) for e in events],
        "rate": [None] * bins,
        "error": [None] * bins,
        "lower": [None] * bins,
        "upper": [None] * bins,
        "out_of_range": 0,
    }


def test_arrhenius_recovers_sigma_and_delta_e() -> None:
    edges = np.linspace(-2.0, 2.0, 9)
    s = 0.5 * (edges[1:] + edges[:-1])
    sigma = -2.0 + 0.5 * s
    delta_e = 0.01 + 0.002 * s
    temperatures = np.array([0.004, 0.005, 0.007, 0.01])
    n = np.full(8, 10**12)
    rates = [rate_dict(edges, n, np.round(n * np.exp(sigma - delta_e / t))) for t in temperatures]
    fit = vmsoft.arrhenius(temperatures, rates)
    assert isinstance(fit, vmsoft.ArrheniusFit) and len(fit.bins) == 8
    np.testing.assert_allclose(fit.softness, s)
    np.testing.assert_allclose(fit.sigma, sigma, rtol=1e-6)
    np.testing.assert_allclose(fit.delta_e, delta_e, rtol=1e-6)
    assert np.all(fit.sigma_error > 0) and np.all(fit.delta_e_error > 0)
    assert all(b.temperatures_used == 4 for b in fit.bins)
    # All lines cross at 1/T0 with T0 = 0.002 / 0.5, ln P_R = -2 - 0.01 / T0.
    assert fit.onset_temperature == pytest.approx(0.004, rel=1e-5)
    assert fit.onset_log_rate == pytest.approx(-4.5, rel=1e-5)
    # Binned rates of the report's kind are accepted as well.
    assert vmsoft.arrhenius(temperatures, [vmsoft.BinnedRate(r) for r in rates]) == fit
    with pytest.raises(ValueError, match="two temperatures"):
        vmsoft.arrhenius(temperatures[:1], rates[:1])
    # Every bin was left unfitted, with no word of why.
    with pytest.raises(ValueError, match=r"two different temperatures, got 2 at 0\.004"):
        vmsoft.arrhenius([0.004, 0.004], rates[:2])


def test_weighted_linear_fit_matches_numpy() -> None:
    rng = np.random.default_rng(8)
    x = np.linspace(0, 1, 20)
    sigma = 0.05 + 0.1 * rng.random(20)
    y = 1.5 - 2.0 * x + sigma * rng.normal(size=20)
    fit = vmsoft.weighted_linear_fit(x, y, sigma)
    (slope, intercept), cov = np.polyfit(x, y, 1, w=1 / sigma, cov="unscaled")
    assert fit.slope == pytest.approx(slope, rel=1e-10)
    assert fit.intercept == pytest.approx(intercept, rel=1e-10)
    assert fit.slope_error == pytest.approx(math.sqrt(cov[0, 0]), rel=1e-8)
    assert fit.intercept_error == pytest.approx(math.sqrt(cov[1, 1]), rel=1e-8)


# ---------------------------------------------------------------------------
# Relaxation
# ---------------------------------------------------------------------------

D, DT = 0.01, 0.1


@pytest.fixture(scope="module")
def walks() -> np.ndarray:
    """Gaussian random walks: 400 cells, 300 frames, diffusion constant D."""
    rng = np.random.default_rng(9)
    steps = math.sqrt(2 * D * DT) * rng.standard_normal((299, 400, 2))
    start = rng.uniform(0, 20, size=(1, 400, 2))
    return np.concatenate([start, start + np.cumsum(steps, axis=0)])


def displacements(frames: np.ndarray, lag: int) -> np.ndarray:
    return np.linalg.norm(frames[lag:] - frames[:-lag], axis=-1)


def test_msd_of_random_walks(walks: np.ndarray) -> None:
    msd = vmsoft.mean_squared_displacement(walks, DT)
    assert isinstance(msd, vmsoft.Correlator)
    np.testing.assert_array_equal(msd.lag_frames, vmsoft.log_spaced_lags(299))
    np.testing.assert_allclose(msd.lag_times, msd.lag_frames * DT)
    np.testing.assert_array_equal(msd.origins, 300 - msd.lag_frames)
    exact = [np.mean(displacements(walks, lag) ** 2) for lag in msd.lag_frames]
    np.testing.assert_allclose(msd.values, exact, rtol=1e-12)
    short = msd.lag_frames <= 30
    np.testing.assert_allclose(msd.values[short], 4 * D * msd.lag_times[short], rtol=0.05)


@pytest.mark.parametrize("stride", [2, 7, 299])
def test_correlators_over_every_stride_th_origin(walks: np.ndarray, stride: int) -> None:
    lags = [1, 5, 40, 299]
    msd = vmsoft.mean_squared_displacement(walks, DT, lags=lags, origin_stride=stride)
    q = vmsoft.self_overlap(walks, DT, cutoff=0.2, lags=lags, origin_stride=stride)
    fs = vmsoft.self_intermediate_scattering(walks, DT, lags=lags, origin_stride=stride)
    for j, lag in enumerate(lags):
        d = displacements(walks, lag)[::stride]  # origins 0, s, 2s, ... with t0 + lag < F
        assert msd.origins[j] == q.origins[j] == fs.origins[j] == len(d)
        assert msd.values[j] == pytest.approx(np.mean(d**2), rel=1e-12)
        assert q.values[j] == pytest.approx(np.mean(d < 0.2), rel=1e-12)
        assert fs.values[j] == pytest.approx(np.mean(special.j0(2 * math.pi * d)), rel=1e-10)
    with pytest.raises(ValueError, match="origin_stride must be an integer >= 1"):
        vmsoft.mean_squared_displacement(walks, DT, origin_stride=0)


def test_overlap_and_scattering_of_random_walks(walks: np.ndarray) -> None:
    lags = [1, 2, 5, 10, 20, 40]
    t = np.array(lags) * DT
    a = 0.2
    q = vmsoft.self_overlap(walks, DT, cutoff=a, lags=lags)
    exact = [np.mean(displacements(walks, lag) < a) for lag in lags]
    np.testing.assert_allclose(q.values, exact, rtol=1e-12)
    np.testing.assert_allclose(q.values, 1 - np.exp(-(a**2) / (4 * D * t)), atol=0.02)
    k = 2 * math.pi
    fs = vmsoft.self_intermediate_scattering(walks, DT, k=k, lags=lags)
    exact = [np.mean(special.j0(k * displacements(walks, lag))) for lag in lags]
    np.testing.assert_allclose(fs.values, exact, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(fs.values, np.exp(-(k**2) * D * t), atol=0.02)
    # tau_alpha of F_s: exp(-k^2 D tau) = 1/e.
    full = vmsoft.self_intermediate_scattering(walks, DT)
    assert vmsoft.relaxation_time(full) == pytest.approx(1 / (k**2 * D), rel=0.05)
    assert vmsoft.relaxation_time(full, threshold=-0.5) is None  # J0 >= -0.403
    with pytest.raises(ValueError, match="lag 300"):
        vmsoft.self_overlap(walks, DT, lags=[300])


def test_log_spaced_lags() -> None:
    assert vmsoft.log_spaced_lags(0).tolist() == []
    assert vmsoft.log_spaced_lags(10, per_decade=4).tolist() == [1, 2, 3, 6, 10]
    lags = vmsoft.log_spaced_lags(5000)
    assert lags[0] == 1 and lags[-1] == 5000 and np.all(np.diff(lags) > 0)


def test_fractional_counts_are_refused_not_truncated() -> None:
    # bins=2.9 used 2 bins, lags=[1.9] lag 1.
    x = np.random.default_rng(0).normal(size=100)
    with pytest.raises(ValueError, match="bins must be an integer"):
        vmsoft.information(x, x > 0, bins=2.9)
    with pytest.raises(ValueError, match="bins must be an integer"):
        vmsoft.histogram(x, bins=True)
    frames = np.random.default_rng(1).uniform(0, 4, size=(5, 16, 2))
    with pytest.raises(ValueError, match=r"lags must be whole numbers, got 1\.9"):
        vmsoft.self_overlap(frames, 1.0, lags=[1.9])
    whole = vmsoft.self_overlap(frames, 1.0, lags=[1.0, 2])
    assert list(whole.lag_frames) == [1, 2]


@pytest.mark.parametrize("bins", [10**12, 2**64 - 1])
def test_absurd_bin_counts_are_refused_not_allocated(bins: int) -> None:
    # 10**12 bins asked for 8 TB and aborted the interpreter.
    x, rearranged = np.array([1.0, 2.0, 3.0]), np.array([True, False, True])
    for call in (
        lambda: vmsoft.binned_rate(x, rearranged, bins=bins),
        lambda: vmsoft.histogram(x, bins=bins),
        lambda: vmsoft.rate_by_percentile(x, rearranged, bins=bins),
    ):
        with pytest.raises(ValueError, match="between 1 and 10000000 bins"):
            call()


def test_log_spaced_lags_are_bounded_and_quick() -> None:
    with pytest.raises(ValueError, match="per_decade must be an integer between 0 and 1000"):
        vmsoft.log_spaced_lags(1000, 10**9)
    lags = vmsoft.log_spaced_lags(2**63 - 1)  # 2**64 - 1 ran for ever
    assert lags[-1] == 2**63 - 1
    assert len(lags) < 400 and np.all(np.diff(lags) > 0)
    with pytest.raises(ValueError, match="max_lag must be an integer between 0 and"):
        vmsoft.log_spaced_lags(2**64 - 1)
    dense = vmsoft.log_spaced_lags(1000, 1000)  # every lag up to about 430
    np.testing.assert_array_equal(dense[:430], np.arange(1, 431))
    assert dense[-1] == 1000 and np.all(np.diff(dense) > 0)


def test_t1_cells_beyond_int32_are_refused_not_wrapped() -> None:
    times = np.array([1.0])
    with pytest.raises(ValueError, match="within int32"):
        vmsoft.t1_participation(3, times, np.array([[0, 1, 2**32 + 2, 2**33]]))
    with pytest.raises(ValueError, match="within int32"):
        vmsoft.t1_participation(3, times, np.array([[0.0, 1.0, 2.0**32 + 2, 1.0]]))


def test_t1_cells_read_back_as_floats_are_indices_and_other_values_are_named() -> None:
    times = np.array([1.0, 2.0])
    cells = np.array([[0, 1, 2, 3], [2, 3, 0, -1]])
    as_ints = vmsoft.t1_participation(4, times, cells)
    as_floats = vmsoft.t1_participation(4, times, cells.astype(float))  # as np.loadtxt reads them
    np.testing.assert_array_equal(as_floats.start, as_ints.start)
    np.testing.assert_array_equal(as_floats.kept, as_ints.kept)
    with pytest.raises(ValueError, match="not whole numbers"):
        vmsoft.t1_participation(4, times, cells + 0.5)
    with pytest.raises(ValueError, match="not whole numbers"):
        vmsoft.t1_participation(4, times, np.where(cells == 3, np.nan, cells))
    with pytest.raises(ValueError, match="got dtype <U"):
        vmsoft.t1_participation(4, times, cells.astype(str))


def test_frames_without_cells_are_named_as_such() -> None:
    # They were dropped, and the error said there were no frames.
    with pytest.raises(ValueError, match=r"at least one cell, got shape \(3, 0, 2\)"):
        vmsoft.mean_squared_displacement(np.zeros((3, 0, 2)), 1.0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
@pytest.mark.parametrize(
    "call",
    [
        lambda u: vmsoft.hop_indicator(u, np.arange(len(u), dtype=float), 2.0),
        lambda u: vmsoft.self_overlap(u, 1.0),
        lambda u: vmsoft.self_intermediate_scattering(u, 1.0),
        lambda u: vmsoft.mean_squared_displacement(u, 1.0),
        lambda u: vmsoft.relaxation_functions(u, 1.0),
    ],
)
def test_non_finite_positions_are_named_not_averaged(call, bad: float) -> None:
    # A NaN gave NaN P_h and MSD values, and a cell that self_overlap
    # counted as moved.
    u = np.random.default_rng(3).normal(size=(12, 5, 2))
    u[7, 3, 1] = bad
    with pytest.raises(ValueError, match=r"cell 3 of frame 7 is at .*positions must be finite"):
        call(u)


def test_a_relaxation_time_needs_a_finite_threshold() -> None:
    walks = np.cumsum(np.random.default_rng(5).normal(0.0, 0.3, size=(40, 30, 2)), axis=0)
    c = vmsoft.self_overlap(walks, 1.0)
    assert vmsoft.relaxation_time(c, 0.5) is not None
    with pytest.raises(ValueError, match="threshold must be finite, got nan"):
        vmsoft.relaxation_time(c, float("nan"))


def test_t1_logs_out_of_order_and_empty_windows_are_refused() -> None:
    cells = [[0, 1, 2, 3], [1, 2, 3, 4]]
    with pytest.raises(ValueError, match="event 1 at time 1 comes before event 0 at 2"):
        vmsoft.t1_participation(8, [2.0, 1.0], cells)
    p = vmsoft.t1_participation(8, [1.0, 2.0], cells)
    assert p.rearranging_at(0.5, (0.0, 4.0))[:5].all()
    with pytest.raises(ValueError, match=r"window \[4.0, 0.0\) is empty"):
        p.rearranging_at(10.0, (4.0, 0.0))
