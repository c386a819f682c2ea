// opmloc/acquisition/recording_json.h — the sidecar `recording.json` ("opmloc.recording/1",
// docs/recording.md) as a JSON document: what write_recording / read_recording use, and
// the Python bindings' in-memory form.
#pragma once

#include <string>

#include "acquisition/recording.h"
#include "io/json_util.h"

namespace opmloc {

Json recording_to_json(const RecordingInfo& r);
/// Throws InputError "file: key: reason".
RecordingInfo recording_from_json(const Json& j, const std::string& file);

}  // namespace opmloc
