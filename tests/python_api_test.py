"""The Python API as a lab uses it: the version, track / schedule / export / layout,
head coils through localize() into MNE, couplings arrays of every shape, numpydoc
docstrings, verbose= and progress, and input validation (InputError naming the argument).
Run: PYTHONPATH=build/python OPMLOC_BINARY=build/opmloc /usr/bin/python3 tests/python_api_test.py"""
import contextlib
import inspect
import io
import json
import os
import pydoc
import subprocess
import tempfile
import unittest

import numpy as np

import opmloc
import opmloc.mne

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
NOMINAL = os.path.join(DATA, "mini8_nominal_layout.json")
TRUE = os.path.join(DATA, "mini8_true_layout.json")
NOISY = os.path.join(DATA, "mini8_couplings_noisy.json")

PUBLIC = [n for n in opmloc.__all__ if inspect.isfunction(getattr(opmloc, n))]


class Version(unittest.TestCase):
    def test_cli_and_python_report_one_version(self):
        out = subprocess.run([os.environ["OPMLOC_BINARY"], "--version"], check=True, capture_output=True, text=True)
        self.assertEqual(out.stdout.strip(), opmloc.__version__)
        self.assertRegex(opmloc.__version__, r"^\d+\.\d+\.\d+$")

    def test_every_output_document_carries_the_version(self):
        c = opmloc.couplings(TRUE)
        self.assertEqual(c["document"]["opmloc_version"], opmloc.__version__)
        self.assertEqual(opmloc.localize(NOMINAL, c)["summary"]["opmloc_version"], opmloc.__version__)
        self.assertEqual(opmloc.crb(TRUE, window=0.2)["summary"]["opmloc_version"], opmloc.__version__)
        self.assertEqual(opmloc.schedule(NOMINAL)["opmloc_version"], opmloc.__version__)
        _, info = opmloc.simulate(TRUE, duration_per_source=0.1)
        self.assertEqual(info["opmloc_version"], opmloc.__version__)


class Docstrings(unittest.TestCase):
    def test_every_public_function_documents_parameters_returns_raises_examples(self):
        self.assertGreaterEqual(len(PUBLIC), 10)
        for name in PUBLIC:
            text = pydoc.render_doc(getattr(opmloc, name), renderer=pydoc.plaintext)
            for section in ("Parameters", "Returns", "Raises", "Examples"):
                self.assertIn(f"{section}\n", text, f"opmloc.{name}: no {section} section")
            sig = inspect.signature(getattr(opmloc, name))
            self.assertIn("verbose", sig.parameters, f"opmloc.{name}: no verbose=")
            for p in sig.parameters:
                self.assertIn(p, text, f"opmloc.{name}: parameter {p} undocumented")


class HeadCoils(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.nominal, cls.truth = opmloc.layout("adult16", head_coils=4, seed=4)
        cls.c = opmloc.couplings(cls.truth, noise_density=50e-15, window=0.5, seed=2)
        cls.p = opmloc.localize(cls.nominal, cls.c)

    def test_layout_writes_nominal_and_true_helmets_with_labelled_head_coils(self):
        self.assertEqual(len(self.nominal["sensors"]), 16)
        self.assertEqual([h.get("label") for h in self.truth["head_coils"]][:3], ["nasion", "lpa", "rpa"])
        d = [np.linalg.norm(np.subtract(a["position"], b["position"]))
             for a, b in zip(self.nominal["sensors"], self.truth["sensors"])]
        self.assertGreater(max(d), 1e-3)  # the truth is perturbed (4 mm flex)

    def test_couplings_of_mixed_shapes_are_padded_arrays_with_their_shapes(self):
        c = self.c
        k = len(c["source"])
        self.assertEqual(c["coupling"].shape, (k, 3, 3))
        self.assertEqual(c["shape"].shape, (k, 2))
        ids = {h["id"] for h in self.truth["head_coils"]}
        head = np.array([s in ids for s in c["source"]])
        self.assertTrue(head.any() and (~head).any())
        np.testing.assert_array_equal(c["shape"][head], [[3, 1]] * head.sum())
        self.assertTrue(np.isnan(c["coupling"][head][:, :, 1:]).all())
        self.assertTrue(np.isfinite(c["coupling"][~head]).all() and np.isfinite(c["coupling"][head][:, :, 0]).all())
        # the arrays go back into localize as they are, with the document's result
        q = opmloc.localize(self.nominal, {k_: c[k_] for k_ in ("source", "receiver", "coupling", "sigma", "shape")})
        np.testing.assert_allclose(q["position"], self.p["position"], atol=1e-12)

    def test_localize_takes_the_robust_loss_as_the_cli_does(self):
        q = opmloc.localize(self.nominal, self.c, loss="student:4")
        self.assertEqual(q["status"].count("ok"), len(self.nominal["sensors"]))
        # clean data: the Student-t estimate is the least-squares one to within its std
        # (weights (nu + d) / (nu + s) move with each coupling's chi2: a fraction of sigma)
        r = np.abs(q["position"] - self.p["position"]) / self.p["position_std"]
        self.assertLess(np.sqrt(np.mean(r ** 2)), 1.0)
        self.assertLess(r.max(), 4.0)
        for bad, needle in (("student", "loss: expected"), ("student:-4", "loss: the degrees of freedom")):
            with self.assertRaises(opmloc.InputError) as cm:
                opmloc.localize(self.nominal, self.c, loss=bad)
            self.assertIn(needle, str(cm.exception))
            self.assertNotIn("--", str(cm.exception))

    def test_localize_returns_the_head_coils_and_device_to_head(self):
        h = self.p["head_coils"]
        self.assertEqual(len(h["id"]), 4)
        self.assertEqual(h["position"].shape, (4, 3))
        self.assertEqual(h["label"][:3], ["nasion", "lpa", "rpa"])
        T = self.p["device_to_head"]
        self.assertEqual(T.shape, (4, 4))
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        # the nasion lies on the head frame's +y axis, LPA and RPA on its x axis
        nas, lpa, rpa = (T[:3, :3] @ h["position"][i] + T[:3, 3] for i in range(3))
        self.assertLess(abs(nas[0]), 1e-9)
        self.assertGreater(nas[1], 0.05)
        self.assertLess(abs(lpa[1]) + abs(rpa[1]), 1e-9)

    def test_make_info_accepts_what_localize_returns_and_carries_dev_head_t(self):
        info = opmloc.mne.make_info(self.p, sfreq=1000.0, layout=self.nominal)
        self.assertEqual(len(info["ch_names"]), 48)
        np.testing.assert_allclose(info["dev_head_t"]["trans"], self.p["device_to_head"], atol=1e-12)
        self.assertEqual(info["dev_head_t"]["from"], 1)  # FIFFV_COORD_DEVICE
        self.assertGreaterEqual(len(info["dig"]), 3)


class Commands(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.mkdtemp()

    def test_short_spans_are_refused_unless_allowed_and_then_warned(self):
        with self.assertRaisesRegex(opmloc.InputError, "cycle"):
            opmloc.simulate(TRUE, duration_per_source=0.05)
        x, info = opmloc.simulate(TRUE, duration_per_source=0.05, allow_short_spans=True, seed=3)
        with self.assertRaisesRegex(opmloc.InputError, "lengthen the spans"):
            opmloc.demodulate(x, info)
        import warnings
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            c = opmloc.demodulate(x, info, allow_short_spans=True)
        self.assertGreater(len(c["source"]), 0)
        self.assertTrue(any("short" in str(w.message) or "cycle" in str(w.message) for w in caught),
                        [str(w.message) for w in caught])

    def test_duration_without_motion_fills_or_is_refused_as_on_the_cli(self):
        x, info = opmloc.simulate(TRUE, duration_per_source=0.1, duration=3.2, seed=3)
        self.assertEqual(x.shape[0], round(3.2 * info["sample_rate"]))  # four rotations of the 8 sources
        with self.assertRaisesRegex(opmloc.InputError, "duration: 0.5 s holds the spans of 5 of the 8 sources"):
            opmloc.simulate(TRUE, duration_per_source=0.1, duration=0.5)

    def test_schedule_plays_one_span_per_source_and_writes_its_files(self):
        out = os.path.join(self.tmp, "s.json")
        s = opmloc.schedule(NOMINAL, protocol="tdm", duration_per_source=0.3, output=out,
                            waveforms=os.path.join(self.tmp, "w"), waveform_rate=2000.0)
        self.assertEqual([x["source"] for x in s["spans"]], [f"S00{i}" for i in range(1, 9)])
        self.assertAlmostEqual(s["spans"][-1]["t_stop"], 8 * 0.3, places=6)
        with open(out) as f:
            self.assertEqual(json.load(f)["spans"], s["spans"])
        self.assertTrue(os.path.exists(os.path.join(self.tmp, "w", "waveforms.json")))

    def test_plan_emits_several_sources_at_once_and_predicts_its_bound(self):
        out = os.path.join(self.tmp, "plan.json")
        nominal, _ = opmloc.layout("adult16", head_coils=3, seed=4)  # head coils emit in every group
        s = opmloc.plan(nominal, target_position=150e-6, target_axis=np.deg2rad(0.5), output=out)
        p = s["plan"]
        self.assertLessEqual(p["rms_position"], 150e-6)
        self.assertTrue(p["targets_met"])
        together = {}
        for x in s["spans"]:
            together.setdefault((x["t_start"], x["t_stop"]), []).append(x["source"])
        self.assertGreater(max(len(v) for v in together.values()), 1)  # sources at once
        self.assertAlmostEqual(max(x["t_stop"] for x in s["spans"]), p["duration"], places=9)
        self.assertLess(p["duration"], p["sequential_duration"])
        with open(out) as f:
            self.assertEqual(json.load(f)["plan"], p)
        with self.assertRaisesRegex(opmloc.InputError, "target_position"):
            opmloc.plan(nominal, target_position=-1.0)

    def test_export_writes_the_fieldtrip_and_fil_files(self):
        import scipy.io
        p = opmloc.localize(NOMINAL, NOISY)
        files = opmloc.export(p, "fieldtrip", os.path.join(self.tmp, "grad.mat"), layout=NOMINAL)
        self.assertEqual(files, [os.path.join(self.tmp, "grad.mat")])
        g = scipy.io.loadmat(files[0], simplify_cells=True)["grad"]
        np.testing.assert_allclose(g["chanpos"][0], p["position"][0], atol=1e-12)
        files = opmloc.export(p["document"], "fil", os.path.join(self.tmp, "sub"))
        self.assertTrue(any(f.endswith("_positions.tsv") for f in files))

    def test_track_recovers_a_static_array_anchored_by_fixed_sources(self):
        nominal, truth = opmloc.layout("adult8", external_sources=3, seed=5)
        rec = opmloc.simulate(truth, motion="nod", duration=1.5, seed=3, ambient="shielded")
        t = opmloc.track(nominal, rec, output=os.path.join(self.tmp, "t.tsv"))
        w = len(t["time"])
        self.assertGreater(w, 5)
        self.assertEqual(t["position"].shape, (w, 8, 3))
        self.assertEqual(t["axes"].shape, (w, 8, 3, 3))
        self.assertEqual(t["mode"], "independent")
        # at rest for the first 0.5 s (the motion ramps in): the first windows are the truth
        p0 = np.array([s["position"] for s in truth["sensors"]])
        err = np.linalg.norm(t["position"][0] - p0, axis=1)
        print(f"\n  track: {w} windows, first-window position error max {err.max() * 1e3:.3f} mm", end=" ")
        self.assertLess(err.max(), 1e-3)
        self.assertTrue(os.path.getsize(os.path.join(self.tmp, "t.tsv")) > 0)

    def test_track_reads_a_recording_directory(self):
        out = os.path.join(self.tmp, "rec")
        subprocess.run([os.environ["OPMLOC_BINARY"], "simulate", "--layout", TRUE, "--output", out,
                        "--duration-per-source", "0.3", "-q"], check=True)
        t = opmloc.track(NOMINAL, out, window=0.2, hop=0.2)
        self.assertEqual(t["position"].shape[1:], (8, 3))
        self.assertEqual(len(t["status"]), len(t["time"]))


class Verbose(unittest.TestCase):
    def _stderr(self, verbose):
        buf = io.StringIO()
        with contextlib.redirect_stderr(buf):
            opmloc.simulate(TRUE, duration_per_source=0.1, verbose=verbose)
        return buf.getvalue()

    def test_debug_shows_progress_anywhere_and_false_mutes_it(self):
        self.assertIn("simulate", self._stderr("DEBUG"))  # a tqdm bar where tqdm is installed
        import sys
        saved = sys.modules.get("tqdm")
        sys.modules["tqdm"] = None  # without tqdm: "[stage] NN%" lines, up to 100 %
        try:
            self.assertIn("[simulate] 100%", self._stderr(10))
        finally:
            if saved is None:
                del sys.modules["tqdm"]
            else:
                sys.modules["tqdm"] = saved
        self.assertEqual(self._stderr(False), "")
        self.assertEqual(self._stderr(None), "")  # INFO: only on a terminal

    def test_a_bad_verbose_is_an_input_error(self):
        for v in ("LOUD", 1.5, [], "info "):
            with self.assertRaises(opmloc.InputError):
                opmloc.couplings(TRUE, verbose=v)


class Validation(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.x, cls.info = opmloc.simulate(TRUE, duration_per_source=0.1, seed=1)

    def _raises(self, call, *words):
        with self.assertRaises(opmloc.InputError) as cm:
            call()
        msg = str(cm.exception)
        for w in words:
            self.assertIn(w, msg)
        self.assertNotIn("--", msg, f"a CLI flag in a Python error: {msg}")
        return msg

    def test_complex_samples_are_refused(self):
        self._raises(lambda: opmloc.demodulate(self.x.astype(complex), self.info), "samples", "complex")
        self._raises(lambda: opmloc.track(NOMINAL, (self.x + 0j, self.info)), "complex")

    def test_a_sample_of_one_tesla_is_refused(self):
        y = self.x.copy()
        y[10, 2] = 1.0
        self._raises(lambda: opmloc.demodulate(y, self.info), "samples", "sample 10, channel 2", "not a magnetometer")
        y[10, 2] = np.inf
        self._raises(lambda: opmloc.demodulate(y, self.info), "samples")

    def test_couplings_lists_of_mismatched_lengths_are_refused(self):
        c = opmloc.couplings(TRUE)
        bad = {"source": c["source"], "receiver": c["receiver"][:-1], "coupling": c["coupling"]}
        self._raises(lambda: opmloc.localize(NOMINAL, bad), "receiver", "lengths")
        bad = {"source": c["source"], "receiver": c["receiver"], "coupling": list(c["coupling"])[:3]}
        self._raises(lambda: opmloc.localize(NOMINAL, bad), "coupling")

    def test_non_integer_seeds_are_refused(self):
        for seed in (1.5, 2.0, "3", True, -1, 2 ** 64):
            self._raises(lambda: opmloc.couplings(TRUE, seed=seed), "seed")
        self._raises(lambda: opmloc.simulate(TRUE, seed=1.5), "seed")
        self._raises(lambda: opmloc.layout("adult8", seed=0.5), "seed")
        opmloc.couplings(TRUE, seed=np.uint64(7))  # numpy integers are integers

    def test_paths_with_an_embedded_nul_are_refused(self):
        self._raises(lambda: opmloc.localize(NOMINAL + "\0x", NOISY), "layout", "NUL")
        self._raises(lambda: opmloc.read_raw("a\0b.fif"), "path", "NUL")
        self._raises(lambda: opmloc.export(NOISY, "fil", "/tmp/a\0b"), "NUL")
        self._raises(lambda: opmloc.track(NOMINAL, "rec\0"), "recording", "NUL")

    def test_every_kind_of_bad_argument_to_the_new_functions_raises_input_error_only(self):
        bad = [None, "abc", -1, 1e308, float("nan"), [], {}, {"format": 3}, b"x", 3 + 4j, "/nonexistent", "/tmp",
               "a\0b", (1, 2), np.zeros((3, 3), complex)]
        p = opmloc.localize(NOMINAL, NOISY)
        calls = [
            lambda a: opmloc.layout(a), lambda a: opmloc.layout("adult8", head_coils=a),
            lambda a: opmloc.layout("adult8", flex=a), lambda a: opmloc.layout("adult8", miscalibrate=a),
            lambda a: opmloc.schedule(a), lambda a: opmloc.schedule(NOMINAL, protocol=a),
            lambda a: opmloc.schedule(NOMINAL, source_order=a), lambda a: opmloc.schedule(NOMINAL, output=a),
            lambda a: opmloc.export(a, "fil", "x"), lambda a: opmloc.export(p, a, "x"),
            lambda a: opmloc.export(p, "fil", a), lambda a: opmloc.track(a, (self.x, self.info)),
            lambda a: opmloc.track(NOMINAL, a), lambda a: opmloc.track(NOMINAL, (self.x, self.info), window=a),
            lambda a: opmloc.track(NOMINAL, (self.x, self.info), evolution=a),
            lambda a: opmloc.simulate(TRUE, motion=a), lambda a: opmloc.localize(NOMINAL, NOISY, verbose=a),
        ]
        leaks = []
        cwd = os.getcwd()
        os.chdir(tempfile.mkdtemp())  # "abc" is a valid output path: written here
        try:
            for k, call in enumerate(calls):
                for a in bad:
                    try:
                        call(a)
                    except opmloc.InputError:
                        pass
                    except Exception as e:  # noqa: BLE001 - the test is that nothing else escapes
                        leaks.append((k, repr(a), type(e).__name__, str(e)[:80]))
        finally:
            os.chdir(cwd)
        self.assertEqual(leaks, [])

    def test_errors_name_python_arguments_not_cli_flags(self):
        self._raises(lambda: opmloc.couplings(TRUE, noise_density=1.0), "noise_density")
        self._raises(lambda: opmloc.couplings(TRUE, max_distance=-1.0), "max_distance")
        self._raises(lambda: opmloc.simulate(TRUE, motion="wobble"), "motion")
        self._raises(lambda: opmloc.layout("child12"), "preset")
        self._raises(lambda: opmloc.simulate(TRUE, zone=-1.0), "zone:")
        self._raises(lambda: opmloc.simulate(TRUE, motion="nod", duration=-3.0), "duration")


if __name__ == "__main__":
    unittest.main(verbosity=2)
