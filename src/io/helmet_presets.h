// opmloc/io/helmet_presets.h — built-in helmets: sensors on a realistic adult head
// surface (ellipsoidal scalp, semi-axes 7.5 x 9.5 x 8.5 cm, cap above the ears), vapour
// cell 6.5 mm off the scalp, sensor z axis along the outward normal, the patent's coils
// (1 cm Helmholtz pairs, 1 mA). Presets: "adult<N>" (tri-axial, N = 4..256, e.g.
// adult32, adult64, adult128) and "adult<N>_single" (single-axis, z only).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "io/layout.h"

namespace opmloc {

/// Nominal layout of a preset; throws InputError "preset: ..." for an unknown name.
Layout helmet_preset(const std::string& name);

/// Names listed by --help.
std::vector<std::string> helmet_preset_examples();

/// Adds k (<= 5) fixed tri-axial coil sets (ids X1..Xk; loops of 2 cm radius, 20 turns,
/// 1 mA: 2.5e-5 A m^2, ~0.6 nT at 20 cm) on a ring 25 cm from the head centre, 5 cm above
/// the helmet origin, facing the head.
void add_external_sources(Layout* layout, int k);

/// Parses "gain=0.03,moment=0.03,axis_deg=2,coil_axis_deg=2" (any subset; fractions and
/// degrees); throws InputError naming `what` otherwise.
/// A typical OPM datasheet's tolerances: gains and moments 3 %, sensing and coil axes
/// 2 deg (the demo's miscalibration and priors).
Tolerances datasheet_tolerances();

Tolerances parse_tolerances_spec(const std::string& spec, const std::string& what);

/// Sets the tolerances of every sensor model (the default one and the sensors' own).
void set_tolerances(Layout* layout, const Tolerances& t);

/// Gives every sensor (default model included) MNE's reference vapour cell of an OPM
/// coil type (physics/cell.h) and that `coil_type`; throws InputError naming `what` for a
/// type without one.
void set_reference_cell(Layout* layout, int coil_type, const std::string& what);

/// A real array drawn from the tolerances: every sensor gets its own model whose measure
/// axes and coil axes are tilted (each perpendicular component ~ N(0, tol)), coil moments
/// scaled (turns, or the dipole moment, times 1 + N(0, tol)) and gains scaled
/// (1 + N(0, tol)); draws clipped at 3 sigma, seeded.
Layout miscalibrate(const Layout& truth, const Tolerances& t, std::uint64_t seed);

/// k (<= 8) head coils on the scalp under the preset helmet (ellipsoid of the presets):
/// nasion, lpa, rpa (labelled), then on the crown; small loops (radius 2 mm, 1 turn,
/// 0.5 mA: 6.3e-9 A m^2) with their axis along the scalp normal. Returns the true
/// positions and axes; `guess_error` (m) perturbs the positions written as guesses into
/// `nominal` (seeded), the axes there left along the normal.
void add_head_coils(Layout* nominal, Layout* truth, int k, double guess_error, std::uint64_t seed);

/// The conformable helmet as it sits on a head: every sensor displaced (normal std
/// flex_mm, tangential std flex_mm / 2; clipped at 2.5 sigma) and tilted (random axis,
/// angle with std tilt_deg, clipped at 2.5 sigma), seeded.
Layout perturb_layout(const Layout& nominal, double flex_m, double tilt_rad, std::uint64_t seed);

}  // namespace opmloc
