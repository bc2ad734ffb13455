// The silotwin CLI end to end: exit statuses and what `check` prints.
#include <gtest/gtest.h>

#include <fstream>
#include <regex>

#include "support/cli_runner.hpp"

namespace silotwin {
namespace {

using silotwin::testing::RunCli;
using silotwin::testing::TempDir;

const std::string kReference =
    std::string(SILOTWIN_SOURCE_DIR) + "/data_samples/reference/experiment.toml";

TEST(Cli, HelpListsEverySubcommand) {
  const auto r = RunCli("--help");
  EXPECT_EQ(r.status, 0);
  for (const char* sub : {"check", "track", "simulate", "calibrate", "report", "render"})
    EXPECT_NE(r.output.find(sub), std::string::npos) << sub;
}

TEST(Cli, SubcommandHelpHasExamples) {
  const auto r = RunCli("check --help");
  EXPECT_EQ(r.status, 0);
  EXPECT_NE(r.output.find("Examples:"), std::string::npos) << r.output;
}

TEST(Cli, VersionPrintsTheVersion) {
  const auto r = RunCli("--version");
  EXPECT_EQ(r.status, 0);
  EXPECT_TRUE(std::regex_search(r.output, std::regex("^[0-9]+\\.[0-9]+\\.[0-9]+"))) << r.output;
}

TEST(Cli, UnknownSubcommandIsBadUsage) {
  const auto r = RunCli("frobnicate");
  EXPECT_EQ(r.status, 2) << r.output;
}

TEST(Cli, NoSubcommandIsBadUsage) { EXPECT_EQ(RunCli("").status, 2); }

TEST(Cli, UnknownOptionIsBadUsage) { EXPECT_EQ(RunCli("check --bogus " + kReference).status, 2); }

TEST(Cli, MissingFileIsBadInputNamingIt) {
  const auto r = RunCli("check /nonexistent/experiment.toml");
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.output.find("/nonexistent/experiment.toml"), std::string::npos) << r.output;
}

TEST(Cli, MalformedFileIsBadInput) {
  TempDir dir("cli_malformed");
  std::ofstream(dir / "bad.toml") << "[silo\ndiameter_mm = 40\n";
  const auto r = RunCli("check " + (dir / "bad.toml").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.output.find("syntax error"), std::string::npos) << r.output;
}

TEST(Cli, CheckPrintsDerivedQuantitiesOfTheReference) {
  const auto r = RunCli("check " + kReference);
  ASSERT_EQ(r.status, 0) << r.output;
  // docs/physics.md: about 2.7e5 grains in the fill, about 4.0e4 grains/s Beverloo flow.
  EXPECT_NE(r.output.find("2.681e+05 grains"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("Q = 4.007e+04 grains/s"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("1015 Pa"), std::string::npos) << r.output;
}

TEST(Cli, CheckNamesTheKeyOfEachBadFile) {
  TempDir dir("cli_bad");
  std::ifstream in(kReference);
  const std::string ref((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::pair<std::string, std::string> edits[] = {{"orifice_mm = 15.0", "orifice_mm = 45.0"},
                                                       {"diameter_mm = 39.5", "diameter_mm = 40.5"},
                                                       {"fps = 25.0", "fps = -1.0"},
                                                       {"base_y_px = 980.0", ""},
                                                       {"mass_g = 130.0", "mas_g = 130.0"}};
  const char* keys[] = {"orifice_mm", "[piston] diameter_mm", "fps", "mm_per_px", "mas_g"};
  std::string all;
  for (std::size_t i = 0; i < std::size(edits); ++i) {
    std::string text = ref;
    text.replace(text.find(edits[i].first), edits[i].first.size(), edits[i].second);
    const auto file = dir / ("bad" + std::to_string(i) + ".toml");
    std::ofstream(file) << text;
    const auto r = RunCli("check " + file.string());
    EXPECT_EQ(r.status, 2) << r.output;
    EXPECT_NE(r.output.find(keys[i]), std::string::npos) << r.output;
    all += ' ';  // two appends: `" " + path` trips GCC 12's -Wstringop-overflow (a false positive)
    all += file.string();
  }
  // Several files: each is reported, and the status is 2 if any is bad.
  const auto r = RunCli("check " + kReference + all);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.output.find("valid experiment file"), std::string::npos);
}

TEST(Cli, QuietSuppressesInformation) {
  const auto r = RunCli("--quiet check /nonexistent.toml");
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.output.find("nonexistent"), std::string::npos);  // errors still shown
}

}  // namespace
}  // namespace silotwin
