"""opmloc.mne — sensor poses into MNE-Python's measurement info, and any mne.io.Raw into
opmloc's couplings.

One MEG channel per sensing axis, named as the recording names it (the layout's
`channels`, copied into the poses file; else "<sensor id>-X|Y|Z", as `opmloc export`),
with an OPM coil type, in the device coordinate frame, `loc` from the poses: loc[0:3] the
cell centre (m) and loc[3:12] the channel's coil frame, whose z (loc[9:12]) is the
sensing axis. A sensor that is not "ok" keeps its channels, at its nominal pose when the
layout gives it, and they go into info["bads"]: never silently dropped.

With head coils in the poses file, the head frame comes too: `info["dev_head_t"]` is the
poses' `device_to_head` (Neuromag convention: x toward RPA, y toward the nasion), and
`info["dig"]` holds the nasion, LPA and RPA as cardinal points and every head coil as an
HPI point (ident = its rank in the poses file, from 1), in head coordinates. MNE can then
fit a sphere (`mne.bem.fit_sphere_to_headshape(info, dig_kinds=("cardinal", "hpi"))`).
"""
import json
import os

import numpy as np

from . import InputError, _Progress, _couplings_arrays, _document, _input_errors, _optional_path, _track_options, _warn_all
from . import _core

__all__ = ["make_info", "apply_poses", "demodulate", "track", "COIL_TYPES", "InputError", "clean"]

# MNE's OPM coil types (mne.io.constants.FIFF).
COIL_TYPES = {
    8001: "FIFFV_COIL_QUSPIN_ZFOPM_MAG",
    8002: "FIFFV_COIL_QUSPIN_ZFOPM_MAG2",
    8101: "FIFFV_COIL_FIELDLINE_OPM_MAG_GEN1",
    8201: "FIFFV_COIL_KERNEL_OPM_MAG_GEN1",
}
_DEFAULT_COIL = 8001


def _load(path_or_doc):
    if isinstance(path_or_doc, dict):
        if "sensors" not in path_or_doc and isinstance(path_or_doc.get("document"), dict):
            return path_or_doc["document"]  # what opmloc.localize() / crb() return
        return path_or_doc
    with open(path_or_doc) as f:
        return json.load(f)


def _axis_label(a, k):
    for i, name in enumerate("XYZ"):
        if np.allclose(a, np.eye(3)[i], atol=1e-9):
            return name
    return f"A{k + 1}"


def _models(layout):
    """Per sensor id: (measure axes in the sensor frame, coil type, channel names or None,
    nominal position, nominal axes)."""
    if layout is None:
        return {}
    doc = _load(layout)
    default = doc["sensor_model"]
    out = {}
    for s in doc["sensors"]:
        model = s.get("model", default)
        coil = int(model.get("coil_type", default.get("coil_type", _DEFAULT_COIL)))
        if coil not in COIL_TYPES:
            raise InputError(f"layout: sensors[{s['id']}].model.coil_type: {coil} is not an OPM "
                             f"coil type ({', '.join(map(str, COIL_TYPES))})")
        out[s["id"]] = (np.asarray(model["measure_axes"], float), coil, s.get("channels"),
                        np.asarray(s["position"], float), np.asarray(s["axes"], float).T)
    return out


def _coil_frame(R, a, axis=None):
    """Right-handed frame (columns ex, ey, ez) with ez along the sensing axis: `axis`
    (a calibrated axis in the output frame) when given, else R a."""
    ez = R @ a if axis is None else np.asarray(axis, float)
    ez = ez / np.linalg.norm(ez)
    # Keep the sensor's own axes when the sensing axis is one of them (cyclic order).
    for k in range(3):
        if axis is None and np.allclose(a, np.eye(3)[k], atol=1e-9):
            return np.column_stack([R[:, (k + 1) % 3], R[:, (k + 2) % 3], R[:, k]])
    k = int(np.argmax(np.abs(a))) if axis is not None else 0
    ref = R[:, (k + 1) % 3]
    if abs(ref @ ez) > 0.9:
        ref = R[:, (k + 2) % 3]
    ex = ref - (ref @ ez) * ez
    ex /= np.linalg.norm(ex)
    return np.column_stack([ex, np.cross(ez, ex), ez])


def _calibration(s, n):
    """(sensing axes (n, 3) in the output frame or None, gains (n,) or None) of one
    sensor of the poses file, from its `calibration` when it was estimated."""
    cal = s.get("calibration")
    if not cal:
        return None, None
    axes = cal.get("sensing_axes")
    gains = cal.get("gains")
    axes = np.asarray(axes, float) if axes is not None else None
    gains = np.asarray(gains, float) if gains is not None else None
    if axes is not None and (axes.shape != (n, 3) or not np.all(np.isfinite(axes))):
        raise InputError(f"poses: sensors[{s['id']}].calibration.sensing_axes: expected {n} finite 3-vectors")
    if gains is not None and (gains.shape != (n,) or not np.all(np.isfinite(gains)) or np.any(gains <= 0)):
        raise InputError(f"poses: sensors[{s['id']}].calibration.gains: expected {n} positive finite numbers")
    return axes, gains


def _channels(poses, layout, coil_type):
    """(name, loc, coil type, good, gain) per sensing axis of every sensor of the poses.

    A sensor with neither an estimated pose (not "ok") nor a nominal one in the layout has
    a NaN position in loc (apply_poses then keeps the channel's own loc).

    loc[9:12] is the calibrated sensing axis when the poses carry `calibration`, else
    the layout's measure axis turned by the estimated pose; gain is the estimated gain
    of the axis (1 without calibration)."""
    models = _models(layout)
    chans = []
    for s in poses["sensors"]:
        ok = s["status"] == "ok"
        axes, coil, names, nominal_p, nominal_R = models.get(s["id"], (np.eye(3), _DEFAULT_COIL, None, None, None))
        if "position" in s and "axes" in s:
            p, R = np.asarray(s["position"], float), np.array(s["axes"], float).T  # columns = the sensor's axes
        elif nominal_p is not None:
            p, R = nominal_p, nominal_R
        else:  # neither an estimate nor a nominal pose: the position is unknown (NaN)
            p, R = np.full(3, np.nan), np.eye(3)
        cal_axes, gains = _calibration(s, len(axes)) if ok else (None, None)
        names = s.get("channels") or names
        if coil_type is not None:
            coil = int(coil_type)
            if coil not in COIL_TYPES:
                raise InputError(f"coil_type: {coil_type!r} is not an OPM coil type ({', '.join(map(str, COIL_TYPES))})")
        for k, a in enumerate(axes):
            F = _coil_frame(R, a, None if cal_axes is None else cal_axes[k])
            loc = np.concatenate([p, F[:, 0], F[:, 1], F[:, 2]])
            name = names[k] if names and k < len(names) else f"{s['id']}-{_axis_label(a, k)}"
            chans.append((name, loc, coil, ok, 1.0 if gains is None else float(gains[k])))
    return chans


def _info_of(inst):
    """(the mne.Info of inst, whether inst carries data)."""
    import mne
    if isinstance(inst, mne.Info):
        return inst, False
    info = getattr(inst, "info", None)
    if isinstance(info, mne.Info):
        return info, True
    raise InputError(f"inst: expected an mne.Info, Raw, Epochs or Evoked, got {type(inst).__name__}")


@_input_errors
def make_info(poses, sfreq, layout=None, coil_type=None):
    """Build an mne.Info with one magnetometer channel per sensing axis.

    Parameters
    ----------
    poses : str | path-like | dict
        An opmloc.poses/1 file, its parsed document, or what `opmloc.localize` returns.
    sfreq : float
        Sampling frequency of the data the info will describe (Hz).
    layout : str | path-like | dict | None
        The layout: each sensor's measure axes, vendor channel names and `coil_type`
        (8001, 8002, 8101 or 8201; default 8001).
    coil_type : int | None
        Overrides the layout's coil type for every channel.

    Returns
    -------
    info : mne.Info
        Channels in the device frame: ``loc[0:3]`` the cell centre (m), ``loc[9:12]``
        the sensing axis (the calibrated one when the poses carry ``calibration``);
        ``dev_head_t`` and ``dig`` (nasion, LPA, RPA, HPI points) from the head coils;
        channels of sensors that are not "ok" in ``info["bads"]``. The gains cannot be
        carried by an Info: give the data to `apply_poses` to divide them out.

    Raises
    ------
    opmloc.InputError
        For a malformed poses file or layout, or when no sensor is "ok".

    Examples
    --------
    >>> info = opmloc.mne.make_info("poses.json", sfreq=1000.0, layout="layout.json")  # doctest: +SKIP
    """
    import mne
    from mne.io.constants import FIFF

    try:
        rate = float(sfreq)
    except (TypeError, ValueError):
        rate = float("nan")
    if not (np.isfinite(rate) and rate > 0):
        raise InputError(f"sfreq: expected a positive finite sample rate (Hz), got {sfreq!r}")
    doc = _load_poses(poses)
    chans = _channels(doc, layout, coil_type)
    if not any(c[3] for c in chans):
        raise InputError(f"{_name(poses)}: no sensor with status \"ok\"")
    info = mne.create_info([c[0] for c in chans], float(sfreq), ch_types="mag")
    for ch, c in zip(info["chs"], chans):
        ch["coil_type"] = getattr(FIFF, COIL_TYPES[c[2]])
        ch["loc"][:] = c[1]
        ch["coord_frame"] = FIFF.FIFFV_COORD_DEVICE
        ch["unit"] = FIFF.FIFF_UNIT_T
    _set_head_frame(info, doc)
    with info._unlock():
        info["bads"] = [c[0] for c in chans if not c[3]]
    return info


def _name(poses):
    return poses if isinstance(poses, (str, os.PathLike)) else "poses"


def _time_zero(what, raw, trigger, t0):
    """(trigger name or "", t0 or NaN): exactly one of them, t0 a finite number; and the
    Raw checked to be one."""
    import mne
    if not isinstance(raw, mne.io.BaseRaw):
        raise InputError(f"{what}: raw: expected an mne.io.Raw, got {type(raw).__name__}")
    if trigger is None and t0 is None:
        raise InputError(f"{what}: give trigger= (a channel name) or t0= (seconds): where time 0 of the schedule is")
    if trigger is not None and t0 is not None:
        raise InputError(f"{what}: give trigger= or t0=, not both")
    if t0 is not None:
        try:
            t0 = float(t0)
        except (TypeError, ValueError):
            t0 = float("nan")
        if not np.isfinite(t0):
            raise InputError(f"{what}: t0: expected a finite number of seconds")
        return "", t0
    return str(trigger), float("nan")


def _load_poses(poses):
    """The poses document, checked as the command line reads one (rotations, unit axes,
    positive gains, the device-to-head transform) before anything is written."""
    doc = _load(poses)
    _core.check_poses(_document(doc, "poses"), str(_name(poses)))
    return doc


def _head_frame(poses):
    """(4x4 device -> head, list of DigPoints in head coordinates) from the poses file:
    identity and no points without nasion, LPA and RPA head coils."""
    import mne

    if "device_to_head" not in poses:
        return np.eye(4), []
    T = np.asarray(poses["device_to_head"], float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError("poses: device_to_head: expected a finite 4x4 matrix")
    fid, hpi = {}, []
    for c in poses.get("head_coils", []):
        if c.get("status", "ok") != "ok":
            continue
        r = T[:3, :3] @ np.asarray(c["position"], float) + T[:3, 3]
        hpi.append(r)
        if c.get("label") in ("nasion", "lpa", "rpa"):
            fid[c["label"]] = r
    montage = mne.channels.make_dig_montage(nasion=fid.get("nasion"), lpa=fid.get("lpa"),
                                            rpa=fid.get("rpa"), hpi=np.array(hpi) if hpi else None,
                                            coord_frame="head")
    return T, list(montage.dig)


def _set_head_frame(info, poses):
    """info["dev_head_t"] and info["dig"] from the poses' device_to_head and head coils
    (left as they are when the poses carry no head frame)."""
    import mne

    if "device_to_head" not in poses:
        if info["dev_head_t"] is None:
            with info._unlock():
                info["dev_head_t"] = mne.transforms.Transform("meg", "head", np.eye(4))
        return
    T, dig = _head_frame(poses)
    with info._unlock():
        info["dev_head_t"] = mne.transforms.Transform("meg", "head", T)
        info["dig"] = dig or None


# A marker in info["description"] recording the gains already divided out of the data,
# so that a second apply_poses (even after a save and a reload) does not compound them.
_GAINS_TAG = "[opmloc gains applied: "


def _applied_gains(info):
    desc = info.get("description") or ""
    i = desc.find(_GAINS_TAG)
    if i < 0:
        return {}, desc
    j = desc.find("]", i)
    try:
        return json.loads(desc[i + len(_GAINS_TAG):j]), (desc[:i] + desc[j + 1:]).strip()
    except ValueError:
        raise InputError("info: description: a damaged opmloc gains marker; cannot tell which gains "
                         "the data already carry") from None


def _divide_gains(inst, info, gains):
    """Divides each channel's data by gains[name] / the gain already divided out."""
    done, rest = _applied_gains(info)
    ratio = {n: g / done.get(n, 1.0) for n, g in gains.items()}
    if all(abs(r - 1.0) < 1e-15 for r in ratio.values()) and set(gains) <= set(done):
        return
    if hasattr(inst, "preload") and not inst.preload:
        inst.load_data(verbose="error")
    data = inst.data if hasattr(inst, "nave") else inst._data  # Evoked | Raw, Epochs
    idx = {n: k for k, n in enumerate(info["ch_names"])}
    for n, r in ratio.items():
        data[..., idx[n], :] /= r
    done.update(gains)
    tag = _GAINS_TAG + json.dumps(done, separators=(",", ":")) + "]"
    with info._unlock():
        info["description"] = (rest + " " + tag).strip()


@_input_errors
def apply_poses(inst, poses, layout=None):
    """Put opmloc's poses (and calibration, and head frame) into an MNE object, in place.

    Channels are matched by name (the layout's ``channels``, as the recording names
    them). Per channel: ``loc[0:3]`` the cell centre, ``loc[3:12]`` the coil frame whose
    z (``loc[9:12]``) is the sensing axis — the *calibrated* one when the poses carry
    ``calibration`` —, the coil type (the layout's, default QuSpin 8001), the device
    frame. ``info["dev_head_t"]`` and ``info["dig"]`` (nasion, LPA, RPA, HPI points) come
    from the poses' ``device_to_head`` and head coils. Channels of sensors that are not
    "ok" are added to ``info["bads"]``; such a channel keeps its own ``loc`` when neither
    the poses nor the layout give it a pose.

    With data (Raw, Epochs, Evoked) and estimated gains, each channel's data are divided
    by its gain, once: the data are then tesla along the calibrated axis. A marker in
    ``info["description"]`` records the gains divided out, so a second call (even after a
    save and a reload) divides only by the change. A Raw that is not preloaded is loaded.
    With an Info alone the gains cannot be applied and a warning says so.

    Parameters
    ----------
    inst : mne.Info | mne.io.Raw | mne.Epochs | mne.Evoked
        The object to update (e.g. a vendor FIF's Raw).
    poses : str | path-like | dict
        An opmloc.poses/1 file, its document, or what `opmloc.localize` returns.
    layout : str | path-like | dict | None
        The layout: measure axes, vendor channel names, coil type.

    Returns
    -------
    inst : same type as ``inst``
        The object given, updated.

    Raises
    ------
    opmloc.InputError
        When channels of the poses are not in ``inst`` (named in the message), or for a
        malformed poses file or layout.

    Examples
    --------
    >>> raw = mne.io.read_raw_fif("sub-01_raw.fif", preload=True)  # doctest: +SKIP
    >>> opmloc.mne.apply_poses(raw, "poses.json", layout="layout.json")  # doctest: +SKIP
    """
    import warnings
    from mne.io.constants import FIFF

    info, has_data = _info_of(inst)
    doc = _load_poses(poses)
    chans = _channels(doc, layout, None)
    have = set(info["ch_names"])
    missing = [c[0] for c in chans if c[0] not in have]
    if missing:
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise InputError(f"{_name(poses)}: {len(missing)} channels are not in the info: "
                         f"{', '.join(missing[:5])}{more} (give the layout's sensors the recording's "
                         f"channel names in \"channels\")")
    by_name = {c[0]: c for c in chans}
    for ch in info["chs"]:
        c = by_name.get(ch["ch_name"])
        if c is None:
            continue
        if np.isnan(c[1][:3]).any():  # not "ok" and no nominal pose: the recording's loc stays
            continue
        ch["loc"][:] = c[1]
        ch["coil_type"] = getattr(FIFF, COIL_TYPES[c[2]])
        ch["coord_frame"] = FIFF.FIFFV_COORD_DEVICE
        ch["kind"] = FIFF.FIFFV_MEG_CH
        ch["unit"] = FIFF.FIFF_UNIT_T
    _set_head_frame(info, doc)
    bads = [c[0] for c in chans if not c[3]]
    with info._unlock():
        info["bads"] = list(dict.fromkeys(list(info["bads"]) + bads))
    gains = {c[0]: c[4] for c in chans if c[3] and c[4] != 1.0}
    if gains and has_data:
        _divide_gains(inst, info, gains)
    elif gains:
        warnings.warn("opmloc.mne.apply_poses: the poses carry estimated gains, which an Info alone cannot "
                      "apply: give the Raw/Epochs/Evoked to divide them out of the data", RuntimeWarning,
                      stacklevel=3)
    return inst


@_input_errors
def demodulate(raw, layout, schedule, *, trigger=None, t0=None, allow_short_spans=False):
    """Couplings from any mne.io.Raw recorded while the schedule played.

    The layout's channels are picked by name; time 0 is the trigger channel's first
    rising edge (or t0 seconds after the first sample); a source's own channels are
    left out during its spans, and samples beyond the linear range are left out.

    Parameters
    ----------
    raw : mne.io.Raw
        The recording (data in T).
    layout : str | path-like | dict
        opmloc.layout/1 with each sensor's vendor ``channels``.
    schedule : str | path-like | dict
        opmloc.schedule/1, the drive program that played.
    trigger : str | None
        Name of the trigger channel (e.g. ``"STI101"``).
    t0 : float | None
        Time 0 in seconds after the first sample, instead of a trigger.
    allow_short_spans : bool
        Demodulate spans too short for their carriers (refused by default) with a
        warning instead, as ``opmloc demodulate --allow-short-spans``.

    Returns
    -------
    couplings : dict
        As `opmloc.couplings` returns: ``source``, ``receiver`` (P ids), ``coupling`` and
        ``sigma`` (T), ``document``.

    Raises
    ------
    opmloc.InputError
        For a missing trigger/t0, unknown channels, or a malformed layout or schedule.

    Examples
    --------
    >>> c = opmloc.mne.demodulate(raw, "layout.json", "schedule.json", trigger="STI101")  # doctest: +SKIP
    """
    trig, zero = _time_zero("demodulate", raw, trigger, t0)
    data = np.ascontiguousarray(raw.get_data().T, dtype=float)
    doc, notes = _core.demodulate_vendor(data, list(raw.ch_names), float(raw.info["sfreq"]), _document(layout, "layout"),
                                  _document(schedule, "schedule"), trig, zero, float(raw.info.get("line_freq") or 0.0),
                                  bool(allow_short_spans))
    _warn_all(notes)
    return _couplings_arrays(json.loads(doc))


@_input_errors
def track(raw, layout, schedule, *, trigger=None, t0=None, window=0.2, hop=0.1, evolution="auto", smooth=False,
          single_model=False, gate=0.9999, init="auto", q_position=None, q_rotation=None, jobs=None, output=None,
          head_pos=None, verbose=None):
    """Track moving sensors (and the head) through any mne.io.Raw recorded while the
    schedule played (``opmloc track RAW.fif --schedule ... --trigger ...``).

    The layout's channels are picked by name and time 0 placed as in `demodulate`; the
    tracking options and the returned dict are those of `opmloc.track` (docs/tracking.md).

    Parameters
    ----------
    raw : mne.io.Raw
        The recording (data in T).
    layout : str | path-like | dict
        opmloc.layout/1 with each sensor's vendor ``channels`` (the prior; fixed sources
        anchor the frame).
    schedule : str | path-like | dict
        opmloc.schedule/1, the drive program that played (continuous for tracking).
    trigger : str | None
        Name of the trigger channel (e.g. ``"STI101"``).
    t0 : float | None
        Time 0 in seconds after the first sample, instead of a trigger.
    window, hop, evolution, smooth, single_model, gate, init, q_position, q_rotation, jobs, output, head_pos, verbose
        As in `opmloc.track`.

    Returns
    -------
    dict
        As `opmloc.track`: ``time`` (W,) s, ``id``, ``position`` (W, N, 3) m, ``axes``
        (W, N, 3, 3), ``covariance`` (W, N, 6, 6) in m and rad, ``status``, ``nis``,
        ``nis_dof``, ``head_pos`` (H, 10), ``mode``, ``seconds``, ``duration``.

    Raises
    ------
    opmloc.InputError
        For a missing trigger/t0, unknown channels, a malformed layout or schedule, or a
        bad option.

    Examples
    --------
    >>> t = opmloc.mne.track(raw, "layout.json", "schedule.json", trigger="STI101")  # doctest: +SKIP
    >>> t["position"].shape          # (windows, sensors, 3)  # doctest: +SKIP
    """
    trig, zero = _time_zero("track", raw, trigger, t0)
    options = _track_options(window, hop, evolution, smooth, single_model, gate, init, q_position, q_rotation, jobs)
    data = np.ascontiguousarray(raw.get_data().T, dtype=float)
    with _Progress("track", verbose) as bar:
        return _core.track_vendor(data, list(raw.ch_names), float(raw.info["sfreq"]), _document(layout, "layout"),
                                  _document(schedule, "schedule"), trig, zero, float(raw.info.get("line_freq") or 0.0),
                                  options, _optional_path(output, "output"), _optional_path(head_pos, "head_pos"),
                                  bar.callback())


@_input_errors
def clean(raw, layout, schedule, *, trigger=None, t0=None):
    """A new mne.io.Raw with every drive of the schedule removed from every channel of the
    layout (sensors' own coils, head coils, external coils; each receiver's response and
    delay estimated from the recording itself), the slow signals (the brain band, drift,
    line) left as they are; each emitting sensor's own channels over its spans marked with
    an annotation "BAD_opmloc_emitter" whose ch_names name them. Other channels, the
    trigger and `raw` itself are untouched. (docs/clean.md)

    raw: mne.io.Raw (data in T); layout, schedule: paths or dicts (opmloc.layout/1,
    opmloc.schedule/1); trigger: channel name whose first rising edge is time 0, or t0:
    seconds from the first sample."""
    import mne

    trig, zero = _time_zero("clean", raw, trigger, t0)
    data = np.ascontiguousarray(raw.get_data().T, dtype=float)
    cleaned, doc = _core.clean_vendor(data, list(raw.ch_names), float(raw.info["sfreq"]), _document(layout, "layout"),
                                      _document(schedule, "schedule"), trig, zero,
                                      float(raw.info.get("line_freq") or 0.0))
    meta = json.loads(doc)
    out = raw.copy().load_data()
    out._data[:] = cleaned.T
    for a in meta["annotations"]:
        # Both of MNE's conventions (with and without meas_date) count onsets from the
        # measurement's time 0, which the first sample is first_time after.
        out.annotations.append(out.first_time + a["onset"], a["duration"], a["description"],
                               ch_names=[tuple(a["ch_names"])])
    return out
