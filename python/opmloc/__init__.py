"""opmloc — localize every sensor of a wearable OPM array with the sensors' own coils.

All quantities are SI (m, T, A, s, rad). Layouts and couplings may be given as a file
path, as the parsed JSON document (dict), or (couplings) as returned by `couplings()`.
Bad input raises `opmloc.InputError`, a subclass of ValueError.

Example::

    import opmloc
    c = opmloc.couplings("true_layout.json", noise_density=200e-15, window=0.2)
    p = opmloc.localize("nominal_layout.json", c)
    p["position"]        # (N, 3) m
    p["axes"]            # (N, 3, 3): axes[i, k] is sensor i's k-th axis (x, y, z)
    p["covariance"]      # (N, 6, 6): (px, py, pz, rx, ry, rz), rotations about outer axes
"""
import functools
import json
import os

import numpy as np

from . import _core
from ._core import InputError


def _input_errors(fn):
    """Bad input raises InputError only: a TypeError, KeyError, IndexError, MemoryError,
    OverflowError or OSError from argument conversion or a malformed dict is re-raised as
    InputError naming the function (the original stays chained as __cause__)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except InputError:
            raise
        except (TypeError, ValueError, KeyError, IndexError, AttributeError, MemoryError, OverflowError,
                OSError, RuntimeError) as e:
            raise InputError(f"opmloc.{fn.__name__}: {type(e).__name__}: {e}") from e
    return wrapper

__all__ = ["couplings", "localize", "crb", "simulate", "demodulate", "read_raw", "InputError"]


def _document(obj, what):
    if isinstance(obj, (str, os.PathLike)):
        try:
            with open(obj) as f:
                return f.read()
        except OSError as e:
            raise InputError(f"{obj}: cannot open file for reading ({e.strerror})") from None
    if isinstance(obj, dict):
        if what == "couplings" and "format" not in obj and "coupling" in obj:
            obj = _couplings_document(obj)
        return json.dumps(obj, default=_np_default)
    raise InputError(f"{what}: expected a path or a dict, got {type(obj).__name__}")


def _np_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


def _couplings_document(c):
    ms = []
    for k, (s, r) in enumerate(zip(c["source"], c["receiver"])):
        m = {"source": s, "receiver": r, "coupling": np.asarray(c["coupling"][k]).tolist()}
        if c.get("sigma") is not None:
            m["sigma"] = np.asarray(c["sigma"][k]).tolist()
        ms.append(m)
    return {"format": "opmloc.couplings/1", "measurements": ms}


def _couplings_arrays(doc):
    ms = doc["measurements"]
    out = {"source": [m["source"] for m in ms], "receiver": [m["receiver"] for m in ms]}
    shapes = {np.shape(m["coupling"]) for m in ms}
    stack = (lambda v: np.array(v, dtype=float)) if len(shapes) == 1 else (lambda v: [np.array(x, float) for x in v])
    out["coupling"] = stack([m["coupling"] for m in ms])
    out["sigma"] = stack([m["sigma"] for m in ms]) if ms and all("sigma" in m for m in ms) else None
    out["document"] = doc
    return out


def _poses_arrays(doc):
    ss = doc["sensors"]
    n = len(ss)
    pos = np.full((n, 3), np.nan)
    axes = np.full((n, 3, 3), np.nan)
    cov = np.full((n, 6, 6), np.nan)
    for i, s in enumerate(ss):
        if s["status"] == "ok":
            pos[i] = s["position"]
            axes[i] = s["axes"]
            cov[i] = np.reshape(s["covariance"], (6, 6))
    return {"id": [s["id"] for s in ss], "status": [s["status"] for s in ss],
            "position": pos, "axes": axes, "covariance": cov,
            "position_std": np.sqrt(np.diagonal(cov[:, :3, :3], axis1=1, axis2=2)),
            "orientation_std": np.sqrt(np.diagonal(cov[:, 3:, 3:], axis1=1, axis2=2)),
            "summary": doc.get("summary", {}), "document": doc}


@_input_errors
def couplings(layout, *, model="exact", max_distance=0.20, noise_density=0.0, window=1.0, seed=1):
    """Couplings of every source->receiver pair of `layout` taken as truth.

    Returns a dict: source (P ids), receiver (P ids), coupling (P, n, m) in T, sigma
    (P, n, m) in T or None when noise-free.
    """
    doc = _core.couplings(_document(layout, "layout"), model, float(max_distance),
                          float(noise_density), float(window), int(seed))
    return _couplings_arrays(json.loads(doc))


@_input_errors
def localize(layout, couplings, *, method="joint", reference=None, calibrate="none"):
    """Estimate every sensor pose. Returns id, status, position (N, 3), axes (N, 3, 3),
    covariance (N, 6, 6), position_std, orientation_std, summary and the poses document.
    calibrate: "none", "gains" or "full" (the layout's tolerances are the priors)."""
    doc = _core.localize(_document(layout, "layout"), _document(couplings, "couplings"),
                         str(method), str(reference or ""), str(calibrate))
    return _poses_arrays(json.loads(doc))


@_input_errors
def crb(layout, *, noise_density=200e-15, window=1.0, max_distance=0.20, calibrate="none"):
    """Cramér-Rao bound of every sensor pose for `layout` taken as truth (Bayesian with
    calibrate="gains"|"full")."""
    doc = _core.crb(_document(layout, "layout"), float(noise_density), float(window), float(max_distance),
                    str(calibrate))
    return _poses_arrays(json.loads(doc))


@_input_errors
def simulate(layout, *, protocol="fdm", ambient="unshielded", duration_per_source=0.5, seed=1,
             noise_density=200e-15, sample_rate=2000.0, zone=0.20):
    """Simulated recording. Returns (samples (S, C) float64 in T, info dict = recording.json)."""
    samples, info = _core.simulate(_document(layout, "layout"), protocol, ambient,
                                   float(duration_per_source), int(seed), float(noise_density),
                                   float(sample_rate), float(zone))
    return samples, json.loads(info)


@_input_errors
def demodulate(samples, info):
    """Couplings (as couplings() returns) from a recording's samples and info dict."""
    doc = _core.demodulate(np.ascontiguousarray(samples, dtype=float), json.dumps(info))
    return _couplings_arrays(json.loads(doc))


@_input_errors
def read_raw(path):
    """A vendor recording read natively (what `opmloc demodulate` reads): a FIF raw file
    or a FIL/BIDS _meg.bin. Returns (samples (S, C) float64 in SI units, calibrated as MNE
    calibrates them; meta dict with names, sample_rate and, for FIF, format and skips)."""
    path = os.fspath(path)
    if path.endswith("_meg.bin"):
        samples, meta = _core.read_fil(path)
    else:
        samples, meta = _core.read_fif(path)
    return samples, json.loads(meta)
