"""Residual statistics of an identification fit (docs/model.md section 12): per-channel RMS and
lag-1 autocorrelation of measured minus model, over `predictions` dicts (t, z, phi, y, theta0
and their `_model` counterparts, NaN where a sample is missing)."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["fit_stats", "residual_acf1"]


def fit_stats(preds) -> dict:
    """RMS of each channel's residuals (measured - model) over the samples that have both,
    and their count."""
    out, n = {}, 0
    for k in ("z", "phi", "y", "theta0"):
        r = np.concatenate([p[k] - p[k + "_model"] for p in preds])
        r = r[np.isfinite(r)]
        if r.size:
            out[f"rms_{k}"] = float(np.sqrt(np.mean(r**2)))
            n += r.size
    out["n_samples"] = int(n)
    return out


def residual_acf1(preds) -> dict:
    """Lag-1 autocorrelation of each channel's residuals over consecutive samples of a log
    that both have one (docs/model.md section 12; see `jaxemu.analysis.identification`)."""
    out = {}
    for k in ("z", "phi", "y", "theta0"):
        a, b = [], []
        for p in preds:
            r = p[k] - p[k + "_model"]
            ok = np.isfinite(r[:-1]) & np.isfinite(r[1:])
            a.append(r[:-1][ok])
            b.append(r[1:][ok])
        a, b = np.concatenate(a), np.concatenate(b)
        if a.size > 2:
            a, b = a - a.mean(), b - b.mean()
            out[k] = float(np.sum(a * b) / math.sqrt(np.sum(a * a) * np.sum(b * b)))
    return out
