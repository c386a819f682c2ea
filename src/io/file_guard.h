// opmloc/io/file_guard.h — what the output rules of io/file_util.h need beyond writing:
// the inputs of a command (never replaced), the temporaries removed on a signal, bounded
// reads, and names and messages safe for files and terminals.
//
// write_file_parts (file_util.h) writes to a temporary ".opmloc.XXXXXX" (short: a legal
// 255-character name stays legal) in the directory of the file it replaces, symbolic
// links followed (the target is replaced, never the link), the replaced file's mode
// kept; devices, FIFOs and descriptors (/dev/stdout) are written in place, and a FIFO
// with no reader is refused rather than waited for.
#pragma once

#include <cstddef>
#include <string>

namespace opmloc {

/// The CLI's rule "every file a command reads is an input": while on, every file
/// read_file reads is recorded (device and inode) and every write refuses to replace one
/// of them. Off by default (a Python session may rewrite a file it read earlier).
void guard_inputs(bool on);
/// Records one more input (with the guard on).
void note_input(const std::string& path);
/// True when the file is one of the inputs recorded so far (with the guard on).
bool is_noted_input(const std::string& path);
/// The user asked to update this input in place (e.g. export --update-channels on the
/// recording's _channels.tsv): a write may now replace it.
void release_input(const std::string& path);
/// Throws InputError when a write of `path` would fail on its name: a directory, an input
/// of the command, or a directory that does not exist or cannot be written; with
/// `regular_only`, also a device, FIFO or descriptor (whose write could fail or block
/// after other files were written). For commands that write several files: every target
/// checked before the first is written.
void refuse_unwritable(const std::string& path, bool regular_only = false);
/// SIGINT, SIGTERM and SIGHUP unlink the temporaries of writes in progress, then end the
/// process by the signal as before (no ".opmloc.XXXXXX" left behind).
void remove_temporaries_on_signals();

/// At most the first `n` bytes of a file (a header, before deciding to read the rest).
std::string read_file_prefix(const std::string& path, size_t n);
/// Size in bytes of a regular file; -1 when it is missing or not a regular file.
long long file_size(const std::string& path);

/// Why a name (an id, a channel name) cannot go into TSV, MAT or FIF files ("" when it
/// can): empty, longer than 256 characters, a control character (tab, newline, ESC) or a
/// non-ASCII byte.
std::string name_problem(const std::string& name);

/// Control bytes (ESC, NUL, ...) as "\xNN": messages echo paths and names.
std::string escape_control(const std::string& s);

}  // namespace opmloc
