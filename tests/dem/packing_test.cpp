// Plain-text packings: a round trip is exact, and malformed lines are errors naming file and line.
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "silotwin/core/error.hpp"
#include "silotwin/dem/packing.hpp"

namespace silotwin::dem {
namespace {

std::filesystem::path TempFile(const std::string& name, const std::string& text) {
  const auto path = std::filesystem::temp_directory_path() / ("silotwin_packing_" + name);
  std::ofstream(path) << text;
  return path;
}

TEST(Packing, RoundTripIsExact) {
  const std::vector<PackedSphere> spheres{{{0.1, -2.5e-3, 1.0 / 3.0}, 5e-4},
                                          {{1e-9, 0.0, -0.004}, 4.99999999e-4}};
  const auto path = std::filesystem::temp_directory_path() / "silotwin_packing_roundtrip.xyzr";
  WritePacking(path, spheres);
  const auto back = ReadPacking(path);
  ASSERT_EQ(back.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(back[i].position, spheres[i].position);
    EXPECT_EQ(back[i].radius_m, spheres[i].radius_m);
  }
  std::filesystem::remove(path);
}

TEST(Packing, MalformedLinesNameFileAndLine) {
  auto expect_error = [](const std::string& name, const std::string& text,
                         const std::string& part) {
    const auto path = TempFile(name, text);
    try {
      ReadPacking(path);
      ADD_FAILURE() << "accepted: " << text;
    } catch (const InputError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(path.string()), std::string::npos) << msg;
      EXPECT_NE(msg.find(part), std::string::npos) << msg;
    }
    std::filesystem::remove(path);
  };
  expect_error("short", "# x y z r\n0 0 0 5e-4\n0 0 1e-3\n", ":3: expected 4 numbers");
  expect_error("extra", "0 0 0 5e-4 7\n", ":1: more than 4 values");
  expect_error("radius", "0 0 0 -5e-4\n", ":1: radius");
  expect_error("nan", "0 nan 0 5e-4\n", ":1:");
  expect_error("empty", "# nothing\n\n", "no spheres");
  EXPECT_THROW(ReadPacking("/nonexistent/packing.xyzr"), InputError);
}

}  // namespace
}  // namespace silotwin::dem
