// Questions about a path the user named, asked without exceptions. std::filesystem's one-argument
// forms throw when the system cannot even look the name up (a component over NAME_MAX, a name that
// passes through a file); such a name is a bad input like a missing file, and the caller's message
// naming the key or option is the one the user should see, not "internal error".
#pragma once

#include <filesystem>
#include <system_error>

namespace silotwin {

inline bool IsRegularFile(const std::filesystem::path& path) noexcept {
  std::error_code ec;
  return std::filesystem::is_regular_file(path, ec);
}

inline bool IsDirectory(const std::filesystem::path& path) noexcept {
  std::error_code ec;
  return std::filesystem::is_directory(path, ec);
}

inline bool PathExists(const std::filesystem::path& path) noexcept {
  std::error_code ec;
  return std::filesystem::exists(path, ec);
}

}  // namespace silotwin
