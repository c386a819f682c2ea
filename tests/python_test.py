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
        updated = opmloc.mne.apply_poses(info, self.poses)
        self.assertEqual(len(updated), 24)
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


if __name__ == "__main__":
    unittest.main(verbosity=2)
