// The strict TOML reader shared by every input file.
#include <gtest/gtest.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/toml_reader.hpp"

namespace silotwin {
namespace {

std::string Message(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(TomlReader, ReportsUnknownKeyWithLine) {
  TomlDocument doc("[a]\nx = 1\ny = 2\n", "f.toml");
  EXPECT_EQ(doc.root().table("a").number("x"), 1.0);
  const std::string msg = Message([&] { doc.finish(); });
  EXPECT_NE(msg.find("f.toml:3"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[a] y"), std::string::npos) << msg;
}

TEST(TomlReader, RulesAndTypes) {
  TomlDocument doc("n = -1\ni = 2.5\ns = 3\nc = \"maybe\"\n", "f.toml");
  const TomlSection r = doc.root();
  EXPECT_NE(Message([&] { r.number("n", {Positive()}); }).find("n: must be > 0 (got -1)"),
            std::string::npos);
  EXPECT_NE(Message([&] { r.integer("i", 0, 10); }).find("must be an integer"), std::string::npos);
  EXPECT_NE(Message([&] { r.string("s"); }).find("must be a string"), std::string::npos);
  EXPECT_NE(Message([&] {
              r.choice("c", {"yes", "no"});
            }).find("one of yes, no"),
            std::string::npos);
  EXPECT_EQ(r.number_or("missing", 7.0), 7.0);
}

TEST(TomlReader, InRangeIsInclusiveOpenRangeIsNot) {
  TomlDocument doc("a = 1.0\n", "f.toml");
  EXPECT_EQ(doc.root().number("a", {InRange(0, 1)}), 1.0);
  EXPECT_FALSE(Message([&] { doc.root().number("a", {InOpenRange(0, 1)}); }).empty());
}

TEST(TomlReader, ArrayOfTablesIsStrictInsideEachEntry) {
  TomlDocument doc("[[axis]]\nname = \"mu\"\n[[axis]]\nname = \"rho\"\nlables = 1\n", "s.toml");
  const auto axes = doc.root().tables("axis");
  ASSERT_EQ(axes.size(), 2u);
  EXPECT_EQ(axes[0].string("name"), "mu");
  EXPECT_EQ(axes[1].string("name"), "rho");
  const std::string msg = Message([&] { doc.finish(); });
  EXPECT_NE(msg.find("s.toml:5: [axis[2]] lables: unknown key"), std::string::npos) << msg;
  EXPECT_TRUE(doc.root().tables("none").empty());
  TomlDocument scalar("axis = 3\n", "s.toml");
  EXPECT_NE(Message([&] { scalar.root().tables("axis"); }).find("must be an array of tables"),
            std::string::npos);
}

TEST(TomlReader, ARawNodeCountsAsReadWithEverythingUnderIt) {
  TomlDocument doc("[set]\nmaterial.friction = 0.3\nfill = { seed = 2 }\nvalues = [{ a = 1 }]\n",
                   "s.toml");
  const TomlSection set = doc.root().table("set");
  const toml::node* material = set.optional_node("material");
  ASSERT_NE(material, nullptr);
  EXPECT_EQ(material->as_table()->get("friction")->value<double>(), 0.3);
  ASSERT_NE(set.optional_node("fill"), nullptr);
  ASSERT_NE(set.optional_node("values"), nullptr);
  EXPECT_EQ(set.optional_node("absent"), nullptr);
  EXPECT_NO_THROW(doc.finish());
}

}  // namespace
}  // namespace silotwin
