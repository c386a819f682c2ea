"""opmloc — localize every sensor of a wearable OPM array with the sensors' own coils.

All quantities are SI (m, T, A, s, rad). Layouts, couplings and poses may be given as a
file path, as the parsed JSON document (dict), or as the dict an opmloc function
returned (``couplings()``, ``localize()``). Bad input raises `opmloc.InputError`, a
subclass of ValueError, whose message names the Python argument.

Functions: `layout`, `couplings`, `simulate`, `schedule`, `plan`, `demodulate`,
`read_raw`, `localize`, `crb`, `track`, `export`; `opmloc.mne` brings the poses into
MNE-Python and works on any mne.io.Raw (`demodulate`, `clean`, `track`).
Every function of this module (and `opmloc.mne.track`) takes ``verbose=`` as MNE does
(None, bool or a level name): at INFO
(the default) long work shows its progress on stderr when stderr is a terminal (a tqdm
bar when tqdm is installed); DEBUG shows it anywhere; WARNING or False mutes it.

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
import numbers
import os
import re
import sys

import numpy as np

from . import _core
from ._core import InputError
from ._version import __version__

__all__ = ["layout", "couplings", "simulate", "schedule", "plan", "demodulate", "read_raw", "localize", "crb", "track",
           "export", "InputError", "__version__"]

# "--noise-density: ..." (a library message written for the command line) -> "noise_density: ...".
_FLAG = re.compile(r"(?<![\w-])--([a-z][a-z0-9]*(?:-[a-z0-9]+)*)")


# Library option fields whose Python argument is named otherwise.
_ALIASES = re.compile(r"\bzone_radius\b")


def _python_names(msg):
    return _ALIASES.sub("zone", _FLAG.sub(lambda m: m.group(1).replace("-", "_"), msg))


def _input_errors(fn):
    """Bad input raises InputError only: a TypeError, KeyError, IndexError, MemoryError,
    OverflowError or OSError from argument conversion or a malformed dict is re-raised as
    InputError naming the function (the original stays chained as __cause__); command-line
    flags in a message become the Python argument names."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except InputError as e:
            msg = _python_names(str(e))
            if msg == str(e):
                raise
            raise InputError(msg) from None
        except (TypeError, ValueError, KeyError, IndexError, AttributeError, MemoryError, OverflowError,
                OSError, RuntimeError) as e:
            raise InputError(f"opmloc.{fn.__name__}: {type(e).__name__}: {_python_names(str(e))}") from e
    return wrapper


# --------------------------------------------------------------------------- arguments
_LEVELS = {"DEBUG": 10, "INFO": 20, "WARNING": 30, "ERROR": 40, "CRITICAL": 50}


def _level(verbose):
    """MNE's verbose: None (INFO), True (INFO), False (WARNING), a level name or int."""
    if verbose is None or verbose is True:
        return 20
    if verbose is False:
        return 30
    if isinstance(verbose, str) and verbose.upper() in _LEVELS:
        return _LEVELS[verbose.upper()]
    if isinstance(verbose, numbers.Integral):
        return int(verbose)
    raise InputError(f"verbose: expected None, a bool, an int or one of {', '.join(_LEVELS)}, got {verbose!r}")


class _Progress:
    """Progress of one long call on stderr: a tqdm bar when tqdm is installed, else a
    "[stage] NN%" line; shown at INFO when stderr is a terminal, at DEBUG anywhere."""

    def __init__(self, stage, verbose):
        level = _level(verbose)
        err = sys.stderr
        tty = err is not None and hasattr(err, "isatty") and err.isatty()
        self.on = err is not None and (level <= 10 or (level <= 20 and tty))
        self.stage, self.last, self.bar = stage, -1, None
        if not self.on:
            return
        try:
            from tqdm import tqdm
            self.bar = tqdm(total=100, desc=stage, file=err, unit="%", leave=False,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}")
        except ImportError:
            pass

    def callback(self):
        return self.update if self.on else None

    def update(self, fraction):
        pct = int(round(100 * min(max(float(fraction), 0.0), 1.0)))
        if pct == self.last:
            return
        if self.bar is not None:
            self.bar.update(pct - max(self.last, 0))
        else:
            sys.stderr.write(f"\r[{self.stage}] {pct:3d}%" + ("\n" if pct >= 100 else ""))
            sys.stderr.flush()
        self.last = pct

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
        elif self.on and 0 <= self.last < 100:
            sys.stderr.write("\n")


def _path(p, name):
    try:
        p = os.fsdecode(os.fspath(p))
    except TypeError:
        raise InputError(f"{name}: expected a path, got {type(p).__name__}") from None
    if "\0" in p:
        raise InputError(f"{name}: the path contains a NUL character")
    if not p:
        raise InputError(f"{name}: empty path")
    return p


def _optional_path(p, name):
    return "" if p is None else _path(p, name)


def _seed(seed, name="seed"):
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise InputError(f"{name}: expected a non-negative integer, got {seed!r}")
    if not 0 <= int(seed) < 2 ** 64:
        raise InputError(f"{name}: expected 0 <= {name} < 2**64, got {seed}")
    return int(seed)


def _number(x, name):
    if isinstance(x, (bool, complex, np.complexfloating)) or not isinstance(x, (numbers.Real, np.number)):
        raise InputError(f"{name}: expected a real number, got {x!r}")
    return float(x)


def _text(x, name):
    if not isinstance(x, str):
        raise InputError(f"{name}: expected a string, got {type(x).__name__}")
    if "\0" in x:
        raise InputError(f"{name}: contains a NUL character")
    return x


def _samples(x, name="samples"):
    """Real samples in T, (S, C) float64: no complex values, nothing beyond what an OPM
    can read (the recording reader's bound, 0.01 T); NaN marks a missing sample."""
    a = np.asarray(x)
    if np.iscomplexobj(a):
        raise InputError(f"{name}: complex values; expected real samples in T")
    if a.dtype.kind not in "biuf":
        raise InputError(f"{name}: expected a real numeric array, got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=float)
    if a.ndim != 2:
        raise InputError(f"{name}: expected a 2-D array (samples, channels), got shape {a.shape}")
    bad = np.abs(np.where(np.isnan(a), 0.0, a)) > _core.max_sample
    if bad.any():
        s, c = np.argwhere(bad)[0]
        raise InputError(f"{name}: sample {s}, channel {c}: {a[s, c]:g} T is not a magnetometer reading "
                         f"(beyond {_core.max_sample:g} T)")
    return a


def _document(obj, what):
    """JSON text of a path, a document dict or an opmloc result dict."""
    if isinstance(obj, (str, bytes, os.PathLike)):
        path = _path(obj, what)
        try:
            with open(path) as f:
                return f.read()
        except OSError as e:
            raise InputError(f"{what}: {path}: cannot open file for reading ({e.strerror})") from None
        except UnicodeDecodeError:
            raise InputError(f"{what}: {path}: not a text (JSON) file") from None
    if isinstance(obj, dict):
        for k, v in obj.items():  # the arrays form is cast to float below: a complex array refused first
            if isinstance(v, np.ndarray) and np.iscomplexobj(v):
                raise InputError(f"{what}.{k}: complex values (expected real numbers)")
        if what == "couplings" and "format" not in obj and "coupling" in obj:
            obj = _couplings_document(obj)
        elif "format" not in obj and isinstance(obj.get("document"), dict):
            obj = obj["document"]  # a localize() / crb() result
        try:
            return json.dumps(obj, default=_np_default, allow_nan=False)
        except (ValueError, TypeError):  # a NaN, an infinity or a complex value: named, on this path only
            _check_numbers(obj, what)
            raise
    raise InputError(f"{what}: expected a path or a dict, got {type(obj).__name__}")


def _check_numbers(obj, path, finite=True):
    """Every number of a document real (and finite), else InputError naming its key path
    (JSON has no NaN, and a complex value's imaginary part would be dropped silently).
    Walked only once json.dumps has refused the document."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            _check_numbers(v, f"{path}.{k}", finite)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _check_numbers(v, f"{path}[{i}]", finite)
    elif isinstance(obj, np.ndarray):
        if np.iscomplexobj(obj):
            raise InputError(f"{path}: complex values (expected real numbers)")
        if finite and obj.dtype.kind == "f" and not np.isfinite(obj).all():
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(obj))[0])
            raise InputError(f"{path}{''.join(f'[{i}]' for i in bad)}: {obj[bad]} is not a finite number")
        if obj.dtype == object:
            for i, v in enumerate(obj.tolist()):
                _check_numbers(v, f"{path}[{i}]", finite)
    elif isinstance(obj, (complex, np.complexfloating)):
        raise InputError(f"{path}: complex value {obj} (expected a real number)")
    elif finite and isinstance(obj, (float, np.floating)) and not np.isfinite(obj):
        raise InputError(f"{path}: {obj} is not a finite number")


def _np_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


# --------------------------------------------------------------------------- results
def _couplings_document(c):
    """opmloc.couplings/1 from a couplings() dict: each measurement's block is
    coupling[k, :rows, :cols] with (rows, cols) = shape[k] (the whole block without it)."""
    keys = [k for k in ("source", "receiver", "coupling", "sigma", "shape") if c.get(k) is not None]
    for k in ("source", "receiver", "coupling"):
        if k not in keys:
            raise InputError(f"couplings: {k}: missing (a couplings dict has source, receiver and coupling, "
                             "one entry per measurement; sigma and shape optional)")
    for k in keys:
        if isinstance(c[k], (str, bytes)) or not hasattr(c[k], "__len__"):
            raise InputError(f"couplings: {k}: expected one entry per measurement (a list or an array), "
                             f"got {type(c[k]).__name__}")
    lengths = {k: len(c[k]) for k in keys}
    if len(set(lengths.values())) > 1:
        raise InputError("couplings: source, receiver, coupling, sigma and shape must have one entry per "
                         "measurement, got lengths " + ", ".join(f"{k} {n}" for k, n in lengths.items()))
    shape = c.get("shape")
    ms = []
    for k, (s, r) in enumerate(zip(c["source"], c["receiver"])):
        def block(key):
            b = np.asarray(c[key][k], dtype=float)
            if shape is not None:
                n, m = (int(v) for v in shape[k])
                b = b[:n, :m]
            return b.tolist()
        m = {"source": s, "receiver": r, "coupling": block("coupling")}
        if c.get("sigma") is not None:
            m["sigma"] = block("sigma")
        ms.append(m)
    return {"format": "opmloc.couplings/1", "measurements": ms}


def _couplings_arrays(doc):
    ms = doc["measurements"]
    k = len(ms)
    shape = np.array([np.shape(m["coupling"]) for m in ms], dtype=int).reshape(k, 2)
    n, m = shape.max(axis=0) if k else (0, 0)

    def padded(key):
        a = np.full((k, n, m), np.nan)
        for i, x in enumerate(ms):
            a[i, :shape[i, 0], :shape[i, 1]] = x[key]
        return a

    has = lambda key: bool(ms) and all(key in x for x in ms)
    return {"source": [x["source"] for x in ms], "receiver": [x["receiver"] for x in ms],
            "coupling": padded("coupling"), "sigma": padded("sigma") if has("sigma") else None,
            "quadrature": padded("quadrature") if has("quadrature") else None,
            "shape": shape, "document": doc}


def _head_coils_arrays(doc):
    hs = doc.get("head_coils", [])
    k = len(hs)
    out = {"id": [h["id"] for h in hs], "label": [h.get("label") for h in hs],
           "status": [h.get("status", "ok") for h in hs], "position": np.full((k, 3), np.nan),
           "axis": np.full((k, 3), np.nan), "position_std": np.full((k, 3), np.nan)}
    for i, h in enumerate(hs):
        for key in ("position", "axis", "position_std"):
            if key in h:
                out[key][i] = h[key]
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
    dev_head = doc.get("device_to_head")
    return {"id": [s["id"] for s in ss], "status": [s["status"] for s in ss],
            "position": pos, "axes": axes, "covariance": cov,
            "position_std": np.sqrt(np.diagonal(cov[:, :3, :3], axis1=1, axis2=2)),
            "orientation_std": np.sqrt(np.diagonal(cov[:, 3:, 3:], axis1=1, axis2=2)),
            "head_coils": _head_coils_arrays(doc),
            "device_to_head": None if dev_head is None else np.asarray(dev_head, dtype=float),
            "diagnostics": doc.get("diagnostics", []),
            "summary": doc.get("summary", {}), "document": doc}


_POSES_RETURNS = """dict
        ``id`` (list of N str), ``status`` (list of N str: "ok" or the reason),
        ``position`` (N, 3) m, ``axes`` (N, 3, 3) with ``axes[i, k]`` sensor i's k-th
        axis in the output frame, ``covariance`` (N, 6, 6) over (px, py, pz, rx, ry, rz)
        in m and rad, ``position_std`` (N, 3) m, ``orientation_std`` (N, 3) rad (NaN rows
        for sensors that are not "ok"); ``head_coils``: dict of ``id``, ``label``,
        ``status`` (lists of K), ``position`` (K, 3) m, ``axis`` (K, 3), ``position_std``
        (K, 3) m; ``device_to_head``: (4, 4) output frame -> Neuromag head frame (m), or
        None without nasion, LPA and RPA coils; ``diagnostics`` (list of dicts),
        ``summary`` (dict, with ``opmloc_version``) and ``document`` (the opmloc.poses/1
        document, what ``opmloc.mne.make_info`` and ``export`` accept)."""


def _doc(fn):
    fn.__doc__ = fn.__doc__.replace("{POSES_RETURNS}", _POSES_RETURNS)
    return fn


# --------------------------------------------------------------------------- functions
@_input_errors
def layout(preset, *, external_sources=0, head_coils=0, head_guess=0.010, flex=0.004, tilt=np.deg2rad(8.0),
           seed=1, miscalibrate=None, verbose=None):
    """A built-in helmet: its nominal layout and a perturbed "true" one (``opmloc layout``).

    Parameters
    ----------
    preset : str
        ``"adult<N>"`` (tri-axial, N = 4..256, e.g. ``"adult32"``) or
        ``"adult<N>_single"`` (single-axis).
    external_sources : int
        Fixed tri-axial coil sets around the head (0 to 5).
    head_coils : int
        Head coils on the scalp (nasion, LPA, RPA, then the crown; 0 to 8).
    head_guess : float
        Error (m) of the head-coil positions written into the nominal layout.
    flex, tilt : float
        Standard deviation of the true sensors' displacement along the normal (m) and of
        their tilt (rad).
    seed : int
        Seed of the perturbation (a non-negative integer).
    miscalibrate : dict or str or None
        Draw the true sensors within tolerances, e.g. ``{"gain": 0.03, "moment": 0.03,
        "axis_deg": 2, "coil_axis_deg": 2}`` (written into both layouts).
    verbose : bool | str | int | None
        Verbosity, as in MNE.

    Returns
    -------
    nominal, truth : dict
        The two opmloc.layout/1 documents.

    Raises
    ------
    InputError
        Unknown preset or a value out of range.

    Examples
    --------
    >>> nominal, truth = opmloc.layout("adult16", head_coils=3, seed=4)
    >>> len(nominal["sensors"]), [h["label"] for h in nominal["head_coils"]]
    (16, ['nasion', 'lpa', 'rpa'])
    """
    _level(verbose)
    if isinstance(miscalibrate, dict):
        miscalibrate = ",".join(f"{k}={_number(v, 'miscalibrate.' + str(k))!r}" for k, v in miscalibrate.items())
    nominal, truth = _core.layout(_text(preset, "preset"), int(external_sources), int(head_coils),
                                  _number(head_guess, "head_guess"), _number(flex, "flex"), _number(tilt, "tilt"),
                                  _seed(seed), _text(miscalibrate or "", "miscalibrate"))
    return json.loads(nominal), json.loads(truth)


@_input_errors
def couplings(layout, *, model="exact", max_distance=0.20, noise_density=0.0, window=1.0, seed=1, verbose=None):
    """Couplings of every source -> receiver pair of `layout` taken as truth (``opmloc couplings``).

    Parameters
    ----------
    layout : str | os.PathLike | dict
        opmloc.layout/1 (path or document); its poses are taken as true.
    model : str
        ``"exact"`` (elliptic integrals) or ``"dipole"``.
    max_distance : float
        Only pairs within this distance (m).
    noise_density : float
        White noise (T/sqrt(Hz)) added to each entry, sigma = noise_density / sqrt(window).
    window : float
        Acquisition window per coupling (s).
    seed : int
        Seed of the noise (a non-negative integer).
    verbose : bool | str | int | None
        Verbosity, as in MNE.

    Returns
    -------
    dict
        ``source``, ``receiver`` (lists of P ids); ``coupling`` (P, n, m) T: rows the
        receiver's measure axes, columns the source's coils, padded with NaN beyond each
        measurement's own ``shape`` (head coils are n x 1 among n x 3 sensors);
        ``shape`` (P, 2) int: each measurement's (rows, columns); ``sigma`` (P, n, m) T
        or None when noise-free; ``quadrature`` (P, n, m) or None; ``document`` (the
        opmloc.couplings/1 document). ``localize`` accepts the dict as it is.

    Raises
    ------
    InputError
        A malformed layout or a value out of range (the message names the argument).

    Examples
    --------
    >>> c = opmloc.couplings("true.json", noise_density=200e-15, window=0.2, seed=3)
    >>> c["coupling"].shape          # (pairs, receiver axes, source coils)
    (56, 3, 3)
    """
    _level(verbose)
    doc = _core.couplings(_document(layout, "layout"), _text(model, "model"), _number(max_distance, "max_distance"),
                          _number(noise_density, "noise_density"), _number(window, "window"), _seed(seed))
    return _couplings_arrays(json.loads(doc))


@_doc
@_input_errors
def localize(layout, couplings, *, method="joint", reference=None, calibrate="none", loss="none", verbose=None):
    """Estimate every sensor's pose (and the head coils') from the couplings (``opmloc localize``).

    Parameters
    ----------
    layout : str | os.PathLike | dict
        The nominal opmloc.layout/1 (the prior; fixed sources anchor the frame).
    couplings : str | os.PathLike | dict
        opmloc.couplings/1 (path or document) or what ``couplings()`` /
        ``demodulate()`` return.
    method : str
        ``"joint"`` (one maximum-likelihood estimate from all couplings) or ``"patent"``.
    reference : str or None
        Anchor the result on this sensor id (its layout pose taken as exact).
    calibrate : str
        ``"none"``, ``"gains"`` or ``"full"`` (the layout's tolerances are the priors).
    loss : str
        Robust loss on each coupling's whitened residual norm, as ``--loss``: ``"none"``
        (least squares), ``"huber:K"``, ``"student:NU"`` (e.g. ``"student:4"``: outlier
        couplings' influence vanishes) or ``"cauchy:C"``; K and C in sigma units.
    verbose : bool | str | int | None
        Verbosity, as in MNE: progress of the solve on stderr.

    Returns
    -------
    {POSES_RETURNS}

    Raises
    ------
    InputError
        Malformed layout or couplings, an unknown method, reference, calibration or loss.

    Examples
    --------
    >>> p = opmloc.localize("nominal.json", opmloc.couplings("true.json"))
    >>> p["position"].shape, p["device_to_head"] is None
    ((32, 3), False)
    >>> info = opmloc.mne.make_info(p, sfreq=1000.0)   # dev_head_t from the head coils
    """
    with _Progress("localize", verbose) as bar:
        doc = _core.localize(_document(layout, "layout"), _document(couplings, "couplings"),
                             _text(method, "method"), _text(reference or "", "reference"),
                             _text(calibrate, "calibrate"), _text(loss, "loss"), bar.callback())
    return _poses_arrays(json.loads(doc))


@_doc
@_input_errors
def crb(layout, *, noise_density=200e-15, window=1.0, max_distance=0.20, calibrate="none", verbose=None):
    """Cramér-Rao bound of every sensor pose for `layout` taken as truth (``opmloc crb``).

    Parameters
    ----------
    layout : str | os.PathLike | dict
        opmloc.layout/1 taken as true.
    noise_density : float
        White noise density (T/sqrt(Hz)) of the couplings.
    window : float
        Acquisition window per coupling (s).
    max_distance : float
        Only pairs within this distance (m).
    calibrate : str
        ``"none"``, or ``"gains"`` / ``"full"`` for the Bayesian bound with the
        calibration unknown within the layout's tolerances.
    verbose : bool | str | int | None
        Verbosity, as in MNE.

    Returns
    -------
    {POSES_RETURNS}
        ``position`` is the true position; ``covariance`` the bound.

    Raises
    ------
    InputError
        A malformed layout or a value out of range.

    Examples
    --------
    >>> b = opmloc.crb("true.json", noise_density=200e-15, window=0.2)
    >>> b["position_std"].mean()     # m
    """
    _level(verbose)
    doc = _core.crb(_document(layout, "layout"), _number(noise_density, "noise_density"), _number(window, "window"),
                    _number(max_distance, "max_distance"), _text(calibrate, "calibrate"))
    return _poses_arrays(json.loads(doc))


@_input_errors
def simulate(layout, *, protocol="fdm", ambient="unshielded", duration_per_source=0.5, seed=1,
             noise_density=200e-15, sample_rate=2000.0, zone=0.20, motion=None, duration=None,
             allow_short_spans=False, verbose=None):
    """Simulated recording of the emission protocol on `layout` taken as truth (``opmloc simulate``).

    Parameters
    ----------
    layout : str | os.PathLike | dict
        opmloc.layout/1 taken as true.
    protocol : str
        ``"fdm"`` (carriers), ``"tdm"`` (one coil per slot) or ``"cdm"`` (codes).
    ambient : str
        ``"unshielded"``, ``"shielded"`` or ``"none"``.
    duration_per_source : float
        Emission per source (s).
    seed : int
        Seed of the noise (a non-negative integer).
    noise_density : float
        White noise per axis (T/sqrt(Hz)).
    sample_rate : float
        Hz.
    zone : float
        Emission zone (m): the receivers demodulated for each source.
    motion : str or None
        ``"nod"``, ``"shake"``, ``"drift"`` or ``"slip"``: the sensors (or the head) move;
        fixed sources and head coils then emit continuously.
    duration : float or None
        Total duration (s): with `motion` default 10 s; without, the sources' rotation is
        repeated to fill it (default: one rotation; shorter than one is refused).
    allow_short_spans : bool
        Record spans too short for their carriers (refused by default), as a recording
        made by another tool may hold them; ``demodulate`` then refuses them unless told
        otherwise.
    verbose : bool | str | int | None
        Verbosity, as in MNE: progress of the simulation on stderr.

    Returns
    -------
    samples : ndarray, shape (S, C)
        float64 in T, one column per channel (NaN: no reading).
    info : dict
        The recording's description (recording.json: channels, schedule, sample_rate).

    Raises
    ------
    InputError
        A malformed layout, an unknown protocol or motion, a value out of range.

    Examples
    --------
    >>> x, info = opmloc.simulate("true.json", duration_per_source=0.2, seed=2)
    >>> c = opmloc.demodulate(x, info)
    """
    if duration is not None and not _number(duration, "duration") > 0:
        raise InputError(f"duration: must be positive, got {duration!r}")
    with _Progress("simulate", verbose) as bar:
        samples, info = _core.simulate(_document(layout, "layout"), _text(protocol, "protocol"),
                                       _text(ambient, "ambient"), _number(duration_per_source, "duration_per_source"),
                                       _seed(seed), _number(noise_density, "noise_density"),
                                       _number(sample_rate, "sample_rate"), _number(zone, "zone"),
                                       _text(motion or "", "motion"),
                                       0.0 if duration is None else _number(duration, "duration"), bar.callback(),
                                       bool(allow_short_spans))
    return samples, json.loads(info)


@_input_errors
def plan(layout, *, target_position=100e-6, target_axis=np.deg2rad(0.1), calibrate="none", noise_density=200e-15,
         ambient="shielded", band=None, max_duration=0.0, output=None, verbose=None):
    """The shortest drive program that meets the targets (``opmloc plan``, docs/plan.md).

    Several sources emit at once, each coil on its own carrier; a spread subset of the
    sensors emits, the others only receive; the prediction is the Cramer-Rao bound of the
    program (Bayesian with the layout's tolerances when calibrating).

    Parameters
    ----------
    layout : str | os.PathLike | dict
        The nominal opmloc.layout/1.
    target_position : float
        RMS position bound to reach (m).
    target_axis : float
        RMS sensing-axis bound to reach (rad).
    calibrate : str
        ``"none"``, ``"gains"`` or ``"full"``: the bound of the calibrated problem.
    noise_density : float
        White noise per axis (T/sqrt(Hz)).
    ambient : str
        ``"shielded"``, ``"unshielded"`` or ``"none"`` (the guard at the line harmonics).
    band : tuple of float or None
        (lo, hi) Hz kept free of carriers (the brain band).
    max_duration : float
        > 0: the best bound within this many seconds instead.
    output : str or os.PathLike or None
        Also write the schedule file there (atomically).
    verbose : bool | str | int | None
        Verbosity, as in MNE.

    Returns
    -------
    dict
        The opmloc.schedule/1 document; ``plan`` holds the prediction (``duration`` s,
        ``rms_position`` m, ``rms_sensing_axis`` rad, ``targets_met``, ...).

    Raises
    ------
    InputError
        A malformed layout, a target or option out of range, an unwritable output.

    Examples
    --------
    >>> s = opmloc.plan("nominal.json", calibrate="full", output="plan.json")
    >>> s["plan"]["duration"], s["plan"]["rms_position"]
    """
    _level(verbose)
    lo, hi = (0.0, 0.0) if band is None else (_number(band[0], "band"), _number(band[1], "band"))
    doc = _core.plan(_document(layout, "layout"), _number(target_position, "target_position"),
                     _number(target_axis, "target_axis"), _text(calibrate, "calibrate"),
                     _number(noise_density, "noise_density"), _text(ambient, "ambient"), lo, hi,
                     _number(max_duration, "max_duration"), _optional_path(output, "output"))
    return json.loads(doc)


@_input_errors
def schedule(layout, *, protocol="fdm", ambient="none", duration_per_source=0.5, zone=0.20, sample_rate=2000.0,
             source_order=None, output=None, waveforms=None, waveform_rate=10000.0, verbose=None):
    """The drive program of an acquisition, opmloc.schedule/1 (``opmloc schedule``).

    Parameters
    ----------
    layout : str | os.PathLike | dict
        opmloc.layout/1.
    protocol : str
        ``"fdm"``, ``"tdm"`` or ``"cdm"``.
    ambient : str
        ``"none"``, ``"shielded"`` or ``"unshielded"`` (the carrier plan avoids the line).
    duration_per_source : float
        Emission per source (s).
    zone : float
        Emission zone (m).
    sample_rate : float
        Hz, the rate the plan is made for.
    source_order : list of str or None
        Source ids in emission order (default: the layout's order).
    output : str or os.PathLike or None
        Also write the schedule file there (atomically).
    waveforms : str or os.PathLike or None
        Directory: every coil's drive current (A) as a .npy column, and waveforms.json.
    waveform_rate : float
        Hz, sample rate of the waveforms.
    verbose : bool | str | int | None
        Verbosity, as in MNE.

    Returns
    -------
    dict
        The opmloc.schedule/1 document: ``spans`` (source, t_start, t_stop in s from the
        trigger, drives, off_slots), ``opmloc_version``.

    Raises
    ------
    InputError
        A malformed layout, an unknown protocol or source id, an unwritable output.

    Examples
    --------
    >>> s = opmloc.schedule("nominal.json", protocol="fdm", output="schedule.json")
    >>> s["spans"][0]["source"], s["spans"][-1]["t_stop"]
    """
    _level(verbose)
    order = [] if source_order is None else [_text(x, "source_order") for x in source_order]
    doc = _core.schedule(_document(layout, "layout"), _text(protocol, "protocol"), _text(ambient, "ambient"),
                         _number(duration_per_source, "duration_per_source"), _number(zone, "zone"),
                         _number(sample_rate, "sample_rate"), order, _optional_path(output, "output"),
                         _optional_path(waveforms, "waveforms"), _number(waveform_rate, "waveform_rate"))
    return json.loads(doc)


@_input_errors
def demodulate(samples, info, *, allow_short_spans=False, verbose=None):
    """Couplings from a recording's samples and description (``opmloc demodulate``).

    For any mne.io.Raw (a FIF file) use ``opmloc.mne.demodulate(raw, layout, schedule)``.

    Parameters
    ----------
    samples : array_like, shape (S, C)
        Real samples in T (NaN: no reading); complex values or values beyond 0.01 T
        are refused.
    info : dict
        The recording's description, as ``simulate()`` returns it (recording.json).
    allow_short_spans : bool
        Demodulate spans too short for their carriers (refused by default: their
        amplitudes cannot be told from the drift, ``opmloc demodulate
        --allow-short-spans``) with a warning instead.
    verbose : bool | str | int | None
        Verbosity, as in MNE: progress on stderr.

    Returns
    -------
    dict
        As ``couplings()`` returns: ``source``, ``receiver``, ``coupling`` (P, n, m) T,
        ``shape`` (P, 2), ``sigma`` (P, n, m) T (from the residuals), ``quadrature``,
        ``document``.

    Raises
    ------
    InputError
        Samples not matching `info`, complex or impossible samples, malformed `info`.

    Examples
    --------
    >>> x, info = opmloc.simulate("true.json", seed=2)
    >>> c = opmloc.demodulate(x, info)
    >>> p = opmloc.localize("nominal.json", c)
    """
    x = _samples(samples)
    if not isinstance(info, dict):
        raise InputError(f"info: expected the recording's dict (as simulate() returns), got {type(info).__name__}")
    with _Progress("demodulate", verbose) as bar:
        doc, notes = _core.demodulate(x, json.dumps(info, default=_np_default), bar.callback(),
                                      bool(allow_short_spans))
    _warn_all(notes)
    return _couplings_arrays(json.loads(doc))


def _warn_all(notes):
    """The demodulator's warnings (what the CLI prints as ``warning: ...``) as Python warnings."""
    import warnings
    for n in notes:
        warnings.warn(n, RuntimeWarning, stacklevel=4)  # _warn_all, the function, its wrapper, the caller


@_input_errors
def read_raw(path, *, verbose=None):
    """A vendor recording read natively (what ``opmloc demodulate`` reads).

    Parameters
    ----------
    path : str or os.PathLike
        A FIF raw file or a FIL/BIDS ``_meg.bin``.
    verbose : bool | str | int | None
        Verbosity, as in MNE.

    Returns
    -------
    samples : ndarray, shape (S, C)
        float64 in SI units, calibrated as MNE calibrates them.
    meta : dict
        ``names`` (C channel names), ``sample_rate`` (Hz); for FIF ``format``,
        ``first_sample`` and ``skips``; for FIL ``types`` and ``status``.

    Raises
    ------
    InputError
        An unreadable or malformed file.

    Examples
    --------
    >>> x, meta = opmloc.read_raw("sub-01_raw.fif")
    >>> x.shape[1] == len(meta["names"])
    True
    """
    _level(verbose)
    path = _path(path, "path")
    if path.endswith("_meg.bin"):
        samples, meta = _core.read_fil(path)
    else:
        samples, meta = _core.read_fif(path)
    return samples, json.loads(meta)


@_input_errors
def _track_options(window, hop, evolution, smooth, single_model, gate, init, q_position, q_rotation, jobs):
    """The tracker's options for _core (q None: the mode's default; jobs None: OPMLOC_JOBS, else 2)."""
    if isinstance(smooth, (str, bytes)) or isinstance(single_model, (str, bytes)):
        raise InputError("smooth, single_model: expected True or False")
    q = [float("nan") if v is None else _number(v, n) for v, n in ((q_position, "q_position"), (q_rotation, "q_rotation"))]
    return {"window": _number(window, "window"), "hop": _number(hop, "hop"), "evolution": _text(evolution, "evolution"),
            "smooth": bool(smooth), "single_model": bool(single_model), "gate": _number(gate, "gate"),
            "init": _text(init, "init"), "q_position": q[0], "q_rotation": q[1],
            "jobs": 0 if jobs is None else int(_number(jobs, "jobs"))}


def track(layout, recording, *, window=0.2, hop=0.1, evolution="auto", smooth=False, single_model=False, gate=0.9999,
          init="auto", q_position=None, q_rotation=None, jobs=None, output=None, head_pos=None, verbose=None):
    """Track moving sensors (and the head, with head coils) through a recording (``opmloc track``).

    Parameters
    ----------
    layout : str | os.PathLike | dict
        The nominal opmloc.layout/1 (the prior; fixed sources anchor the frame).
    recording : str | os.PathLike | tuple
        A recording directory (``opmloc simulate --output``), or ``(samples, info)`` as
        ``simulate()`` returns. For a FIF or FIL file (any mne.io.Raw) use
        ``opmloc.mne.track(raw, layout, schedule, trigger=...)``.
    window, hop : float
        Sliding demodulation window and the step between windows (s).
    evolution : str
        ``"cv"`` (constant velocity), ``"identity"`` (random walk) or ``"auto"``.
    smooth : bool
        Rauch-Tung-Striebel smoother over the whole recording (offline).
    single_model : bool
        Follow each sensor with the moving model alone (default with fixed sources: a
        moving, a steady and a still model, mixed; docs/tracking.md).
    gate : float
        Chi-square gate probability of the innovation, in (0, 1] (1: no gate).
    init : str
        ``"nominal"``, ``"batch"`` (joint solve of the first window) or ``"auto"``.
    q_position, q_rotation : float | None
        Process noise, both or neither: m^2/s^3 and rad^2/s^3 (cv) or m^2/s and
        rad^2/s (identity). None: the mode's default.
    jobs : int | None
        Threads over windows and sensor filters (None: OPMLOC_JOBS, else 2).
    output : str or os.PathLike or None
        Also write the track file (TSV) there.
    head_pos : str or os.PathLike or None
        Also write the head's motion in MNE's .pos format (needs nasion, LPA, RPA coils).
    verbose : bool | str | int | None
        Verbosity, as in MNE: progress on stderr.

    Returns
    -------
    dict
        ``time`` (W,) s; ``id`` (N sensor ids); ``position`` (W, N, 3) m; ``axes``
        (W, N, 3, 3) with ``axes[w, i, k]`` sensor i's k-th axis; ``covariance``
        (W, N, 6, 6) of (px, py, pz, rx, ry, rz) in m^2, m rad and rad^2, rotations about
        the layout frame's axes; ``status`` (W lists of N str); ``nis`` (W, N) and ``nis_dof``
        (W, N): the normalized innovation squared and its degrees of freedom;
        ``head_pos`` (H, 10): MNE's head-position rows (time, q1-q3, translation,
        goodness, error, velocity; what ``mne.chpi.read_head_pos`` returns), empty
        without head coils; ``mode``, ``seconds`` (compute time), ``duration`` (s).

    Raises
    ------
    InputError
        Malformed layout or recording, samples not matching it, a bad option.

    Examples
    --------
    >>> rec = opmloc.simulate("true.json", motion="slip", duration=2.0)
    >>> t = opmloc.track("nominal.json", rec)
    >>> t["position"].shape          # (windows, sensors, 3)
    """
    path, x, info = "", np.zeros((0, 0)), ""
    if isinstance(recording, tuple):
        if len(recording) != 2 or not isinstance(recording[1], dict):
            raise InputError("recording: expected a directory or (samples, info) as simulate() returns")
        x = _samples(recording[0], "recording[0]")
        info = json.dumps(recording[1], default=_np_default)
    else:
        path = _path(recording, "recording")
    with _Progress("track", verbose) as bar:
        return _core.track(_document(layout, "layout"), path, x, info,
                           _track_options(window, hop, evolution, smooth, single_model, gate, init, q_position,
                                          q_rotation, jobs),
                           _optional_path(output, "output"), _optional_path(head_pos, "head_pos"), bar.callback())


@_input_errors
def export(poses, format, output, *, layout=None, verbose=None):
    """Write the poses for FIL/BIDS, FieldTrip or SPM (``opmloc export``).

    Parameters
    ----------
    poses : str | os.PathLike | dict
        opmloc.poses/1 (path or document) or what ``localize()`` returns.
    format : str
        ``"fil"`` (``NAME_positions.tsv`` with its ``NAME_positions.json`` sidecar and,
        with head coils, ``NAME_coordsystem.json``; the recording's ``NAME_channels.tsv``
        is never touched), ``"fieldtrip"`` (``grad`` in a .mat file) or
        ``"spm"`` (the positions table).
    output : str or os.PathLike
        The file to write (fil: ``NAME`` or ``NAME_positions.tsv``; fieldtrip: ``NAME.mat``).
    layout : str | os.PathLike | dict | None
        Layout giving each sensor's measuring axes and channel names (default: tri-axial
        x, y, z named "<id>-X|Y|Z").
    verbose : bool | str | int | None
        Verbosity, as in MNE.

    Returns
    -------
    list of str
        The paths written.

    Raises
    ------
    InputError
        Malformed poses or layout, an unknown format, an unwritable output.

    Examples
    --------
    >>> p = opmloc.localize("nominal.json", "couplings.json")
    >>> opmloc.export(p, "fieldtrip", "grad.mat", layout="nominal.json")
    ['grad.mat']
    """
    _level(verbose)
    return _core.export_poses(_document(poses, "poses"), "" if layout is None else _document(layout, "layout"),
                              _text(format, "format"), _path(output, "output"))
