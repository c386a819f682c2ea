// opmloc/io/couplings_bin.h — the binary companion of a couplings file (issue 25): the
// same CouplingSet as raw little-endian numbers beside the JSON, so that `localize` reads
// 16,000 measurements in milliseconds instead of parsing ~20 MB of text.
//
// The JSON stays the contract and the truth. write_couplings writes it exactly as before
// and then `C.json.bin` (couplings_bin_path). The companion's header holds the size and
// content_hash64 of the JSON text it was written with; read_couplings reads the JSON
// file, hashes it, and uses the companion only when both match (and the companion is
// whole, of this version, and every measurement passes parse_couplings' rules against
// the layout). Anything else — no companion, a JSON edited since, a truncated or corrupt
// companion — and the JSON is parsed as before. A companion that cannot be written is a
// warning, never a failure. OPMLOC_NO_COUPLINGS_BIN=1: neither written nor read.
//
// Layout (docs/formats.md): a 48-byte header — magic "OPMLCBIN", u32 version (1), u32
// header size (48), u64 JSON size, u64 JSON hash, u64 payload size, u64 payload hash —
// then the payload: the id table, the measurements (flags, id indices, each block as
// u32 rows, u32 cols and row-major f64), and the receivers and diagnostics as the JSON
// text the file holds.
#pragma once

#include <optional>
#include <string>
#include <string_view>

#include "io/couplings_io.h"

namespace opmloc {

/// The companion of `json_path`: json_path + ".bin" (C.json -> C.json.bin).
std::string couplings_bin_path(const std::string& json_path);
/// False when OPMLOC_NO_COUPLINGS_BIN is set to anything but "" or "0" (or on a
/// big-endian host): companions are then neither written nor read.
bool couplings_bin_enabled();

/// The companion's bytes for `set`, whose JSON text (couplings_text) is `json_text`.
std::string couplings_bin_bytes(const CouplingSet& set, std::string_view json_text);
/// The header of a companion holding `payload`, tied to `json_text` (the fuzz target
/// frames arbitrary payloads with it).
std::string couplings_bin_header(std::string_view payload, std::string_view json_text);
/// The set a companion holds, resolved against `layout`; nullopt when it does not belong
/// to `json_text` (size, hash), is not whole or not of this version, its payload's hash
/// differs, or anything in it is what parse_couplings would refuse. Never reads beyond
/// `bin` and never throws.
std::optional<CouplingSet> couplings_from_bin(std::string_view bin, std::string_view json_text, const Layout& layout);

/// read_couplings' fast path: the companion of `json_path`, when there is one and it
/// decodes for `json_text` (the JSON file's bytes); else nullopt. Never throws.
std::optional<CouplingSet> read_couplings_bin(const std::string& json_path, std::string_view json_text,
                                              const Layout& layout);
/// Writes the companion of the JSON just written at `json_path` (a temporary renamed over
/// it). Never throws: a failure is one warning on stderr per process. Nothing when
/// disabled, when json_path is not a regular file (a FIFO) or is named through /dev or
/// /proc (/dev/stdout, even when redirected to a file).
void write_couplings_bin(const std::string& json_path, const CouplingSet& set, std::string_view json_text);

}  // namespace opmloc
