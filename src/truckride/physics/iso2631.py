"""Whole-body vibration evaluation after ISO 2631-1:1997.

Frequency weightings (Annex A), third-octave bands, the band and PSD forms of the
weighted RMS (clause 6.4.2), comfort labels (Annex C.2.3), and the time-domain
quantities crest factor (clause 6.2.1), vibration dose value (clause 6.3.2), MTVV with the
1 s running RMS (clause 6.3.1), the clause 6.3.3 rule for when the basic method is not
enough, and the daily exposure of Directive 2002/44/EC.

Conventions: frequencies in Hz, accelerations in m/s^2, PSDs one-sided in
(m/s^2)^2/Hz unless said otherwise. Third-octave bands use the base-10 system:
exact centre 10^(n/10) Hz, edges centre * 10^(-+1/20) (IEC 61260-1; ISO 2631-1
Table 3 lists their nominal centres).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from numbers import Real

import numpy as np
import pandas as pd

from truckride.errors import ParameterError, unknown_name_error

__all__ = [
    "COMFORT_RANGES",
    "ISO2631_WK_TABLE",
    "WEIGHTINGS",
    "WeightingParams",
    "apply_weighting",
    "band_mean_square",
    "band_rms_table",
    "band_weighted_rms",
    "comfort_label",
    "ShockAssessment",
    "crest_factor",
    "daily_exposure",
    "mtvv",
    "needs_vdv",
    "running_rms",
    "shock_assessment",
    "overall_mean_square",
    "paper_band_mean_square",
    "third_octave_bands",
    "vdv",
    "weighted_rms",
    "weighting",
    "weighting_magnitude",
    "weighting_sos",
    "weighting_zpk",
]

SQRT2 = math.sqrt(2.0)
#: Half a third-octave band in base 10: edges are centre * 10^(-+1/20).
HALF_BAND = 10.0 ** (1.0 / 20.0)
#: Preferred (nominal) mantissas of the third-octave centres (IEC 61260-1, ISO 266).
_NOMINAL_MANTISSA = ("1", "1.25", "1.6", "2", "2.5", "3.15", "4", "5", "6.3", "8")


# --------------------------------------------------------------------------- validation
def _real_float(fld: str, value: object, *, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (Real, np.integer, np.floating)):
        raise ParameterError(fld, value, "a finite real number" + (" > 0" if positive else ""))
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0.0):
        raise ParameterError(fld, value, "a finite real number" + (" > 0" if positive else ""))
    return v


def _real_array(fld: str, values: object, *, allowed: str, ndim1: bool = False) -> np.ndarray:
    try:
        if np.iscomplexobj(values):
            raise TypeError
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(fld, values, f"real numbers (array-like), {allowed}") from None
    if ndim1 and arr.ndim != 1:
        raise ParameterError(fld, f"array of shape {arr.shape}", f"a 1-D array, {allowed}")
    if not np.isfinite(arr).all():
        first = arr[~np.isfinite(arr)].flat[0] if arr.ndim else float(arr)
        raise ParameterError(fld, float(first), f"finite values, {allowed}")
    return arr


def _grid(f: object, psd: object, psd_field: str = "psd") -> tuple[np.ndarray, np.ndarray]:
    """Validate a frequency grid and one-sided PSD values on it."""
    f = _real_array("f", f, allowed="ascending and >= 0 Hz", ndim1=True)
    if f.size < 2:
        raise ParameterError("f", f"{f.size} point(s)", "at least 2 frequencies")
    if f[0] < 0.0:
        raise ParameterError("f", float(f[0]), "frequencies >= 0 Hz")
    if not (np.diff(f) > 0.0).all():
        raise ParameterError("f", "non-ascending grid", "strictly ascending frequencies")
    psd = _real_array(psd_field, psd, allowed="one-sided PSD values >= 0", ndim1=True)
    if psd.shape != f.shape:
        raise ParameterError(psd_field, f"array of shape {psd.shape}", f"the shape of f, {f.shape}")
    if (psd < 0.0).any():
        raise ParameterError(psd_field, float(psd[psd < 0.0][0]), "one-sided PSD values >= 0")
    return f, psd


def _signal(fld: str, a: object) -> np.ndarray:
    a = _real_array(fld, a, allowed="a 1-D time history", ndim1=True)
    if a.size == 0:
        raise ParameterError(fld, "empty array", "a non-empty 1-D time history")
    return a


# --------------------------------------------------------------------------- weightings
@dataclass(frozen=True)
class WeightingParams:
    """Parameters of an ISO 2631-1 Annex A weighting (Table A.2), frequencies in Hz.

    ``f5 is None`` means no upward step (Hs = 1).
    """

    f1: float
    f2: float
    f3: float
    f4: float
    q4: float
    f5: float | None = None
    q5: float | None = None
    f6: float | None = None
    q6: float | None = None


#: ISO 2631-1:1997 Annex A, Table A.2 (docs/physics.md#iso-2631-1-weighting): Wk vertical
#: (z-axis, seated/standing/recumbent), Wd horizontal (x, y axes).
WEIGHTINGS: dict[str, WeightingParams] = {
    "Wk": WeightingParams(0.4, 100.0, 12.5, 12.5, 0.63, 2.37, 0.91, 3.35, 0.91),
    "Wd": WeightingParams(0.4, 100.0, 2.0, 2.0, 0.63),
}

#: ISO 2631-1:1997 Table 3, principal weighting Wk as factors (the standard
#: prints factor x 1000), keyed by nominal third-octave centre in Hz. The Annex A
#: filter reproduces every entry to within one unit of its last printed digit
#: (<= 0.28 %) when evaluated at the *nominal* centres, but misses by up to 1.8 %
#: (0.125, 0.16, 80 Hz) at the exact centres 10^(n/10): the table was evidently
#: computed at the nominal frequencies (tests/test_iso2631.py checks both).
ISO2631_WK_TABLE: dict[float, float] = {
    0.1: 0.0312, 0.125: 0.0486, 0.16: 0.0790, 0.2: 0.121, 0.25: 0.182, 0.315: 0.263,
    0.4: 0.352, 0.5: 0.418, 0.63: 0.459, 0.8: 0.477, 1.0: 0.482, 1.25: 0.484,
    1.6: 0.494, 2.0: 0.531, 2.5: 0.631, 3.15: 0.804, 4.0: 0.967, 5.0: 1.039,
    6.3: 1.054, 8.0: 1.036, 10.0: 0.988, 12.5: 0.902, 16.0: 0.768, 20.0: 0.636,
    25.0: 0.513, 31.5: 0.405, 40.0: 0.314, 50.0: 0.246, 63.0: 0.186, 80.0: 0.132,
}


def _params(kind: object) -> tuple[str, WeightingParams]:
    if isinstance(kind, str):
        for name, p in WEIGHTINGS.items():
            if kind.strip().lower() == name.lower():
                return name, p
    raise unknown_name_error("kind", str(kind), WEIGHTINGS)


def weighting(f, kind: str = "Wk") -> np.ndarray:
    """Complex frequency weighting H(j 2 pi f) of ISO 2631-1:1997 Annex A.

    H = Hh Hl Ht Hs with s = j 2 pi f, w_i = 2 pi f_i (Annex A.2, eqs. A.1-A.4):

    - band limiting, high pass:  Hh = s^2 / (s^2 + sqrt2 w1 s + w1^2)
    - band limiting, low pass:   Hl = 1 / (1 + sqrt2 s/w2 + s^2/w2^2)
    - a-v transition:            Ht = (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)
    - upward step:               Hs = (w5/w6)^2 (1 + s/(Q5 w5) + s^2/w5^2)
                                               / (1 + s/(Q6 w6) + s^2/w6^2)

    Parameters
    ----------
    f : array_like
        Frequency in Hz, >= 0.
    kind : {"Wk", "Wd"}
        Weighting (case-insensitive).

    Returns
    -------
    ndarray of complex
        H at each frequency (shape of ``f``).
    """
    _, p = _params(kind)
    f = _real_array("f", f, allowed=">= 0 Hz")
    if (f < 0.0).any():
        raise ParameterError("f", float(f[f < 0.0].flat[0]) if f.ndim else float(f), "frequencies >= 0 Hz")
    s = 2j * math.pi * f
    w1, w2, w3, w4 = (2.0 * math.pi * x for x in (p.f1, p.f2, p.f3, p.f4))
    h = s**2 / (s**2 + SQRT2 * w1 * s + w1**2)
    h = h / (1.0 + SQRT2 * s / w2 + (s / w2) ** 2)
    h = h * (1.0 + s / w3) / (1.0 + s / (p.q4 * w4) + (s / w4) ** 2)
    if p.f5 is not None:
        w5, w6 = 2.0 * math.pi * p.f5, 2.0 * math.pi * p.f6
        h = h * (w5 / w6) ** 2 * (1.0 + s / (p.q5 * w5) + (s / w5) ** 2) / (
            1.0 + s / (p.q6 * w6) + (s / w6) ** 2
        )
    return h


def weighting_magnitude(f, kind: str = "Wk") -> np.ndarray:
    """|H(j 2 pi f)| of :func:`weighting` (ISO 2631-1 Annex A)."""
    return np.abs(weighting(f, kind))


def weighting_zpk(kind: str = "Wk") -> tuple[np.ndarray, np.ndarray, float]:
    """Analogue zeros, poles (rad/s) and gain of the weighting (ISO 2631-1 Annex A).

    Same H(s) as :func:`weighting`, factored: Hh = s^2/(s^2 + sqrt2 w1 s + w1^2),
    Hl = w2^2/(s^2 + sqrt2 w2 s + w2^2), Ht = (w4^2/w3)(s + w3)/(s^2 + w4/Q4 s + w4^2),
    Hs = (s^2 + w5/Q5 s + w5^2)/(s^2 + w6/Q6 s + w6^2).
    """
    _, p = _params(kind)
    w1, w2, w3, w4 = (2.0 * math.pi * x for x in (p.f1, p.f2, p.f3, p.f4))
    zeros = [0.0, 0.0, -w3]
    poles = list(np.roots([1.0, SQRT2 * w1, w1**2]))
    poles += list(np.roots([1.0, SQRT2 * w2, w2**2]))
    poles += list(np.roots([1.0, w4 / p.q4, w4**2]))
    gain = w2**2 * w4**2 / w3
    if p.f5 is not None:
        w5, w6 = 2.0 * math.pi * p.f5, 2.0 * math.pi * p.f6
        zeros += list(np.roots([1.0, w5 / p.q5, w5**2]))
        poles += list(np.roots([1.0, w6 / p.q6, w6**2]))
    return np.asarray(zeros, dtype=complex), np.asarray(poles, dtype=complex), float(gain)


def weighting_sos(kind: str, fs: float) -> np.ndarray:
    """Digital weighting filter (second-order sections) by the bilinear transform.

    The analogue H(s) of :func:`weighting_zpk` is mapped with s = 2 fs (z-1)/(z+1)
    (scipy.signal.bilinear_zpk), without prewarping. The digital response at f
    then equals the analogue one at f_a = (fs/pi) tan(pi f/fs), a relative
    frequency error of about (pi f/fs)^2/3: 0.08 % at f = fs/60, 0.8 % at
    f = fs/20. The magnitude error is that times the local log-log slope of
    |W| (|slope| <= ~2), so use fs >= 20x the highest frequency of interest
    for about 1 % (e.g. fs >= 1600 Hz for the full 0.5-80 Hz range).

    Parameters
    ----------
    kind : {"Wk", "Wd"}
    fs : float
        Sample rate in Hz; must be >= 2 f2 = 200 Hz so that the band-limiting
        low pass at f2 = 100 Hz lies below the Nyquist frequency.

    Returns
    -------
    ndarray, shape (n_sections, 6)
        For scipy.signal.sosfilt.
    """
    name, p = _params(kind)
    fs = _real_float("fs", fs)
    if fs < 2.0 * p.f2:
        raise ParameterError("fs", fs, f">= 2 * f2 = {2.0 * p.f2:g} Hz for weighting {name}")
    # Imported here: scipy.signal takes about 2 s to import, which every process that only
    # evaluates the frequency-domain weighting (a grid or NLP worker, the CLI) would pay.
    from scipy import signal

    z, pl, k = weighting_zpk(name)
    zd, pd_, kd = signal.bilinear_zpk(z, pl, k, fs)
    return signal.zpk2sos(zd, pd_, kd)


def apply_weighting(a, fs: float, kind: str = "Wk") -> np.ndarray:
    """Frequency-weight an acceleration time history (ISO 2631-1 clause 6.4.1).

    Filters ``a`` (1-D, m/s^2, uniform sample rate ``fs`` Hz) through
    :func:`weighting_sos` with zero initial state (scipy.signal.sosfilt). The
    0.4 Hz band-limiting high pass settles with a time constant of about
    1/(sqrt2/2 * 2 pi 0.4 Hz) = 0.56 s: discard the first few seconds.
    """
    from scipy import signal

    a = _signal("a", a)
    return signal.sosfilt(weighting_sos(kind, fs), a)


# --------------------------------------------------------------------------- bands
def _nominal(n: int) -> float:
    """Nominal (preferred) centre of third-octave band n, Hz."""
    return float(f"{_NOMINAL_MANTISSA[n % 10]}e{n // 10}")


def third_octave_bands(f_min: float, f_max: float) -> pd.DataFrame:
    """Base-10 third-octave bands whose centre lies within [f_min, f_max] Hz.

    Band n has the exact centre 10^(n/10) Hz and edges 10^((2n -+ 1)/20) Hz
    (IEC 61260-1 base-10 bands as used by ISO 2631-1), so adjacent bands touch
    exactly. A band is selected when its exact *or* its nominal centre lies in
    [f_min, f_max], so nominal limits such as 50 Hz (exact centre 50.12 Hz)
    include their band.

    Returns
    -------
    pandas.DataFrame
        Columns ``index`` (n), ``nominal``, ``centre``, ``lower``, ``upper`` (Hz).
    """
    f_min = _real_float("f_min", f_min)
    f_max = _real_float("f_max", f_max)
    if not f_min < f_max:
        raise ParameterError("f_max", f_max, f"> f_min = {f_min!r} Hz")
    n_lo = math.floor(10.0 * math.log10(f_min)) - 1
    n_hi = math.ceil(10.0 * math.log10(f_max)) + 1
    rows = []
    for n in range(n_lo, n_hi + 1):
        centre, nominal = 10.0 ** (n / 10.0), _nominal(n)
        if f_min <= centre <= f_max or f_min <= nominal <= f_max:
            rows.append((n, nominal, centre, 10.0 ** ((2 * n - 1) / 20.0), 10.0 ** ((2 * n + 1) / 20.0)))
    return pd.DataFrame(rows, columns=["index", "nominal", "centre", "lower", "upper"]).astype(
        {"index": int}
    )


def _band_edges(bands: object) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(bands, pd.DataFrame):
        if not {"lower", "upper"} <= set(bands.columns):
            raise ParameterError("bands", list(bands.columns), "a DataFrame with columns lower, upper")
        lo, hi = bands["lower"].to_numpy(float), bands["upper"].to_numpy(float)
    else:
        arr = _real_array("bands", bands, allowed="an (n, 2) array of (lower, upper) in Hz")
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ParameterError("bands", f"array of shape {arr.shape}", "an (n, 2) array of (lower, upper) in Hz")
        lo, hi = arr[:, 0], arr[:, 1]
    if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo > 0).all() and (hi > lo).all()):
        raise ParameterError("bands", "edges", "finite edges with 0 < lower < upper for every band")
    return lo, hi


def _log_mean(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Logarithmic mean (v - u)/ln(v/u) of positive u, v; u where u == v."""
    big, small = np.maximum(u, v), np.minimum(u, v)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.log(small / big)  # <= 0, so exp(t) cannot overflow
        ratio = np.where(t < 0.0, np.expm1(t) / np.where(t < 0.0, t, 1.0), 1.0)
    return big * ratio


class _Integrator:
    """Exact integrals of the log-log (piecewise power-law) interpolant of a PSD.

    On a segment [f_i, f_i+1] with both ends and both PSD values > 0 the PSD is
    taken as y_i (f/f_i)^k, whose integral is ln(f_i+1/f_i) * LM(f_i y_i, f_i+1 y_i+1)
    with LM the logarithmic mean (exact for any power law, e.g. road inputs
    and the asymptotes of transfer functions). Where an end is zero (f = 0 or
    PSD = 0) the segment is linear (trapezoid). Integrals between arbitrary
    points use the same interpolant, so partial segments at band edges are exact
    for it too.
    """

    def __init__(self, f: np.ndarray, y: np.ndarray):
        self.f, self.y = f, y
        self.loglog = (f[:-1] > 0) & (y[:-1] > 0) & (y[1:] > 0)
        seg = self._segment(np.arange(f.size - 1), f[1:])
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])

    def _segment(self, i: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Integral from f[i] to x (f[i] <= x <= f[i+1]) and the value at x."""
        f0, f1, y0, y1 = self.f[i], self.f[i + 1], self.y[i], self.y[i + 1]
        ll = self.loglog[i]
        out = np.empty(np.shape(x))
        # linear segments
        lin = ~ll
        if lin.any():
            frac = (x[lin] - f0[lin]) / (f1[lin] - f0[lin])
            yx = y0[lin] + frac * (y1[lin] - y0[lin])
            out[lin] = 0.5 * (y0[lin] + yx) * (x[lin] - f0[lin])
        if ll.any():
            lr = np.log(f1[ll] / f0[ll])
            k = np.log(y1[ll] / y0[ll]) / lr
            lx = np.log(x[ll] / f0[ll])
            yx = y0[ll] * np.exp(k * lx)
            out[ll] = lx * _log_mean(f0[ll] * y0[ll], x[ll] * yx)
        return out

    def cumulative(self, x: np.ndarray) -> np.ndarray:
        """Integral from f[0] to x, with x clipped to the grid."""
        x = np.clip(x, self.f[0], self.f[-1])
        i = np.clip(np.searchsorted(self.f, x, side="right") - 1, 0, self.f.size - 2)
        return self.cum[i] + self._segment(i, x)


def band_mean_square(f, psd, bands) -> np.ndarray:
    """Mean square in each band: integral of a one-sided PSD over [lower, upper].

    The PSD is interpolated piecewise as a power law (linear in log-log; linear
    where a value or frequency is zero) and that interpolant is integrated
    exactly, also over the partial segments at the band edges. Bands partly
    outside the grid are integrated over the overlap only (0 without overlap).

    Parameters
    ----------
    f : array_like
        Frequency grid, Hz, strictly ascending, >= 0.
    psd : array_like
        One-sided PSD on ``f``, X^2/Hz, >= 0.
    bands : pandas.DataFrame or array_like
        :func:`third_octave_bands` output (columns lower, upper) or an (n, 2)
        array of (lower, upper) in Hz.

    Returns
    -------
    ndarray
        Mean square per band, X^2.
    """
    f, psd = _grid(f, psd)
    lo, hi = _band_edges(bands)
    integ = _Integrator(f, psd)
    return np.maximum(integ.cumulative(hi) - integ.cumulative(lo), 0.0)


def overall_mean_square(f, psd) -> float:
    """Integral of a one-sided PSD over the whole grid (integrator of :func:`band_mean_square`)."""
    f, psd = _grid(f, psd)
    return float(_Integrator(f, psd).cum[-1])


def paper_band_mean_square(
    psd: Callable[[np.ndarray], np.ndarray], centres, edges: str = "paper"
) -> np.ndarray:
    """Band mean squares by the paper's three-point trapezoid (Walhekar & Burande eq. 13).

        dE = (G(f2) + G(fc))/2 (f2 - fc) + (G(fc) + G(f1))/2 (fc - f1)

    The paper writes eq. 13 in omega with S(omega) per rad/s; since
    d omega = 2 pi df and G(f) = 2 pi S(omega), the Hz form above gives the
    same number.

    Parameters
    ----------
    psd : callable
        f (1-D ndarray, Hz) -> one-sided PSD in X^2/Hz (same shape); called once
        with all 3 * len(centres) points.
    centres : array_like or pandas.DataFrame
        Band centres fc in Hz, or :func:`third_octave_bands` output (its
        ``centre`` column).
    edges : {"paper", "standard"}
        "paper": the paper's eq. 12, f1 = 0.89 fc, f2 = 1.26 fc. 1.26 = 2^(1/3)
        is the next band's centre, so these bands overlap and overestimate.
        "standard": f1 = fc 10^(-1/20), f2 = fc 10^(1/20) (IEC 61260-1).

    Returns
    -------
    ndarray
        Mean square per band, X^2.
    """
    if not callable(psd):
        raise ParameterError("psd", type(psd).__name__, "a callable f [Hz] -> one-sided PSD [X^2/Hz]")
    if isinstance(centres, pd.DataFrame):
        if "centre" not in centres.columns:
            raise ParameterError("centres", list(centres.columns), "a DataFrame with a 'centre' column")
        centres = centres["centre"].to_numpy(float)
    fc = _real_array("centres", centres, allowed="centre frequencies > 0 Hz", ndim1=True)
    if (fc <= 0).any():
        raise ParameterError("centres", float(fc[fc <= 0][0]), "centre frequencies > 0 Hz")
    if edges == "paper":
        f1, f2 = 0.89 * fc, 1.26 * fc
    elif edges == "standard":
        f1, f2 = fc / HALF_BAND, fc * HALF_BAND
    else:
        raise unknown_name_error("edges", str(edges), ("paper", "standard"))
    pts = np.concatenate([f1, fc, f2])  # one 1-D call, as a grid evaluator expects
    try:
        g = np.broadcast_to(np.asarray(psd(pts), dtype=float), pts.shape).reshape(3, fc.size)
    except (TypeError, ValueError) as exc:
        raise ParameterError("psd", "callable result", f"real PSD values, shape {pts.shape} ({exc})") from None
    if not (np.isfinite(g).all() and (g >= 0).all()):
        raise ParameterError("psd", "callable result", "finite one-sided PSD values >= 0")
    g1, gc, g2 = g
    return 0.5 * (g2 + gc) * (f2 - fc) + 0.5 * (gc + g1) * (fc - f1)


# --------------------------------------------------------------------------- weighted RMS
def weighted_rms(f, acc_psd, kind: str = "Wk") -> float:
    """Frequency-weighted RMS from an acceleration PSD (ISO 2631-1 clause 6.4.2).

        a_w = sqrt( integral |W(f)|^2 G_a(f) df )

    with |W| from the Annex A filter (:func:`weighting`), integrated over the
    whole grid with the integrator of :func:`band_mean_square`; the band limits
    Hh, Hl are part of W.

    Parameters
    ----------
    f : array_like
        Frequency grid, Hz (ascending, >= 0).
    acc_psd : array_like
        One-sided acceleration PSD, (m/s^2)^2/Hz.
    kind : {"Wk", "Wd"}
    """
    f, acc_psd = _grid(f, acc_psd, "acc_psd")
    w2 = np.abs(weighting(f, kind)) ** 2
    return math.sqrt(overall_mean_square(f, w2 * acc_psd))


def band_rms_table(
    f, acc_psd, bands=None, kind: str = "Wk", weight_at: str = "exact"
) -> pd.DataFrame:
    """Per-band unweighted and weighted RMS (ISO 2631-1 clause 6.4.2).

    Parameters
    ----------
    f, acc_psd : array_like
        Frequency grid (Hz) and one-sided acceleration PSD ((m/s^2)^2/Hz).
    bands : pandas.DataFrame, optional
        Default ``third_octave_bands(0.5, 80)``: the 0.5-80 Hz range of
        ISO 2631-1 for health, comfort and perception (clause 1).
    kind : {"Wk", "Wd"}
    weight_at : {"exact", "nominal"}
        Where W_i is taken from the filter: at the exact band centre (default,
        consistent with the band edges) or at the nominal centre (reproduces
        ISO 2631-1 Table 3, see ``ISO2631_WK_TABLE``; differs by <= 0.8 % in
        0.5-63 Hz, 1.4 % at 80 Hz).

    Returns
    -------
    pandas.DataFrame
        The band columns plus ``mean_square`` ((m/s^2)^2), ``rms`` (a_i),
        ``weight`` (W_i) and ``weighted_rms`` (W_i a_i).
    """
    if weight_at not in ("exact", "nominal"):
        raise unknown_name_error("weight_at", str(weight_at), ("exact", "nominal"))
    if bands is None:
        bands = third_octave_bands(0.5, 80.0)
    if not isinstance(bands, pd.DataFrame) or "centre" not in bands.columns:
        raise ParameterError("bands", type(bands).__name__, "a DataFrame from third_octave_bands")
    ms = band_mean_square(f, acc_psd, bands)
    out = bands.reset_index(drop=True).copy()
    out["mean_square"] = ms
    out["rms"] = np.sqrt(ms)
    column = "centre" if weight_at == "exact" else "nominal"
    if column not in out.columns:
        raise ParameterError("bands", list(out.columns), f"a DataFrame with a {column!r} column")
    out["weight"] = weighting_magnitude(out[column].to_numpy(float), kind)
    out["weighted_rms"] = out["weight"] * out["rms"]
    return out


def band_weighted_rms(
    f, acc_psd, bands=None, kind: str = "Wk", weight_at: str = "exact"
) -> float:
    """Weighted RMS by the band method a_w = sqrt(sum_i (W_i a_i)^2) (ISO 2631-1 clause 6.4.2).

    W_i is the Annex A filter at the exact band centre (or the nominal one,
    ``weight_at="nominal"``); a_i the band RMS from :func:`band_mean_square`.
    See :func:`band_rms_table` for the arguments.
    """
    table = band_rms_table(f, acc_psd, bands, kind, weight_at)
    return float(math.sqrt(float(np.sum(table["weighted_rms"].to_numpy() ** 2))))


# --------------------------------------------------------------------------- comfort
#: ISO 2631-1:1997 Annex C.2.3 comfort reactions: (label, lower, upper) of a_w in
#: m/s^2, each range read as lower <= a_w < upper. The ranges overlap.
COMFORT_RANGES: tuple[tuple[str, float, float], ...] = (
    ("not uncomfortable", 0.0, 0.315),
    ("a little uncomfortable", 0.315, 0.63),
    ("fairly uncomfortable", 0.5, 1.0),
    ("uncomfortable", 0.8, 1.6),
    ("very uncomfortable", 1.25, 2.5),
    ("extremely uncomfortable", 2.0, math.inf),
)


def comfort_label(a_w: float) -> str:
    """Comfort reaction(s) for a weighted RMS a_w in m/s^2 (ISO 2631-1 Annex C.2.3).

    Returns every label whose range holds a_w, joined by " / " (the standard's
    ranges overlap), e.g. 0.55 -> "a little uncomfortable / fairly uncomfortable".
    """
    a = _real_float("a_w", a_w, positive=False)
    if a < 0.0:
        raise ParameterError("a_w", a_w, "a weighted RMS acceleration >= 0 m/s^2")
    return " / ".join(label for label, lo, hi in COMFORT_RANGES if lo <= a < hi)


# --------------------------------------------------------------------------- time domain
def vdv(a_w, fs: float) -> float:
    """Vibration dose value VDV = (integral a_w^4 dt)^(1/4), m/s^1.75 (ISO 2631-1 clause 6.3.2).

    Rectangle rule over the record: (sum a_w^4 / fs)^(1/4).

    Parameters
    ----------
    a_w : array_like
        Frequency-weighted acceleration, m/s^2 (1-D).
    fs : float
        Sample rate, Hz.
    """
    a = _signal("a_w", a_w)
    fs = _real_float("fs", fs)
    return float(np.sum(a**4) / fs) ** 0.25


def crest_factor(a_w) -> float:
    """Crest factor max|a_w| / rms(a_w) of a weighted acceleration (ISO 2631-1 clause 6.2.1)."""
    a = _signal("a_w", a_w)
    rms = math.sqrt(float(np.mean(a**2)))
    if rms == 0.0:
        raise ParameterError("a_w", "all zeros", "a signal with non-zero RMS")
    return float(np.max(np.abs(a))) / rms


def needs_vdv(crest: float) -> bool:
    """True where the crest factor exceeds 9 (ISO 2631-1 clauses 6.2.1, 6.3): the
    basic a_w may underestimate and VDV (clause 6.3.2) should be reported too."""
    c = _real_float("crest", crest, positive=False)
    if c < 0.0:
        raise ParameterError("crest", crest, "a crest factor >= 0 (max|a_w| / rms, normally >= 1)")
    return c > 9.0


# --------------------------------------------------------------------------- shocks and exposure
#: ISO 2631-1:1997 clause 6.3.3: the basic RMS method may underestimate the effect of
#: shocks when MTVV / a_w exceeds 1.5 or VDV / (a_w T^(1/4)) exceeds 1.75 (eqs. 7 and 8);
#: clause 6.2.1 adds a crest factor above 9.
MTVV_RATIO_LIMIT = 1.5
VDV_RATIO_LIMIT = 1.75
CREST_FACTOR_LIMIT = 9.0
#: Integration time of the running RMS for MTVV, s (ISO 2631-1 clause 6.3.1, tau = 1 s).
MTVV_TAU = 1.0
#: Directive 2002/44/EC Art. 3(2), whole-body vibration: daily exposure action and limit
#: values, A(8) in m/s^2 and VDV in m/s^1.75 (reference period 8 h).
EU_ACTION_A8, EU_LIMIT_A8 = 0.5, 1.15
EU_ACTION_VDV, EU_LIMIT_VDV = 9.1, 21.0
EIGHT_HOURS = 8 * 3600.0


def running_rms(a_w, fs: float, tau: float = MTVV_TAU) -> np.ndarray:
    """Running RMS with linear integration over the last ``tau`` s (ISO 2631-1 eq. 4).

    a_w(t0) = [ (1/tau) integral_{t0 - tau}^{t0} a_w(t)^2 dt ]^(1/2), by the rectangle rule on
    the samples; the first tau s use the samples available so far, still divided by tau
    (the standard's integral over a window that starts before the record, with a_w = 0 there).
    """
    a = _signal("a_w", a_w)
    fs = _real_float("fs", fs)
    tau = _real_float("tau", tau)
    n = max(int(round(tau * fs)), 1)
    c = np.concatenate([[0.0], np.cumsum(a * a)])
    i = np.arange(1, a.size + 1)
    window = c[i] - c[np.maximum(i - n, 0)]
    return np.sqrt(np.maximum(window, 0.0) / (n))


def mtvv(a_w, fs: float, tau: float = MTVV_TAU) -> float:
    """Maximum transient vibration value: the largest running RMS, tau = 1 s (ISO 2631-1 eq. 5)."""
    return float(np.max(running_rms(a_w, fs, tau)))


@dataclass(frozen=True)
class ShockAssessment:
    """ISO 2631-1 clause 6.3 measures of one weighted acceleration record.

    Attributes
    ----------
    a_w : float
        Weighted RMS over the record (m/s^2), clause 6.4.2.
    peak : float
        max |a_w(t)| (m/s^2).
    crest_factor : float
        peak / a_w, clause 6.2.1.
    vdv : float
        (integral a_w^4 dt)^(1/4) (m/s^1.75), clause 6.3.2.
    mtvv : float
        Maximum 1 s running RMS (m/s^2), clause 6.3.1.
    duration : float
        Record length T (s).
    mtvv_ratio, vdv_ratio : float
        MTVV / a_w and VDV / (a_w T^(1/4)), clause 6.3.3 eqs. 7 and 8.
    basic_method_sufficient : bool
        False when any of crest factor > 9, MTVV ratio > 1.5 or VDV ratio > 1.75: the
        standard then asks for MTVV or VDV besides a_w.
    """

    a_w: float
    peak: float
    crest_factor: float
    vdv: float
    mtvv: float
    duration: float
    mtvv_ratio: float
    vdv_ratio: float
    basic_method_sufficient: bool

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def shock_assessment(a_w, fs: float, tau: float = MTVV_TAU) -> ShockAssessment:
    """Crest factor, VDV, MTVV and the clause 6.3.3 rule for one weighted record a_w(t)."""
    a = _signal("a_w", a_w)
    fs = _real_float("fs", fs)
    rms = math.sqrt(float(np.mean(a * a)))
    if rms == 0.0:
        raise ParameterError("a_w", "all zeros", "a signal with non-zero RMS")
    T = a.size / fs
    peak = float(np.max(np.abs(a)))
    v, m = vdv(a, fs), mtvv(a, fs, tau)
    cf, mr, vr = peak / rms, m / rms, v / (rms * T**0.25)
    ok = not (cf > CREST_FACTOR_LIMIT or mr > MTVV_RATIO_LIMIT or vr > VDV_RATIO_LIMIT)
    return ShockAssessment(rms, peak, cf, v, m, T, mr, vr, ok)


def daily_exposure(a_w: float, vdv_value: float, duration_s: float, exposure_s: float = EIGHT_HOURS,
                   k: float = 1.0) -> dict:
    """Daily exposure of Directive 2002/44/EC from a record repeated for ``exposure_s``.

    A(8) = k a_w sqrt(T_exp / 8 h) (ISO 2631-1 clause 6.4.2 energy equivalence; k = 1.0 for the
    seated z axis, 1.4 for x and y) and VDV_exp = k VDV (T_exp / T)^(1/4) (clause 6.3.2: VDV
    adds as the fourth power over time). Returned with the Directive's action and limit values.
    """
    a = _real_float("a_w", a_w, positive=False)
    v = _real_float("vdv", vdv_value, positive=False)
    t = _real_float("duration_s", duration_s)
    te = _real_float("exposure_s", exposure_s)
    a8 = k * a * math.sqrt(te / EIGHT_HOURS)
    vdv_exp = k * v * (te / t) ** 0.25
    return {"A8": a8, "VDV_exposure": vdv_exp, "A8_action": a8 > EU_ACTION_A8, "A8_limit": a8 > EU_LIMIT_A8,
            "VDV_action": vdv_exp > EU_ACTION_VDV, "VDV_limit": vdv_exp > EU_LIMIT_VDV}
