// Replays the kept corpus of every fuzz target (tests/fuzz/corpus/<target>/) in the ordinary suite
// through the targets' own input functions (fuzz_*.cpp, compiled here without libFuzzer and with
// their entry points renamed; see tests/CMakeLists.txt), so every input a fuzzer kept, crash
// reproducers included, stays a regression test under Release and the sanitizers. A function
// returns for an input that was loaded or refused with an InputError; anything else (another
// exception, a trap on a broken invariant, a sanitizer report) fails the test. The experiment
// corpus has its own, stricter replay in tests/core/fuzz_corpus_test.cpp.
#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

extern "C" int FuzzScene(const std::uint8_t* data, std::size_t size);
extern "C" int FuzzPacking(const std::uint8_t* data, std::size_t size);
extern "C" int FuzzTimeseries(const std::uint8_t* data, std::size_t size);
extern "C" int FuzzVideo(const std::uint8_t* data, std::size_t size);
extern "C" int FuzzVideoInitialize(int* argc, char*** argv);

namespace {

using FuzzFunction = int (*)(const std::uint8_t*, std::size_t);

// Feeds every corpus file of `target` to `fn`; returns how many there were.
int Replay(const std::string& target, FuzzFunction fn) {
  const std::filesystem::path dir =
      std::filesystem::path(SILOTWIN_SOURCE_DIR) / "tests/fuzz/corpus" / target;
  EXPECT_TRUE(std::filesystem::is_directory(dir)) << dir;
  int count = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    std::ifstream in(entry.path(), std::ios::binary);
    const std::vector<char> bytes{std::istreambuf_iterator<char>(in),
                                  std::istreambuf_iterator<char>()};
    SCOPED_TRACE(entry.path().string());
    EXPECT_NO_THROW(fn(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()));
    ++count;
  }
  return count;
}

TEST(FuzzReplay, SceneCorpus) { EXPECT_GT(Replay("fuzz_scene", FuzzScene), 10); }
TEST(FuzzReplay, PackingCorpus) { EXPECT_GT(Replay("fuzz_packing", FuzzPacking), 10); }
TEST(FuzzReplay, TimeseriesCorpus) { EXPECT_GT(Replay("fuzz_timeseries", FuzzTimeseries), 10); }
TEST(FuzzReplay, VideoCorpus) {
  FuzzVideoInitialize(nullptr, nullptr);
  EXPECT_GT(Replay("fuzz_video", FuzzVideo), 10);
}

}  // namespace
