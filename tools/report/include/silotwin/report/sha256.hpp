// SHA-256 digests of the report's input files (OpenSSL's libcrypto; never our own implementation).
#pragma once

#include <filesystem>
#include <string>
#include <string_view>

namespace silotwin::report {

// Lower-case hex digest of `bytes`.
std::string Sha256Hex(std::string_view bytes);
// Lower-case hex digest of a file's contents; InputError naming the file if it cannot be read.
std::string Sha256OfFile(const std::filesystem::path& file);

}  // namespace silotwin::report
