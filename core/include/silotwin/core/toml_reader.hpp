// Strict, typed access to a TOML document, shared by every silotwin input file (experiment, scene).
//
// A TomlSection wraps one table. Every get_* names the key it reads; when the document is done
// with, finish() reports every key that nobody read, so a typo ("orifce_mm") is an error, never
// ignored. Each error message has the form  "<file>: [<table>] <key>: <rule broken>".
#pragma once

#include <filesystem>
#include <functional>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include <toml++/toml.h>

namespace silotwin {

// A numeric rule for a value; `describe` is the phrase used in the error ("must be > 0").
struct NumberRule {
  std::function<bool(double)> accepts;
  std::string describe;
};

NumberRule Positive();                         // > 0
NumberRule NonNegative();                      // >= 0
NumberRule InRange(double lo, double hi);      // lo <= x <= hi
NumberRule InOpenRange(double lo, double hi);  // lo < x < hi

class TomlDocument;

class TomlSection {
 public:
  // Required number (TOML float or integer). Rejects a missing key, a non-number, NaN/inf, and a
  // value that breaks any of the rules.
  double number(std::string_view key, std::initializer_list<NumberRule> rules = {}) const;
  std::optional<double> optional_number(std::string_view key,
                                        std::initializer_list<NumberRule> rules = {}) const;
  double number_or(std::string_view key, double fallback,
                   std::initializer_list<NumberRule> rules = {}) const;
  // Integer keys (TOML integer only).
  long long integer(std::string_view key, long long lo, long long hi) const;
  std::optional<long long> optional_integer(std::string_view key, long long lo, long long hi) const;
  std::string string(std::string_view key) const;
  std::optional<std::string> optional_string(std::string_view key) const;
  // A string that must be one of `choices`.
  std::string choice(std::string_view key, const std::vector<std::string>& choices,
                     std::optional<std::string> fallback = std::nullopt) const;
  std::optional<bool> optional_bool(std::string_view key) const;
  bool has(std::string_view key) const;
  // A sub-table; required or optional.
  TomlSection table(std::string_view key) const;
  std::optional<TomlSection> optional_table(std::string_view key) const;
  // An array of tables ([[key]] entries; empty if the key is absent). Element i is the section
  // "key[i+1]" in messages, and its unknown keys are reported by finish() like any other.
  std::vector<TomlSection> tables(std::string_view key) const;
  // The raw value, marked read with everything under it: for a value whose shape the caller checks
  // itself (a study's settings, which may hold any scene key). nullptr if absent.
  const toml::node* optional_node(std::string_view key) const;

  // Throws InputError "<file>: [<table>] <key>: <rule>".
  [[noreturn]] void fail(std::string_view key, std::string_view rule) const;
  // "missing (required)", pointing at a present key that looks like a typo of it.
  [[noreturn]] void fail_missing(std::string_view key) const;
  std::string where(std::string_view key) const;  // "<file>: [<table>] <key>"
  const std::string& path() const { return path_; }

 private:
  friend class TomlDocument;
  TomlSection(const TomlDocument* doc, const toml::table* table, std::string path)
      : doc_(doc), table_(table), path_(std::move(path)) {}
  const toml::node* lookup(std::string_view key) const;
  const TomlDocument* doc_;
  const toml::table* table_;
  std::string path_;  // dotted table path, "" for the root
};

class TomlDocument {
 public:
  // Parses `text`; `source` names the file in messages. Syntax errors become InputError with the
  // line and column.
  TomlDocument(std::string text, std::string source);
  static TomlDocument FromFile(const std::filesystem::path& file);

  TomlSection root() const { return TomlSection(this, &table_, ""); }
  // Reports the first key (in document order) that no accessor read: "unknown key".
  void finish() const;

  const std::string& text() const { return text_; }
  const std::string& source() const { return source_; }

 private:
  friend class TomlSection;
  void mark_read(const std::string& dotted) const { read_.insert(dotted); }
  std::string text_;
  std::string source_;
  toml::table table_;
  mutable std::set<std::string> read_;
};

// Reads a whole file into a string; InputError naming the file if it cannot be read.
std::string ReadTextFile(const std::filesystem::path& file);

}  // namespace silotwin
