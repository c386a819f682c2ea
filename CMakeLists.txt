cmake_minimum_required(VERSION 3.25)
project(opmloc VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(OPMLOC_BUILD_TESTS "Build the GoogleTest suite" ON)
option(OPMLOC_BUILD_BENCH "Build the Google Benchmark targets" ON)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Ceres 2.1 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Threads REQUIRED)
find_package(glog REQUIRED)
find_package(LAPACK REQUIRED)  # liblapack3 (OpenBLAS-backed when libopenblas0 is installed)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)  # libmatio-dev: MAT files for FieldTrip / SPM

add_compile_options(-Wall -Wextra)

# Sanitizers (scripts/check_sanitizers.sh): OPMLOC_SANITIZE=address,undefined builds
# everything instrumented; any finding aborts the test that hit it.
set(OPMLOC_SANITIZE "" CACHE STRING "comma-separated -fsanitize= list (e.g. address,undefined)")
if(OPMLOC_SANITIZE)
  add_compile_options(-fsanitize=${OPMLOC_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all
                      -Wno-maybe-uninitialized)  # GCC 12 false positives in std::regex under ASan
  add_link_options(-fsanitize=${OPMLOC_SANITIZE})
endif()
# libFuzzer targets (clang only; tests/fuzz, scripts/fuzz.sh): the libraries are built
# with coverage instrumentation, each target links -fsanitize=fuzzer.
option(OPMLOC_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
if(OPMLOC_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

# physics: the forward model, templated on the scalar type (headers), and the closed-loop
# network solve.
# The version: one source (project VERSION above) -> opmloc_version.h (the CLI's --version,
# every output file's "opmloc_version") and the Python package's _version.py.
configure_file(src/opmloc_version.h.in ${CMAKE_BINARY_DIR}/generated/opmloc_version.h @ONLY)

add_library(opmloc_physics STATIC src/physics/closed_loop.cpp src/physics/cell.cpp src/math/statistics.cpp src/math/dense.cpp)
target_include_directories(opmloc_physics PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/src> $<BUILD_INTERFACE:${CMAKE_BINARY_DIR}/generated>
  $<INSTALL_INTERFACE:include/opmloc>)
target_link_libraries(opmloc_physics PUBLIC Eigen3::Eigen LAPACK::LAPACK)

# io: layout / couplings / poses files.
add_library(opmloc_io STATIC
  src/io/file_util.cpp
  src/io/json_util.cpp
  src/io/fault_kind.cpp
  src/io/layout.cpp
  src/io/layout_json.cpp
  src/io/couplings_io.cpp
  src/io/couplings_fast.cpp
  src/io/couplings_bin.cpp
  src/io/run_summary_json.cpp
  src/io/poses_io.cpp
  src/io/exports.cpp
  src/io/tsv_table.cpp
  src/io/head_pos_io.cpp
  src/io/mat_file.cpp
  src/io/fif_reader.cpp
  src/io/fif_writer.cpp
  src/io/fil_reader.cpp)
target_link_libraries(opmloc_io PUBLIC opmloc_physics nlohmann_json::nlohmann_json Threads::Threads PRIVATE PkgConfig::MATIO)

# acquisition: coupling-level simulator (and, later, recordings and demodulation).
add_library(opmloc_acquisition STATIC
  src/acquisition/faults.cpp
  src/acquisition/channel_health.cpp
  src/acquisition/span_check.cpp
  src/acquisition/coupling_simulator.cpp
  src/acquisition/npy.cpp
  src/acquisition/recording.cpp
  src/acquisition/recording_simulator.cpp
  src/acquisition/emission_plan.cpp
  src/acquisition/ambient_field.cpp
  src/acquisition/demodulator.cpp
  src/acquisition/demodulator_design.cpp
  src/acquisition/demodulate.cpp
  src/acquisition/recording_flags.cpp
  src/acquisition/clean.cpp
  src/acquisition/clean_fif.cpp
  src/acquisition/schedule.cpp
  src/acquisition/raw_input.cpp
  src/acquisition/response.cpp
  src/acquisition/motion.cpp)
target_link_libraries(opmloc_acquisition PUBLIC opmloc_io Ceres::ceres)

# estimation: pair estimator, Fisher information / CRB, rigid fits, joint solver.
add_library(opmloc_estimation STATIC
  src/estimation/noise_model.cpp
  src/estimation/loss.cpp
  src/estimation/measurement_graph.cpp
  src/estimation/network_state.cpp
  src/estimation/chart.cpp
  src/estimation/edge_model.cpp
  src/estimation/gauge.cpp
  src/estimation/network_problem.cpp
  src/estimation/network_information.cpp
  src/estimation/network_ceres.cpp
  src/estimation/covariance.cpp
  src/estimation/model_error.cpp
  src/estimation/closed_loop_terms.cpp
  src/estimation/head_coils.cpp
  src/estimation/pair_estimator.cpp
  src/estimation/crb.cpp
  src/estimation/joint_solver.cpp
  src/estimation/metrics.cpp)
target_link_libraries(opmloc_estimation PUBLIC opmloc_io Ceres::ceres)
# No JSON in the estimators, the diagnosis, the network and the tracking: io/json_util.h
# refuses to compile there (tests/check_layers.py also follows every header).
target_compile_definitions(opmloc_estimation PRIVATE OPMLOC_NO_JSON)

# diagnosis: the fault tests (dead channels, polarities, swaps, moved sensors, outliers).
add_library(opmloc_diagnosis STATIC
  src/diagnosis/dead_channels.cpp
  src/diagnosis/reduce.cpp
  src/diagnosis/polarity.cpp
  src/diagnosis/absorbed_polarity.cpp
  src/diagnosis/assignment.cpp
  src/diagnosis/consistency.cpp)
target_link_libraries(opmloc_diagnosis PUBLIC opmloc_estimation)
target_compile_definitions(opmloc_diagnosis PRIVATE OPMLOC_NO_JSON)

# network: the patent's source rotation, averaging and chaining; the localization with
# its faults repaired.
add_library(opmloc_network STATIC
  src/network/patent_method.cpp
  src/network/faults.cpp
  src/network/localize.cpp)
target_link_libraries(opmloc_network PUBLIC opmloc_estimation opmloc_diagnosis)
target_compile_definitions(opmloc_network PRIVATE OPMLOC_NO_JSON)

# layouts: built-in helmets.
add_library(opmloc_layouts STATIC src/io/helmet_presets.cpp)
target_link_libraries(opmloc_layouts PUBLIC opmloc_io)

# tracking: the extended Kalman filter and the streaming tracker.
add_library(opmloc_tracking STATIC src/tracking/pose_ekf.cpp src/tracking/motion_models.cpp src/tracking/head_tracker.cpp
  src/tracking/tracker.cpp src/tracking/track_tsv.cpp)
target_link_libraries(opmloc_tracking PUBLIC opmloc_network opmloc_acquisition)
target_compile_definitions(opmloc_tracking PRIVATE OPMLOC_NO_JSON)

# planning: `opmloc plan`, the drive program that meets a target bound in the least time.
add_library(opmloc_planning STATIC src/planning/plan.cpp)
target_link_libraries(opmloc_planning PUBLIC opmloc_acquisition opmloc_estimation)

# report: self-contained HTML page.
add_library(opmloc_report STATIC src/report/report.cpp)
target_link_libraries(opmloc_report PUBLIC opmloc_estimation)

add_executable(opmloc src/cli/main.cpp src/cli/demo.cpp src/cli/cmd_layout.cpp src/cli/cmd_acquisition.cpp
  src/cli/cmd_localize.cpp src/cli/cmd_track.cpp src/cli/cmd_output.cpp src/cli/cmd_clean.cpp src/cli/cmd_plan.cpp)
target_link_libraries(opmloc PRIVATE opmloc_tracking opmloc_planning opmloc_layouts opmloc_report CLI11::CLI11 glog::glog)
set_target_properties(opmloc PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

# python: pybind11 module for Debian's /usr/bin/python3, package in build/python/opmloc.
option(OPMLOC_BUILD_PYTHON "Build the Python bindings" ON)
if(OPMLOC_BUILD_PYTHON)
  set(PYTHON_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python for the bindings")
  set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python for the bindings")
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(opmloc_python NO_EXTRAS src/python/bindings.cpp)
  target_link_libraries(opmloc_python PRIVATE opmloc_tracking opmloc_planning opmloc_network opmloc_layouts opmloc_acquisition)
  set_target_properties(opmloc_python PROPERTIES OUTPUT_NAME _core
    LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python/opmloc)
  file(GLOB OPMLOC_PY_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/opmloc/*.py)
  foreach(f ${OPMLOC_PY_FILES})
    get_filename_component(n ${f} NAME)
    configure_file(${f} ${CMAKE_BINARY_DIR}/python/opmloc/${n} COPYONLY)
  endforeach()
  configure_file(python/opmloc/_version.py.in ${CMAKE_BINARY_DIR}/python/opmloc/_version.py @ONLY)
endif()

# Install (cmake --install build --prefix P): P/bin/opmloc; the static libraries, headers
# (P/include/opmloc) and the CMake package (find_package(opmloc), targets opmloc::*);
# the Python package in P/${OPMLOC_PYTHON_INSTALL_DIR}/opmloc (Debian's dist-packages
# convention: found by /usr/bin/python3 with prefix /usr, else via PYTHONPATH).
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
set(OPMLOC_LIBRARIES opmloc_physics opmloc_io opmloc_acquisition opmloc_estimation opmloc_diagnosis
    opmloc_network opmloc_layouts opmloc_tracking opmloc_planning opmloc_report)
install(TARGETS opmloc RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# opmloc::opmloc: every library at once (one per layer otherwise, e.g. opmloc::opmloc_network).
add_library(opmloc_all INTERFACE)
target_link_libraries(opmloc_all INTERFACE ${OPMLOC_LIBRARIES})
set_target_properties(opmloc_all PROPERTIES EXPORT_NAME opmloc)
install(TARGETS ${OPMLOC_LIBRARIES} opmloc_all EXPORT opmlocTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY src/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/opmloc FILES_MATCHING PATTERN "*.h"
        PATTERN "cli" EXCLUDE PATTERN "python" EXCLUDE)
install(FILES ${CMAKE_BINARY_DIR}/generated/opmloc_version.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/opmloc)
set(OPMLOC_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/opmloc)
install(EXPORT opmlocTargets NAMESPACE opmloc:: DESTINATION ${OPMLOC_CMAKE_DIR})
configure_package_config_file(cmake/opmlocConfig.cmake.in ${CMAKE_BINARY_DIR}/opmlocConfig.cmake
                              INSTALL_DESTINATION ${OPMLOC_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_BINARY_DIR}/opmlocConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/opmlocConfig.cmake ${CMAKE_BINARY_DIR}/opmlocConfigVersion.cmake
        DESTINATION ${OPMLOC_CMAKE_DIR})
if(OPMLOC_BUILD_PYTHON)
  set(OPMLOC_PYTHON_INSTALL_DIR lib/python3/dist-packages CACHE STRING
      "where the Python package goes, relative to the install prefix")
  install(TARGETS opmloc_python LIBRARY DESTINATION ${OPMLOC_PYTHON_INSTALL_DIR}/opmloc)
  install(DIRECTORY ${CMAKE_BINARY_DIR}/python/opmloc/ DESTINATION ${OPMLOC_PYTHON_INSTALL_DIR}/opmloc
          FILES_MATCHING PATTERN "*.py" PATTERN "__pycache__" EXCLUDE)
endif()

if(OPMLOC_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  file(GLOB OPMLOC_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/*_test.cpp)
  add_executable(opmloc_tests ${OPMLOC_TEST_SOURCES})
  target_link_libraries(opmloc_tests PRIVATE opmloc_tracking opmloc_planning opmloc_layouts opmloc_report GTest::gtest_main)
  target_compile_definitions(opmloc_tests PRIVATE
    OPMLOC_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
    OPMLOC_BINARY="$<TARGET_FILE:opmloc>")
  include(GoogleTest)
  # `ctest -L fast`: the suites whose every test takes well under a second (units,
  # parsers, messages; about 8 s in all at -j2), for the edit-build-test loop. A new
  # suite that stays fast goes in this list; everything else is labelled `slow`.
  set(OPMLOC_FAST_SUITES MotionKind SampleFlagKind ContentHash FaultKind Loss Assignment Layout Coupling
      HeadFrame HeadPos CouplingsCommand FifWriter ParallelFor CouplingsCheck LayoutParser Messages Localize
      PairEstimator SpanCheck SE3 CouplingsText LoopField Demodulator FlagDiagnostics Recording ChannelHealth
      Plan Cli Hardening2 NetworkProblem Options CouplingsCompanion NoiseModel Gauge CouplingsReceivers
      RunSummary Chart MeasurementGraph)
  # The tests of those suites that each take ~0.7 s or more (whole commands with a solve or
  # a signal): labelled slow, so that `ctest -L fast` stays under 10 s at -j2.
  set(OPMLOC_SLOW_IN_FAST_SUITES
      Cli.OptionsThatWouldSilentlyDoNothingAreRefused
      Cli.QuietKeepsFaultAndWarningLines
      Plan.ConfidenceHoldsTheTargetForOneAcquisitionAndTakesLonger
      Cli.ErrorsNameTheirFlagOrFileAndComeAlone
      Cli.ContradictoryOptionsAreRefusedNotDropped
      Hardening2.SigtermDuringTheCommandsWriteLeavesNoTemporary
      Cli.LocalizeTakesALossAndRejectsABadOneNamingTheFlag
      SpanCheck.ShortSpansAreRefusedOrEverySensorIsWithinItsStd
      Hardening2.NewSamplesBesideAnOldSidecarAreRefused
      Hardening2.DemodulateNeverOverwritesTheRecordingsSidecars
      Hardening2.ALayoutChannelMissingFromTheFileGivesCouplingsLocalizeAccepts
      Hardening2.AllNaNSamplesGiveNoPairsAndExitTwo
      Plan.APlayedProgramLocalizesNearItsPrediction
      Cli.OptionValuesAreRefusedByNameNeverReplacedByADefault)
  list(TRANSFORM OPMLOC_FAST_SUITES APPEND ".*" OUTPUT_VARIABLE _fast_patterns)
  list(JOIN _fast_patterns ":" _fast_filter)
  list(JOIN OPMLOC_SLOW_IN_FAST_SUITES ":" _slow_exceptions)
  gtest_discover_tests(opmloc_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "${_fast_filter}-${_slow_exceptions}"
                       PROPERTIES LABELS fast)
  gtest_discover_tests(opmloc_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "-${_fast_filter}" PROPERTIES LABELS slow)
  gtest_discover_tests(opmloc_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "${_slow_exceptions}" PROPERTIES LABELS slow)
  add_test(NAME Architecture.CoreLayersSeeNoJsonAndNoFlagText
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/tests/check_layers.py ${CMAKE_CURRENT_SOURCE_DIR}/src)
  set_tests_properties(Architecture.CoreLayersSeeNoJsonAndNoFlagText PROPERTIES LABELS fast)
  add_test(NAME Recording.NumpyReadsTheSamplesInTwoLines
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/check_npy.sh $<TARGET_FILE:opmloc>)
  add_test(NAME Export.FieldTripGradLoadsInOctave
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/check_fieldtrip.sh $<TARGET_FILE:opmloc>)
  if(OPMLOC_BUILD_PYTHON)
    add_test(NAME Python.BindingsAndMneExport
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/tests/python_test.py)
    set_tests_properties(Python.BindingsAndMneExport PROPERTIES
      ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;MPLBACKEND=Agg;OPMLOC_BINARY=$<TARGET_FILE:opmloc>")
    add_test(NAME Python.CalibratedPosesExplainTheDataInMne
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/tests/mne_e2e_test.py)
    add_test(NAME Python.ApiTracksSchedulesExportsAndValidatesLikeTheCli
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/tests/python_api_test.py)
    add_test(NAME Example.FifRecordingToDipoleFitWithOpmlocPoses
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/examples/fif_to_dipole.py)
    add_test(NAME Python.CleanFifAgainstDriveFreeAndNotch
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/tests/clean_test.py)
    add_test(NAME Python.TrackAFifLikeItsDirectory
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/tests/track_vendor_test.py)
    set_tests_properties(Python.CalibratedPosesExplainTheDataInMne
                         Python.TrackAFifLikeItsDirectory
                         Python.ApiTracksSchedulesExportsAndValidatesLikeTheCli
                         Example.FifRecordingToDipoleFitWithOpmlocPoses
                         Python.CleanFifAgainstDriveFreeAndNotch PROPERTIES
      ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;MPLBACKEND=Agg;OPMLOC_BINARY=$<TARGET_FILE:opmloc>")
  endif()
  # The fuzz targets outside libFuzzer: the seed corpus and every kept reproducer.
  foreach(t layout couplings couplings_bin poses schedule npy recording fif fil)
    add_executable(replay_${t} tests/fuzz/fuzz_${t}.cpp tests/fuzz/replay_main.cpp)
    target_link_libraries(replay_${t} PRIVATE opmloc_acquisition)
    target_compile_definitions(replay_${t} PRIVATE OPMLOC_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
    set_target_properties(replay_${t} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz_replay)
    add_test(NAME Fuzz.${t}_CorpusAndRegressionsReplayWithoutFindings
             COMMAND replay_${t} ${CMAKE_CURRENT_SOURCE_DIR}/tests/fuzz/corpus/${t}
                     ${CMAKE_CURRENT_SOURCE_DIR}/tests/fuzz/regressions/${t})
    set_tests_properties(Fuzz.${t}_CorpusAndRegressionsReplayWithoutFindings PROPERTIES LABELS fast)
  endforeach()
  # Installed like a lab tool: the install tree's CLI and Python package agree on the
  # version, and a C++ program finds the CMake package and links.
  add_test(NAME Install.CliPythonAndCMakePackageFromThePrefix
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/check_install.sh ${CMAKE_BINARY_DIR} ${CMAKE_CURRENT_SOURCE_DIR})
  add_test(NAME Report.RendersInHeadlessChromiumWithoutErrors
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/check_report.sh $<TARGET_FILE:opmloc>)
endif()

if(OPMLOC_FUZZ)
  foreach(t layout couplings couplings_bin poses schedule npy recording fif fil)
    add_executable(fuzz_${t} tests/fuzz/fuzz_${t}.cpp)
    target_link_libraries(fuzz_${t} PRIVATE opmloc_acquisition)
    target_compile_definitions(fuzz_${t} PRIVATE OPMLOC_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    set_target_properties(fuzz_${t} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  endforeach()
endif()

if(OPMLOC_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_executable(opmloc_bench bench/bench_main.cpp)
  target_link_libraries(opmloc_bench PRIVATE opmloc_tracking opmloc_planning opmloc_layouts benchmark::benchmark)
  set_target_properties(opmloc_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
endif()
