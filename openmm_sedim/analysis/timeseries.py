"""Time-series reductions: stationarity detection, block-averaged means, periods and phase shifts.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from openmm_sedim.analysis.arrays import _as_array, _time


def _linfit(t: np.ndarray, y: np.ndarray):
    """Least-squares y = a + k t along axis 0 for y of shape (T, ...); returns k, a, stderr(k)."""
    T = len(t)
    tm = t.mean()
    dt = t - tm
    sxx = np.dot(dt, dt)
    ym = y.mean(axis=0)
    k = np.tensordot(dt, y - ym, axes=(0, 0)) / sxx
    a = ym - k * tm
    res = y - (a + k * t.reshape((T,) + (1,) * (y.ndim - 1)))
    if T > 2:
        s2 = np.sum(res * res, axis=0) / (T - 2)
        se = np.sqrt(s2 / sxx)
    else:
        se = np.full(np.shape(k), np.nan)
    return k, a, se


# ----------------------------------------------------------------------------- stationarity
#: Default relative tolerance of the running means of :func:`stationary_start` (used by
#: ``analyze`` and the B sweep alike): 5 % called the default run's still-growing U
#: stationary at t = 450 of 3000, and the B sweep's relaxing V at B = 195 stationary from
#: t = 3490, with a mean χ₂,z 12.84 ± 0.15 against 13.39 for the relaxed shape.
STATIONARY_RTOL = 0.01

#: Default z of the drift test of :func:`stationary_start`: the means of the two halves of
#: the stationary part may differ by at most this many standard errors of their
#: difference (≈ 95 % two-sided for a stationary series).
STATIONARY_DRIFT_Z = 2.0

#: Absolute floor of the drift test, as a fraction of the running-mean tolerance
#: ``atol + rtol·|m_end|``, so that a deterministic run whose tail still relaxes at
#: round-off (or 1e-6) level counts as stationary.
STATIONARY_DRIFT_FLOOR = 0.01


def _drifts(x: np.ndarray, k: int, z: float, floor: np.ndarray) -> bool:
    """True when the means of the two halves of ``x[k:]`` (T, K) differ beyond z σ + floor for any signal."""
    y = x[k:]
    h = len(y) // 2
    a, b = y[:h], y[h:]
    nb = min(5, h)
    if nb < 2:
        return False
    _, _, se_b = stationary_mean(b, n_blocks=nb)  # the later half's error for both: a trend in
    diff = np.abs(b.mean(axis=0) - a.mean(axis=0))  # the first half must not widen its own test
    return bool(np.any(diff > z * math.sqrt(2.0) * se_b + floor))


def stationary_start(series, window: int, rtol: float = STATIONARY_RTOL, atol=1e-6, min_windows: int = 2,
                     drift_z: float | None = STATIONARY_DRIFT_Z):
    """First frame from which a signal is steady, or None.

    Two tests, both on every signal:

    1. *running means*: every running mean over ``window`` frames starting at k' ≥ k
       lies within ``atol + rtol·|m_end|`` of m_end, the mean of the last window;
    2. *no drift* (unless ``drift_z`` is None): the means of the first and second half
       of frames k … T − 1 differ by at most ``drift_z`` standard errors of their
       difference (5-block standard errors of each half) plus
       :data:`STATIONARY_DRIFT_FLOOR` times the tolerance of test 1.  A slow relaxation
       passes test 1 long before its tail is flat; its mean over the tail is then biased
       by about half that difference, more than the block interval admits.  While
       test 2 fails, k moves one window later.

    At least ``min_windows·window`` frames must remain after k.

    Parameters
    ----------
    series : array_like (T,) or (T, K)
        K signals are tested together (the latest start of them is returned).
    window : int ≥ 1, frames.
    rtol : float, relative tolerance of test 1 (default :data:`STATIONARY_RTOL`)
    atol : float or array_like (K,), absolute tolerance of test 1 (per signal)
    min_windows : int
    drift_z : float or None (default :data:`STATIONARY_DRIFT_Z`)

    Returns
    -------
    int or None
    """
    x = _as_array(series, "series", ndim=(1, 2))
    if x.ndim == 1:
        x = x[:, None]
    T = x.shape[0]
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window: must be an integer >= 1, got {window!r}")
    if T < min_windows * window:
        return None
    cs = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    run = (cs[window:] - cs[:-window]) / window  # (T - window + 1, K)
    m_end = run[-1]
    tol = np.asarray(atol, dtype=np.float64) + rtol * np.abs(m_end)
    ok = np.all(np.abs(run - m_end) <= tol, axis=1)
    # First k such that ok[k:] all True.
    bad = np.flatnonzero(~ok)
    k = 0 if len(bad) == 0 else int(bad[-1]) + 1
    while T - k >= min_windows * window:
        if drift_z is None or not _drifts(x, k, float(drift_z), STATIONARY_DRIFT_FLOOR * tol):
            return k
        k += window
    return None


def stationary_mean(series, start: int = 0, n_blocks: int = 10, confidence: float = 0.66):
    """Mean of a stationary segment with a block-averaging confidence interval.

    The frames ``series[start:]`` are cut into ``n_blocks`` equal consecutive blocks
    (a remainder at the start is dropped); the standard error is the standard
    deviation of the block means / √n_blocks, and the half-width of the interval is
    that error times the Student-t quantile for n_blocks − 1 degrees of freedom at
    the two-sided ``confidence`` (default 0.66, the paper's 66 % interval).

    Parameters
    ----------
    series : (T,) or (T, K)

    Returns
    -------
    mean, half_width, stderr : float or ndarray (K,)
    """
    x = _as_array(series, "series", ndim=(1, 2))
    seg = x[start:]
    if not 2 <= n_blocks:
        raise ValueError(f"n_blocks: must be >= 2, got {n_blocks!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: must be in (0, 1), got {confidence!r}")
    nb = n_blocks if len(seg) >= n_blocks else len(seg)
    if nb < 2:
        m = seg.mean(axis=0) if len(seg) else np.full(x.shape[1:], np.nan)
        nan = np.full(np.shape(m), np.nan)
        return m, nan, nan
    size = len(seg) // nb
    seg = seg[len(seg) - nb * size:]
    blocks = seg.reshape((nb, size) + seg.shape[1:]).mean(axis=1)
    mean = seg.mean(axis=0)
    se = blocks.std(axis=0, ddof=1) / math.sqrt(nb)
    q = stats.t.ppf(0.5 + 0.5 * confidence, nb - 1)
    return mean, q * se, se


def period_autocorr(time, series, min_corr: float = 0.3, refine: bool = True):
    """Period of each signal from its autocorrelation (FFT), NaN if not periodic.

    Parameters
    ----------
    time : (T,), uniformly spaced (relative deviation < 1e-6).
    series : (T,) or (T, K)
    min_corr : float
        The maximum of the first positive lobe of the normalised autocorrelation
        after its first zero crossing must exceed this value to count as a period.

    refine : bool
        Refine the autocorrelation estimate P₀ by the maximum of a floating-mean
        Lomb–Scargle periodogram (variance explained by a least-squares sinusoid)
        on a fine frequency grid in [0.8, 1.25]/P₀ (the autocorrelation alone is
        biased by a few 0.1 % for records of a few periods).

    Returns
    -------
    period : float or ndarray (K,) [time]
        Lag of that maximum, refined by a parabola through the three points around
        it, then (``refine``) by the periodogram maximum.
    """
    x = _as_array(series, "series", ndim=(1, 2))
    one = x.ndim == 1
    if one:
        x = x[:, None]
    t = _time(time, x.shape[0])
    T = len(t)
    if T < 8:
        raise ValueError(f"series: need at least 8 frames, got {T}")
    dt = np.diff(t)
    if np.max(np.abs(dt - dt.mean())) > 1e-6 * dt.mean():
        raise ValueError("time: period detection needs uniformly spaced frames")
    h = dt.mean()
    y = x - x.mean(axis=0)
    nfft = 1 << int(math.ceil(math.log2(2 * T)))
    fy = np.fft.rfft(y, n=nfft, axis=0)
    ac = np.fft.irfft(fy * np.conj(fy), n=nfft, axis=0)[:T]
    ac = ac / (T - np.arange(T))[:, None]  # unbiased
    with np.errstate(invalid="ignore", divide="ignore"):
        ac = ac / ac[0]
    out = np.full(x.shape[1], np.nan)
    usable = T * 3 // 4  # avoid the noisy tail of the unbiased estimate
    for k in range(x.shape[1]):  # loop over signals (filaments), not frames
        a = ac[:usable, k]
        if not np.isfinite(a[0]):
            continue
        neg = np.flatnonzero(a < 0)
        if len(neg) == 0:
            continue
        # The first positive lobe after the first zero crossing holds the period.
        pos = np.flatnonzero(a[neg[0]:] > 0)
        if len(pos) == 0:
            continue
        p0 = neg[0] + pos[0]
        after = np.flatnonzero(a[p0:] < 0)
        p1 = p0 + after[0] if len(after) else usable
        m = p0 + int(np.argmax(a[p0:p1]))
        if a[m] < min_corr or m >= usable - 1 or m <= 0:
            continue
        y0, y1, y2 = a[m - 1], a[m], a[m + 1]
        den = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        p_ac = (m + shift) * h
        if refine:
            # Maximise the variance explained by a least-squares sinusoid c + a cos 2πft + b sin 2πft
            # (a floating-mean Lomb–Scargle periodogram) on a fine grid of f around 1/p_ac.
            f = np.linspace(0.8, 1.25, 901) / p_ac
            arg = 2 * np.pi * np.outer(f, t - t[0])
            C, S = np.cos(arg), np.sin(arg)
            C -= C.mean(axis=1, keepdims=True)
            S -= S.mean(axis=1, keepdims=True)
            cc, ss, cs = np.sum(C * C, 1), np.sum(S * S, 1), np.sum(C * S, 1)
            cy, sy = C @ y[:, k], S @ y[:, k]
            pw = (ss * cy * cy - 2 * cs * cy * sy + cc * sy * sy) / (cc * ss - cs * cs)
            j = int(np.argmax(pw))
            if 0 < j < len(f) - 1:
                y0, y1, y2 = pw[j - 1], pw[j], pw[j + 1]
                den = y0 - 2 * y1 + y2
                fj = f[j] + (0.5 * (y0 - y2) / den if den != 0 else 0.0) * (f[1] - f[0])
                p_ac = 1.0 / fj
        out[k] = p_ac
    return float(out[0]) if one else out


def phase_shifts(time, series, period: float) -> np.ndarray:
    """Phase of each signal's fundamental relative to signal 0, shape (K,) [rad] in (−π, π].

    φ_k = arg Σ_t (x_k(t) − x̄_k) e^{−2πi t/period} over the largest whole number of
    periods at the end of the data; returns φ_k − φ₀ wrapped.  Positive = signal k
    leads signal 0.  ``series``: (T, K).
    """
    x = _as_array(series, "series", ndim=(2,))
    t = _time(time, x.shape[0])
    P = float(period)
    if not (np.isfinite(P) and P > 0):
        raise ValueError(f"period: must be finite and > 0, got {period!r}")
    span = t[-1] - t[0]
    n_per = math.floor(span / P)
    if n_per < 1:
        raise ValueError(f"period: data span {span:g} is shorter than one period {P:g}")
    sel = t >= t[-1] - n_per * P
    ts, xs = t[sel], x[sel]
    xs = xs - xs.mean(axis=0)
    c = np.exp(-2j * np.pi * ts / P) @ xs
    ph = np.angle(c)
    return np.angle(np.exp(1j * (ph - ph[0])))
