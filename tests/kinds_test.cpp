// The kinds that files name by string (fault, motion, sample flag): one enum each, the
// names converted in one place, and messages that name the key (the CLI adds the flag).
#include <gtest/gtest.h>

#include "acquisition/motion.h"
#include "acquisition/recording.h"
#include "io/fault_kind.h"
#include "io/helmet_presets.h"
#include "io/poses_io.h"
#include "test_util.h"

using namespace opmloc;

TEST(FaultKind, EveryKindRoundTripsThroughItsFileName) {
  for (int k = 0; k < static_cast<int>(FaultKind::kOther); ++k) {
    const FaultKind kind = static_cast<FaultKind>(k);
    EXPECT_EQ(fault_kind_from_string(to_string(kind)), kind) << to_string(kind);
  }
  EXPECT_STREQ(to_string(FaultKind::kSwapped), "swapped");
  EXPECT_STREQ(to_string(FaultKind::kCoilPolarity), "coil_polarity");
}

TEST(FaultKind, UnknownNameInAFileIsKeptByName) {
  const Json j = {{"kind", "a_new_kind"}, {"sensors", {"S001"}}, {"evidence", "from another tool"}};
  const Diagnostic d = diagnostic_from_json(j, "couplings: diagnostics[0]");
  EXPECT_EQ(d.kind, FaultKind::kOther);
  EXPECT_EQ(d.kind_name(), "a_new_kind");
  EXPECT_EQ(diagnostic_to_json(d)["kind"], "a_new_kind");
  const Diagnostic s = diagnostic_from_json({{"kind", "swapped"}, {"sensors", {"S001", "S002"}}}, "d");
  EXPECT_EQ(s.kind, FaultKind::kSwapped);
  EXPECT_EQ(diagnostic_to_json(s)["kind"], "swapped");
}

TEST(MotionKind, NamesRoundTripAndAnUnknownOneNamesTheKey) {
  for (MotionKind k : {MotionKind::kNod, MotionKind::kShake, MotionKind::kDrift, MotionKind::kSlip})
    EXPECT_EQ(motion_kind_from_string(to_string(k)), k);
  try {
    motion_kind_from_string("wobble");
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("motion: expected nod, shake, drift or slip", 0), 0u) << e.what();
  }
}

TEST(SampleFlagKind, NamesRoundTripAndAnUnknownOneIsOther) {
  for (SampleFlagKind k : {SampleFlagKind::kBlind, SampleFlagKind::kNonlinear, SampleFlagKind::kSaturated, SampleFlagKind::kDead})
    EXPECT_EQ(sample_flag_kind_from_string(to_string(k)), k);
  EXPECT_EQ(sample_flag_kind_from_string("glitch"), SampleFlagKind::kOther);
}

TEST(Messages, LibraryNamesTheKeyAndTheCliAddsTheFlag) {
  try {
    helmet_preset("child12");
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.rfind("preset: unknown preset", 0), 0u) << m;
    EXPECT_EQ(m.find("--"), std::string::npos) << m;
  }
  const std::string d = test::workdir("msg_");
  std::string err;
  test::expect_input_error(test::run_cli("layout --preset child12 --output " + d + "/L.json", &err), err,
                           "--preset: unknown preset");
}
