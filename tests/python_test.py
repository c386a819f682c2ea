"""Python bindings and the MNE export, for Debian's /usr/bin/python3.
Run: PYTHONPATH=build/python /usr/bin/python3 tests/python_test.py"""
import json
import os
import tempfile
import unittest

import numpy as np

import opmloc
import opmloc.mne

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
NOMINAL = os.path.join(DATA, "mini8_nominal_layout.json")
TRUE = os.path.join(DATA, "mini8_true_layout.json")
NOISY = os.path.join(DATA, "mini8_couplings_noisy.json")
EXACT = os.path.join(DATA, "mini8_couplings_exact.json")


def _load(path):
    with open(path) as f:
        return json.load(f)


class Bindings(unittest.TestCase):
    def test_couplings_match_the_independent_example(self):
        c = opmloc.couplings(TRUE)
        ref = _load(EXACT)["measurements"]
        self.assertEqual(c["coupling"].shape, (len(ref), 3, 3))
        self.assertIsNone(c["sigma"])
        for k, m in enumerate(ref):
            self.assertEqual((c["source"][k], c["receiver"][k]), (m["source"], m["receiver"]))
            np.testing.assert_allclose(c["coupling"][k], m["coupling"], rtol=1e-9, atol=1e-22)

    def test_localize_returns_tidy_si_arrays(self):
        p = opmloc.localize(NOMINAL, NOISY)
        self.assertEqual(p["status"], ["ok"] * 8)
        self.assertEqual(p["position"].shape, (8, 3))
        self.assertEqual(p["axes"].shape, (8, 3, 3))
        self.assertEqual(p["covariance"].shape, (8, 6, 6))
        truth = _load(TRUE)
        t = np.array([s["position"] for s in truth["sensors"]])
        # frame: rigid fit to the nominal layout; the shape matches the truth to < 1 mm
        d = np.linalg.norm((p["position"] - p["position"].mean(0)) - (t - t.mean(0)), axis=1)
        self.assertLess(d.max(), 2e-3)
        R = p["axes"][0].T
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)

    def test_couplings_dict_round_trips_into_localize(self):
        c = opmloc.couplings(TRUE, noise_density=200e-15, window=0.2, seed=3)
        self.assertEqual(c["sigma"].shape, c["coupling"].shape)
        p = opmloc.localize(_load(NOMINAL), c, method="patent")
        self.assertEqual(p["status"], ["ok"] * 8)

    def test_bad_input_raises_value_error_naming_the_key(self):
        lay = _load(NOMINAL)
        lay["sensors"][2]["axes"][0] = [1, 0]
        with self.assertRaises(ValueError) as cm:
            opmloc.couplings(lay)
        self.assertIn("sensors[2].axes[0]", str(cm.exception))
        with self.assertRaises(opmloc.InputError):
            opmloc.localize(NOMINAL, NOISY, method="magic")
        with self.assertRaises(ValueError):
            opmloc.couplings("/nonexistent.json")

    def test_every_kind_of_bad_argument_raises_input_error_only(self):
        layout = _load(NOMINAL)
        c = opmloc.couplings(TRUE)
        poses = opmloc.localize(NOMINAL, NOISY)["document"]
        bad = [None, "abc", -1, 1e308, float("nan"), [], {}, {"format": 3}, b"x", 3 + 4j, "/nonexistent", "/tmp"]
        calls = [
            lambda a: opmloc.couplings(a), lambda a: opmloc.couplings(layout, noise_density=a),
            lambda a: opmloc.couplings(layout, window=a), lambda a: opmloc.couplings(layout, model=a),
            lambda a: opmloc.couplings(layout, seed=a), lambda a: opmloc.localize(a, layout),
            lambda a: opmloc.localize(layout, a), lambda a: opmloc.localize(layout, c, method=a),
            lambda a: opmloc.localize(layout, c, calibrate=a), lambda a: opmloc.crb(layout, window=a),
            lambda a: opmloc.simulate(layout, protocol=a), lambda a: opmloc.demodulate(np.zeros((10, 3)), a),
            lambda a: opmloc.demodulate(a, {}), lambda a: opmloc.read_raw(a),
            lambda a: opmloc.mne.make_info(a, 1000.0), lambda a: opmloc.mne.apply_poses(a, "/nonexistent"),
            lambda a: opmloc.mne.make_info(poses, a), lambda a: opmloc.mne.clean(a, layout, {}, t0=0.0),
            lambda a: opmloc.mne.demodulate(a, layout, {}, trigger="STI101"),
        ]
        leaks = []
        for k, call in enumerate(calls):
            for a in bad:
                try:
                    call(a)
                except opmloc.InputError:
                    pass
                except Exception as e:  # noqa: BLE001 - the test is that nothing else escapes
                    leaks.append((k, repr(a), type(e).__name__))
        self.assertEqual(leaks, [])

    def test_crb_and_simulate_demodulate(self):
        b = opmloc.crb(TRUE, noise_density=200e-15, window=0.2)
        self.assertTrue(np.all(b["position_std"] > 0))
        x, info = opmloc.simulate(TRUE, protocol="fdm", duration_per_source=0.2, seed=2)
        self.assertEqual(x.shape, (info["samples"], len(info["channels"])))
        c = opmloc.demodulate(x, info)
        exact = opmloc.couplings(TRUE)
        ex = {(s, r): C for s, r, C in zip(exact["source"], exact["receiver"], exact["coupling"])}
        z = np.concatenate([((C - ex[(s, r)]) / S).ravel()
                            for s, r, C, S in zip(c["source"], c["receiver"], c["coupling"], c["sigma"])])
        self.assertGreater(len(z), 400)
        self.assertLess(abs(np.sqrt(np.mean(z ** 2)) - 1.0), 0.15)
        with self.assertRaises(ValueError):
            opmloc.demodulate(x[:-1], info)


class MneExport(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.mkdtemp()
        p = opmloc.localize(NOMINAL, NOISY)
        self.poses = os.path.join(self.tmp, "poses.json")
        with open(self.poses, "w") as f:
            json.dump(p["document"], f)
        self.p = p

    def test_make_info_survives_a_fif_round_trip(self):
        import mne
        from mne.io.constants import FIFF
        info = opmloc.mne.make_info(self.poses, 1000.0)
        self.assertEqual(len(info["ch_names"]), 24)
        self.assertEqual(info["ch_names"][:3], ["S001-X", "S001-Y", "S001-Z"])
        raw = mne.io.RawArray(np.zeros((24, 100)), info, verbose="error")
        fname = os.path.join(self.tmp, "opm_raw.fif")
        raw.save(fname, verbose="error")
        back = mne.io.read_raw_fif(fname, verbose="error").info
        for i, ch in enumerate(back["chs"]):
            self.assertEqual(ch["coil_type"], FIFF.FIFFV_COIL_QUSPIN_ZFOPM_MAG)
            self.assertEqual(ch["kind"], FIFF.FIFFV_MEG_CH)
            self.assertEqual(ch["coord_frame"], FIFF.FIFFV_COORD_DEVICE)
            s, k = divmod(i, 3)
            np.testing.assert_allclose(ch["loc"][:3], self.p["position"][s], atol=1e-7)
            # loc[9:12] is the sensing axis: the sensor's k-th axis
            np.testing.assert_allclose(ch["loc"][9:12], self.p["axes"][s][k], atol=1e-6)
            F = ch["loc"][3:12].reshape(3, 3).T
            np.testing.assert_allclose(F.T @ F, np.eye(3), atol=1e-6)
            self.assertGreater(np.linalg.det(F), 0)

    def test_coil_type_from_the_layout_and_apply_poses(self):
        lay = _load(NOMINAL)
        lay["sensor_model"]["coil_type"] = 8201
        lpath = os.path.join(self.tmp, "layout.json")
        with open(lpath, "w") as f:
            json.dump(lay, f)
        info = opmloc.mne.make_info(self.poses, 500.0, layout=lpath)
        self.assertTrue(all(ch["coil_type"] == 8201 for ch in info["chs"]))
        for ch in info["chs"]:
            ch["loc"][:3] = 0
        self.assertIs(opmloc.mne.apply_poses(info, self.poses), info)
        np.testing.assert_allclose(info["chs"][3]["loc"][:3], self.p["position"][1], atol=1e-12)
        lay["sensor_model"]["coil_type"] = 3012
        with open(lpath, "w") as f:
            json.dump(lay, f)
        with self.assertRaises(ValueError):
            opmloc.mne.make_info(self.poses, 500.0, layout=lpath)


class HeadFrame(unittest.TestCase):
    """Head coils -> dev_head_t and dig through a FIF file; tracked head positions ->
    mne.chpi.read_head_pos."""

    @classmethod
    def setUpClass(cls):
        import subprocess
        cls.tmp = tempfile.mkdtemp()
        cls.bin = os.environ.get("OPMLOC_BINARY", "opmloc")
        t = lambda name: os.path.join(cls.tmp, name)
        run = lambda *a: subprocess.run([cls.bin, *a, "-q"], check=True)
        run("layout", "--preset", "adult32", "--head-coils", "5", "--head-guess-mm", "15",
            "--output", t("nom.json"), "--truth", t("truth.json"))
        run("couplings", "--layout", t("truth.json"), "--output", t("c.json"))
        run("localize", "--layout", t("nom.json"), "--couplings", t("c.json"), "--output", t("p.json"))
        run("simulate", "--layout", t("truth.json"), "--motion", "slip", "--duration", "2",
            "--output", t("rec"))
        run("track", "--layout", t("truth.json"), "--recording", t("rec"), "--output", t("track.tsv"),
            "--head-pos", t("head.pos"))
        cls.poses = t("p.json")

    def test_dev_head_t_and_dig_survive_a_fif_round_trip(self):
        import mne
        from mne.io.constants import FIFF
        info = opmloc.mne.make_info(self.poses, 1000.0)
        raw = mne.io.RawArray(np.zeros((len(info["ch_names"]), 50)), info, verbose="error")
        fname = os.path.join(self.tmp, "head_raw.fif")
        raw.save(fname, verbose="error", overwrite=True)
        back = mne.io.read_raw_fif(fname, verbose="error").info
        p = _load(self.poses)
        T = np.asarray(p["device_to_head"])
        np.testing.assert_allclose(back["dev_head_t"]["trans"], T, atol=1e-7)
        self.assertEqual(back["dev_head_t"]["from"], FIFF.FIFFV_COORD_DEVICE)
        self.assertEqual(back["dev_head_t"]["to"], FIFF.FIFFV_COORD_HEAD)
        card = {d["ident"]: d["r"] for d in back["dig"] if d["kind"] == FIFF.FIFFV_POINT_CARDINAL}
        hpi = [d for d in back["dig"] if d["kind"] == FIFF.FIFFV_POINT_HPI]
        self.assertEqual(len(card), 3)
        self.assertEqual(len(hpi), 5)
        self.assertTrue(all(d["coord_frame"] == FIFF.FIFFV_COORD_HEAD for d in back["dig"]))
        # the Neuromag convention: nasion on +y, LPA and RPA on the x axis
        nas, lpa, rpa = card[FIFF.FIFFV_POINT_NASION], card[FIFF.FIFFV_POINT_LPA], card[FIFF.FIFFV_POINT_RPA]
        np.testing.assert_allclose([nas[0], nas[2], lpa[1], lpa[2], rpa[1], rpa[2]], 0, atol=1e-6)
        self.assertGreater(nas[1], 0.05)
        self.assertLess(lpa[0], -0.05)
        self.assertGreater(rpa[0], 0.05)
        # the nasion coil, mapped by dev_head_t, lands on the cardinal point
        c0 = np.asarray(p["head_coils"][0]["position"])
        np.testing.assert_allclose(T[:3, :3] @ c0 + T[:3, 3], nas, atol=1e-6)
        # what the FIF was missing before: MNE fits a sphere to the digitization
        radius, origin, _ = mne.bem.fit_sphere_to_headshape(back, dig_kinds=("cardinal", "hpi"),
                                                            units="m", verbose="error")
        self.assertTrue(0.03 < radius < 0.2)

    def test_head_positions_read_by_mne(self):
        import mne
        pos = mne.chpi.read_head_pos(os.path.join(self.tmp, "head.pos"))
        truth = mne.chpi.read_head_pos(os.path.join(self.tmp, "rec", "truth_head.pos"))
        self.assertEqual(pos.shape[1], 10)
        self.assertGreater(len(pos), 10)
        trans, rot, t = mne.chpi.head_pos_to_trans_rot_t(pos)
        ttrans, trot, tt = mne.chpi.head_pos_to_trans_rot_t(truth)
        for k in range(len(t)):
            j = np.argmin(np.abs(tt - t[k]))
            self.assertLess(np.linalg.norm(trans[k] - ttrans[j]), 1e-4)
            cosang = (np.trace(rot[k].T @ trot[j]) - 1) / 2
            self.assertLess(np.degrees(np.arccos(min(1.0, cosang))), 0.05)
        self.assertTrue(np.all(pos[:, 7] > 0.99))  # goodness of fit


class VendorFiles(unittest.TestCase):
    """FIF written by MNE in its four sample formats and a FIL _meg.bin, read natively;
    a vendor FIF (the way a lab gets one) demodulated like the program's own recording;
    the exports loaded by MNE, scipy and the FIF's own info."""

    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp()
        cls.bin = os.environ.get("OPMLOC_BINARY", "opmloc")

    def _raw(self, n_ch=7, n=3000, seed=0):
        import mne
        rng = np.random.default_rng(seed)
        names = [f"FL-{k:02d}-bz" for k in range(n_ch - 2)] + ["a-very-long-channel-name-x", "STI101"]
        info = mne.create_info(names, 1000.0, ["mag"] * (n_ch - 1) + ["stim"])
        data = rng.normal(scale=1e-12, size=(n_ch, n))
        data[-1] = (np.arange(n) > 700) * 5.0
        return mne.io.RawArray(data, info, verbose="error")

    def test_fif_in_all_four_formats_reads_back_bit_exact_against_mne(self):
        import mne
        raw = self._raw()
        for fmt in ("single", "double", "int", "short"):
            fname = os.path.join(self.tmp, f"f_{fmt}_raw.fif")
            raw.save(fname, fmt=fmt, buffer_size_sec=0.25, overwrite=True, verbose="error")
            want = mne.io.read_raw_fif(fname, verbose="error")
            got, meta = opmloc.read_raw(fname)
            self.assertEqual(meta["format"], fmt)
            self.assertEqual(meta["names"], want.ch_names)  # long names too
            self.assertEqual(meta["sample_rate"], want.info["sfreq"])
            self.assertTrue(np.array_equal(got, want.get_data().T), fmt)

    def test_fif_skips_read_as_mne_reads_them(self):
        import mne
        raw = self._raw(seed=1)
        raw.set_annotations(mne.Annotations([1.0], [0.5], ["BAD_ACQ_SKIP"]))
        fname = os.path.join(self.tmp, "skip_raw.fif")
        raw.save(fname, buffer_size_sec=0.25, overwrite=True, verbose="error")
        want = mne.io.read_raw_fif(fname, verbose="error").get_data().T
        got, meta = opmloc.read_raw(fname)
        self.assertEqual(got.shape, want.shape)
        self.assertTrue(np.array_equal(got, want))
        self.assertEqual(meta["skips"], [[1000, 1500]])

    def test_bad_fif_raises_input_error(self):
        fname = os.path.join(self.tmp, "bad_raw.fif")
        raw = self._raw(seed=2)
        raw.save(fname, overwrite=True, verbose="error")
        with open(fname, "rb") as f:
            b = f.read()
        for cut in (10, len(b) // 2):
            with open(fname, "wb") as f:
                f.write(b[:cut])
            with self.assertRaises(opmloc.InputError):
                opmloc.read_raw(fname)

    def test_fil_bin_round_trip(self):
        rng = np.random.default_rng(3)
        x = rng.normal(scale=1e-12, size=(500, 4))
        root = os.path.join(self.tmp, "sub-01_task-x")
        (x * 1e15).astype(">f4").tofile(root + "_meg.bin")  # fT, big-endian float32, sample-major
        with open(root + "_channels.tsv", "w") as f:
            f.write("name\ttype\tunits\tstatus\n")
            for k in range(4):
                f.write(f"G2-A{k}-RAD\tMEGMAG\tfT\tgood\n")
        with open(root + "_meg.json", "w") as f:
            json.dump({"SamplingFrequency": 1200, "PowerLineFrequency": 50}, f)
        got, meta = opmloc.read_raw(root + "_meg.bin")
        self.assertEqual(meta["names"][1], "G2-A1-RAD")
        self.assertEqual(meta["sample_rate"], 1200)
        np.testing.assert_allclose(got, (x * 1e15).astype(">f4").astype(float) * 1e-15, rtol=0, atol=1e-27)

    def test_vendor_fif_demodulates_as_the_own_recording(self):
        import subprocess
        import mne
        import scipy.io
        t = lambda name: os.path.join(self.tmp, name)
        run = lambda *a: subprocess.run([self.bin, *a, "-q"], check=True)
        run("layout", "--preset", "adult32", "--output", t("v_nom.json"), "--truth", t("v_truth.json"), "--seed", "4")
        run("simulate", "--layout", t("v_truth.json"), "--output", t("v_rec"), "--seed", "9")
        # Rewritten as a lab gets it: vendor names with dashes, zero locations, float32,
        # 2 s before a trigger on STI101, the emitters' own channels at the rail.
        lay = _load(t("v_nom.json"))
        names = {}
        for s in lay["sensors"]:
            s["channels"] = [f"FL{s['id'][1:]}-b{a}" for a in "xyz"]
            names.update({(s["id"], k): n for k, n in enumerate(s["channels"])})
        with open(t("v_nom_vendor.json"), "w") as f:
            json.dump(lay, f)
        x = np.load(t("v_rec/samples.npy"))
        meta = _load(t("v_rec/recording.json"))
        fs, pre = meta["sample_rate"], int(2 * meta["sample_rate"])
        data = np.nan_to_num(x, nan=6e-9).T
        data = np.concatenate([np.zeros((data.shape[0], pre)), data], axis=1)
        stim = (np.arange(data.shape[1]) >= pre)[None, :] * 5.0
        ch = [names[(c["sensor"], c["axis"])] for c in meta["channels"]]
        info = mne.create_info(ch + ["STI101"], fs, ["mag"] * len(ch) + ["stim"])
        mne.io.RawArray(np.concatenate([data, stim]), info, verbose="error").save(
            t("v_raw.fif"), fmt="single", overwrite=True, verbose="error")
        run("demodulate", t("v_raw.fif"), "--layout", t("v_nom_vendor.json"), "--schedule", t("v_rec/schedule.json"),
            "--trigger", "STI101", "--output", t("v_c_fif.json"))
        run("demodulate", t("v_rec"), "--output", t("v_c_dir.json"))
        a, b = _load(t("v_c_dir.json")), _load(t("v_c_fif.json"))
        A = {(m["source"], m["receiver"]): m for m in a["measurements"]}
        self.assertEqual(len(a["measurements"]), len(b["measurements"]))
        z = np.concatenate([((np.array(m["coupling"]) - A[(m["source"], m["receiver"])]["coupling"]) /
                             np.array(m["sigma"])).ravel() for m in b["measurements"]])
        self.assertLess(np.sqrt(np.mean(z * z)), 0.05)
        run("localize", "--layout", t("v_nom_vendor.json"), "--couplings", t("v_c_fif.json"), "--output", t("v_p.json"))
        run("localize", "--layout", t("v_nom.json"), "--couplings", t("v_c_dir.json"), "--output", t("v_p0.json"))
        p, p0 = _load(t("v_p.json")), _load(t("v_p0.json"))
        for s, s0 in zip(p["sensors"], p0["sensors"]):
            self.assertLess(np.linalg.norm(np.subtract(s["position"], s0["position"])), 1e-4)
        self.assertEqual(p["sensors"][0]["channels"], ["FL001-bx", "FL001-by", "FL001-bz"])
        # the Python entry point gives the same couplings from the mne.io.Raw
        raw = mne.io.read_raw_fif(t("v_raw.fif"), verbose="error")
        c = opmloc.mne.demodulate(raw, t("v_nom_vendor.json"), t("v_rec/schedule.json"), trigger="STI101")
        np.testing.assert_allclose(c["coupling"], np.array([m["coupling"] for m in b["measurements"]]), rtol=1e-12,
                                   atol=1e-20)
        # apply_poses fills every OPM channel of the FIF's own info, by vendor name
        self.assertIs(opmloc.mne.apply_poses(raw, t("v_p.json"), layout=t("v_nom_vendor.json")), raw)
        self.assertTrue(all(np.isfinite(raw.info["chs"][k]["loc"][:3]).all() for k in range(96)))
        with self.assertRaises(opmloc.InputError):
            opmloc.mne.apply_poses(raw.info, t("v_p0.json"))  # S001-X...: not this file's names
        # the exports load: FieldTrip .mat in scipy with the vendor labels; FIL tables
        run("export", "--poses", t("v_p.json"), "--layout", t("v_nom_vendor.json"), "--format", "fieldtrip",
            "--output", t("v_grad.mat"))
        g = scipy.io.loadmat(t("v_grad.mat"), simplify_cells=True)["grad"]
        self.assertEqual(list(g["label"][:3]), ["FL001-bx", "FL001-by", "FL001-bz"])
        self.assertEqual(g["chanpos"].shape, (96, 3))
        run("export", "--poses", t("v_p.json"), "--layout", t("v_nom_vendor.json"), "--format", "fil",
            "--update-channels", "--output", t("v_sub"))  # no recording here: the table is created
        with open(t("v_sub_channels.tsv")) as f:
            rows = [line.rstrip("\n").split("\t") for line in f]
        self.assertEqual(rows[0][:4], ["name", "type", "units", "status"])
        self.assertEqual(len(rows), 97)
        self.assertFalse(os.path.exists(t("v_sub_coordsystem.json")))  # no fiducials: no file MNE would stop on

    def test_not_ok_sensors_are_bad_not_dropped(self):
        lay = _load(NOMINAL)
        p = opmloc.localize(NOMINAL, NOISY)["document"]
        p["sensors"][2]["status"] = "moved"
        info = opmloc.mne.make_info(p, 1000.0, layout=lay)
        self.assertEqual(len(info["ch_names"]), 24)
        self.assertEqual(info["bads"], ["S003-X", "S003-Y", "S003-Z"])

    def test_complex_and_non_finite_arrays_are_refused_naming_the_key(self):
        c = opmloc.couplings(TRUE)
        d = {k: v for k, v in c.items() if k != "document"}
        z = dict(d, coupling=d["coupling"] + 1j * d["coupling"])  # the imaginary part would be dropped
        with self.assertRaises(opmloc.InputError) as cm:
            opmloc.localize(NOMINAL, z)
        self.assertIn("complex", str(cm.exception))
        x = d["coupling"].copy()
        x[3, 0, 0] = np.nan
        with self.assertRaises(opmloc.InputError) as cm:
            opmloc.localize(NOMINAL, dict(d, coupling=x))
        self.assertIn("measurements[3].coupling[0][0]: nan is not a finite number", str(cm.exception))

    def test_mne_reads_poses_as_the_command_line_does(self):
        p = opmloc.localize(NOMINAL, NOISY)["document"]
        for sfreq in (float("nan"), float("inf"), -5.0, 0.0, "abc"):
            with self.assertRaises(opmloc.InputError) as cm:
                opmloc.mne.make_info(p, sfreq)
            self.assertIn("sfreq", str(cm.exception))
        scaled = json.loads(json.dumps(p))
        scaled["device_to_head"] = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
        with self.assertRaises(opmloc.InputError) as cm:
            opmloc.mne.make_info(scaled, 1000.0)
        self.assertIn("device_to_head", str(cm.exception))
        with self.assertRaises(opmloc.InputError) as cm:  # a schedule is not a poses file
            opmloc.mne.apply_poses(opmloc.mne.make_info(p, 1000.0), opmloc.schedule(NOMINAL))
        self.assertIn("format", str(cm.exception))

    def test_a_sensor_without_any_pose_keeps_the_recordings_loc(self):
        p = opmloc.localize(NOMINAL, NOISY)["document"]
        info = opmloc.mne.make_info(p, 1000.0)
        before = info["chs"][6]["loc"].copy()  # S003-X
        moved = json.loads(json.dumps(p))
        s = moved["sensors"][2]
        moved["sensors"][2] = {"id": s["id"], "status": "moved"}
        opmloc.mne.apply_poses(info, moved)  # no layout: no nominal pose either
        np.testing.assert_array_equal(info["chs"][6]["loc"], before)
        self.assertIn(info["ch_names"][6], info["bads"])

    def test_time_zero_is_a_trigger_or_a_t0_not_both(self):
        import mne
        raw = mne.io.RawArray(np.zeros((1, 100)), mne.create_info(["STI101"], 1000.0, "stim"), verbose=False)
        for fn in (opmloc.mne.demodulate, opmloc.mne.clean):
            with self.assertRaises(opmloc.InputError) as cm:
                fn(raw, NOMINAL, {}, trigger="STI101", t0=0.1)
            self.assertIn("not both", str(cm.exception))
            with self.assertRaises(opmloc.InputError) as cm:
                fn(raw, NOMINAL, {}, t0=float("nan"))
            self.assertIn("t0", str(cm.exception))
            with self.assertRaises(opmloc.InputError) as cm:
                fn(raw.info, NOMINAL, {}, t0=0.0)
            self.assertIn("expected an mne.io.Raw", str(cm.exception))


if __name__ == "__main__":
    unittest.main(verbosity=2)
