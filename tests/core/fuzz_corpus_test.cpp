// Replays the kept fuzz corpus of the experiment reader (tests/fuzz/corpus/fuzz_experiment) in the
// ordinary suite, so every input a fuzzer ever found stays a regression test: each must either load
// or be refused with an InputError that names the file.
#include <gtest/gtest.h>

#include <filesystem>

#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"

namespace silotwin {
namespace {

TEST(FuzzCorpus, ExperimentInputsLoadOrAreRefusedCleanly) {
  const std::filesystem::path dir =
      std::filesystem::path(SILOTWIN_SOURCE_DIR) / "tests/fuzz/corpus/fuzz_experiment";
  ASSERT_TRUE(std::filesystem::is_directory(dir));
  int accepted = 0, refused = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    try {
      const Experiment e = LoadExperiment(entry.path());
      EXPECT_GT(e.number_density_per_m3(), 0) << entry.path();
      ++accepted;
    } catch (const InputError& err) {
      EXPECT_NE(std::string(err.what()).find(entry.path().filename().string()), std::string::npos)
          << err.what();
      ++refused;
    }
  }
  EXPECT_GT(accepted, 0);  // the corpus holds valid files too (the reference experiment)
  EXPECT_GT(refused, 0);
}

}  // namespace
}  // namespace silotwin
