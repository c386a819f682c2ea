#include "acquisition/raw_input.h"

#include <filesystem>

namespace opmloc {

RecordingInfo read_any_recording(const std::string& path, const RawInputOptions& o, std::vector<double>* samples) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    if (!o.schedule.empty() || !o.trigger.empty() || std::isfinite(o.t0))
      throw InputError("--schedule/--trigger/--t0: a recording directory carries its own schedule");
    return read_recording(path, samples);
  }
  throw InputError(path + ": not a recording directory");
}

}  // namespace opmloc
