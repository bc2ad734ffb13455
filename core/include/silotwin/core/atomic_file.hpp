// Atomic file output: write to a temporary file beside the target, fsync, then rename over it, so
// that an interrupted run never leaves a half-written result and the previous file survives.
#pragma once

#include <filesystem>
#include <string>

namespace silotwin {

// "<path>.tmp-<pid>-<n>" in the same directory (rename must not cross file systems), n unique per
// call: two threads writing the same target (e.g. concurrent replays settling one packing) never
// share a temporary file; the last rename wins, whole.
std::filesystem::path TempPathFor(const std::filesystem::path& path);
// fsyncs `temp` and renames it to `path`; RunError naming `path` on failure.
void CommitTempFile(const std::filesystem::path& temp, const std::filesystem::path& path);
// Writes `content` to `path` atomically.
void WriteFileAtomically(const std::filesystem::path& path, const std::string& content);

}  // namespace silotwin
