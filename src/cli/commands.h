// opmloc/cli/commands.h — the `opmloc` command: one registration function per command
// (its options bound to a library options struct, its run function), the shared error
// handling and progress display.
//
// Errors: every failure ends in one line "opmloc: <file>: <key>: <reason>" on stderr and
// exit status 2 (bad input, an unusable result, or an internal failure, which says so).
// Library messages name option fields ("duration_per_source: ..."); the CLI rewrites a
// leading field name into the flag that sets it ("--duration-per-source: ...").
#pragma once

#include <CLI/CLI.hpp>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "acquisition/raw_input.h"
#include "acquisition/schedule.h"
#include "io/couplings_io.h"
#include "io/layout_json.h"
#include "io/poses_io.h"
#include "estimation/loss.h"
#include "io/layout.h"
#include "physics/coupling.h"

namespace opmloc::cli {

/// A registered command: run() is called when its subcommand was given.
struct Command {
  CLI::App* app = nullptr;
  std::function<int()> run;
};

bool quiet();
bool progress_enabled();
void progress(const std::string& stage, double fraction);
/// Informational line on stderr (muted by --quiet).
void info(const char* fmt, ...) __attribute__((format(printf, 1, 2)));
/// A warning or a fault line on stderr: printed even with --quiet (which mutes progress
/// and informational lines only).
void warn(const char* fmt, ...) __attribute__((format(printf, 1, 2)));

/// Throws InputError when the output is one of the inputs (or inside an input directory);
/// `flag` names the option in the message.
void check_output(const std::string& output, const std::vector<std::string>& inputs,
                  const std::string& flag = "--output");
/// check_output, and for a file: refused at once when it could not be written (a
/// directory, a directory that does not exist), before a long computation.
void check_output_file(const std::string& output, const std::vector<std::string>& inputs,
                       const std::string& flag = "--output");

/// Largest array the commands take (pairs grow as its square: 10^4 sensors are 10^8
/// pairs at most); a larger layout is refused at once with that reason.
inline constexpr int kMaxSensors = 10000;
/// read_layout, and the size limit (InputError "path: sensors: ...").
Layout read_layout_within_limits(const std::string& path);

/// The "next stage accepts it" rule for layouts and schedules: the serialized file is
/// parsed back with the reader of the command that consumes it (localize, demodulate)
/// before it is written.
void write_layout_checked(const std::string& path, const Layout& layout);
void write_schedule_checked(const std::string& path, const ScheduleFile& schedule, const Layout& layout);

/// `--model exact|dipole`; anything else is an InputError naming the flag.
FieldModel field_model(const std::string& s);
/// `--loss none|huber:K|student:NU|cauchy:C` (validated); anything else is an InputError
/// naming the flag.
Loss parse_loss(const std::string& s);

/// "LO,HI" (Hz) into two numbers, 0 <= LO < HI (LO <= HI when `equal_ok`); empty text
/// leaves them unchanged. Throws InputError "FLAG: expected LO,HI in Hz, got ...".
void parse_range(const std::string& text, const char* flag, double* lo, double* hi, bool equal_ok = false);

/// A vendor recording's time zero and linear range, shared by `demodulate`, `clean` and
/// `track`: --trigger and --t0 (each excludes the other) and --linear-range, into `ri`
/// (its layout and schedule are the command's own options).
void add_vendor_input_options(CLI::App* c, RawInputOptions* ri, const std::string& linear_range_help);

Command register_layout(CLI::App& app);
Command register_couplings(CLI::App& app);
Command register_simulate(CLI::App& app);
Command register_demodulate(CLI::App& app);
Command register_schedule(CLI::App& app);
Command register_plan(CLI::App& app);
Command register_clean(CLI::App& app);
Command register_localize(CLI::App& app);
Command register_crb(CLI::App& app);
Command register_track(CLI::App& app);
Command register_report(CLI::App& app);
Command register_export(CLI::App& app);
Command register_demo(CLI::App& app);

}  // namespace opmloc::cli
