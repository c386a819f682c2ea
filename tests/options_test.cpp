// Every Options struct's validate(): the defaults pass; a value outside its meaning is an
// InputError naming the field (never a flag, never NaN let through).
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <string>

#include "acquisition/channel_health.h"
#include "acquisition/coupling_simulator.h"
#include "acquisition/raw_input.h"
#include "io/exports.h"
#include "diagnosis/options.h"
#include "estimation/joint_solver.h"
#include "estimation/pair_estimator.h"
#include "network/localize.h"
#include "network/patent_method.h"
#include "tracking/motion_models.h"
#include "tracking/pose_ekf.h"
#include "tracking/tracker.h"

using namespace opmloc;

namespace {

template <class O>
void expect_refused(O o, const std::function<void(O*)>& spoil, const std::string& field) {
  EXPECT_NO_THROW(o.validate()) << "defaults of the struct holding " << field;
  spoil(&o);
  try {
    o.validate();
    ADD_FAILURE() << field << ": a bad value passed validate()";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.rfind(field, 0), 0u) << what;
    EXPECT_EQ(what.find("--"), std::string::npos) << "a flag in a library message: " << what;
  }
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

}  // namespace

TEST(Options, EveryValidateRefusesValuesOutsideTheirMeaningNamingTheField) {
  expect_refused<DiagnosisOptions>({}, [](auto* o) { o->false_alarm = 0.0; }, "false_alarm");
  expect_refused<DiagnosisOptions>({}, [](auto* o) { o->relative_factor = kNaN; }, "relative_factor");
  expect_refused<DiagnosisOptions>({}, [](auto* o) { o->pairs_per_sensor = 0; }, "pairs_per_sensor");
  expect_refused<JointOptions>({}, [](auto* o) { o->num_threads = 0; }, "num_threads");
  expect_refused<JointOptions>({}, [](auto* o) { o->distances.push_back({SensorIndex(0), SensorIndex(1), 0.1, -1}); },
                               "distances: sigma");
  expect_refused<JointOptions>({}, [](auto* o) { o->loss = Loss::student_t(-4); }, "loss");
  expect_refused<ProblemOptions>({}, [](auto* o) { o->distances.push_back({SensorIndex(2), SensorIndex(2), 0.1, 1e-6}); },
                                 "distances");
  expect_refused<ProblemOptions>({}, [](auto* o) { o->loss = Loss::huber(-1); }, "loss");
  expect_refused<SolveOptions>({}, [](auto* o) { o->num_threads = 0; }, "num_threads");
  expect_refused<SolveOptions>({}, [](auto* o) { o->hand_over_cost_change = kNaN; }, "hand_over_cost_change");
  expect_refused<EkfOptions>({}, [](auto* o) { o->gate_probability = 1.5; }, "gate_probability");
  expect_refused<EkfOptions>({}, [](auto* o) { o->p0_position = 0; }, "p0_position");
  expect_refused<EkfOptions>({}, [](auto* o) { o->q_rotation = std::numeric_limits<double>::infinity(); }, "q_rotation");
  expect_refused<PatentOptions>({}, [](auto* o) { o->zone_radius = -0.1; }, "zone_radius");
  expect_refused<PatentOptions>({}, [](auto* o) { o->propagation_draws = -1; }, "propagation_draws");
  expect_refused<PairOptions>({}, [](auto* o) { o->max_iterations = 0; }, "max_iterations");
  expect_refused<TrackerOptions>({}, [](auto* o) { o->hop = kNaN; }, "hop");
  expect_refused<TrackerOptions>({}, [](auto* o) { o->ekf.max_iterations = 0; }, "max_iterations");
  expect_refused<TrackerOptions>({}, [](auto* o) { o->window = 0; }, "window");
  EXPECT_THROW(evolution_from_string("spline", "evolution"), InputError);
  EXPECT_THROW(track_init_from_string("warm", "init"), InputError);
  expect_refused<ChannelHealthOptions>({}, [](auto* o) { o->dead_fraction = 2; }, "dead_fraction");
  expect_refused<ChannelHealthOptions>({}, [](auto* o) { o->min_flat_run = 1; }, "min_flat_run");
  expect_refused<MotionModelsOptions>({}, [](auto* o) { o->still_scale = 0; }, "still_scale");
  expect_refused<LocalizeOptions>({}, [](auto* o) { o->diagnosis.systematic_fraction = 0; }, "systematic_fraction");
  expect_refused<LocalizeOptions>({}, [](auto* o) { o->patent.refine_passes = -2; }, "refine_passes");
  expect_refused<LocalizeOptions>({}, [](auto* o) { o->init_zone_radius = 0; }, "init_zone_radius");
  expect_refused<CouplingSimOptions>({}, [](auto* o) { o->window = 0; }, "window");
  expect_refused<CouplingSimOptions>({}, [](auto* o) { o->noise_density = kNaN; }, "noise_density");
  expect_refused<RawInputOptions>({}, [](auto* o) { o->t0 = -1; }, "t0");
  expect_refused<RawInputOptions>({}, [](auto* o) { o->linear_range = 2; }, "linear_range");
  ExportOptions fil;
  fil.format = ExportFormat::kFil;
  EXPECT_THROW(export_format("bids", "format"), InputError);
  EXPECT_EQ(export_format("spm", "format"), ExportFormat::kSpm);
  expect_refused<ExportOptions>(fil, [](auto* o) { o->head_frame = true; }, "frame");
}
