// SHA-256 against the FIPS 180-2 test vectors, for strings and for a file read in chunks.
#include "silotwin/report/sha256.hpp"

#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "silotwin/core/error.hpp"

namespace silotwin::report {
namespace {

TEST(Sha256, MatchesTheStandardTestVectors) {
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

TEST(Sha256, OfAFileLargerThanOneChunk) {
  // One million 'a' (FIPS 180-2 vector), more than the 64 KiB read buffer.
  const auto file = std::filesystem::temp_directory_path() / "silotwin_sha256_test.bin";
  std::ofstream(file, std::ios::binary) << std::string(1000000, 'a');
  EXPECT_EQ(Sha256OfFile(file), "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
  std::filesystem::remove(file);
  EXPECT_THROW(Sha256OfFile(file), InputError);
}

}  // namespace
}  // namespace silotwin::report
