#include "silotwin/core/toml_reader.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"

namespace silotwin {

NumberRule Positive() {
  return {[](double x) { return x > 0; }, "must be > 0"};
}
NumberRule NonNegative() {
  return {[](double x) { return x >= 0; }, "must be >= 0"};
}
NumberRule InRange(double lo, double hi) {
  return {[lo, hi](double x) { return x >= lo && x <= hi; },
          fmt::format("must be between {:g} and {:g}", lo, hi)};
}
NumberRule InOpenRange(double lo, double hi) {
  return {[lo, hi](double x) { return x > lo && x < hi; },
          fmt::format("must be strictly between {:g} and {:g}", lo, hi)};
}

std::string ReadTextFile(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError(fmt::format("{}: cannot open file for reading", file.string()));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw InputError(fmt::format("{}: read error", file.string()));
  return text.str();
}

// ---- TomlDocument
// --------------------------------------------------------------------------------

TomlDocument::TomlDocument(std::string text, std::string source)
    : text_(std::move(text)), source_(std::move(source)) {
  try {
    table_ = toml::parse(text_, source_);
  } catch (const toml::parse_error& e) {
    throw InputError(fmt::format("{}:{}:{}: TOML syntax error: {}", source_, e.source().begin.line,
                                 e.source().begin.column, e.description()));
  }
}

TomlDocument TomlDocument::FromFile(const std::filesystem::path& file) {
  return TomlDocument(ReadTextFile(file), file.string());
}

namespace {
// The name of element i of an array of tables in dotted paths and messages: "axis[1]" (1-based).
std::string ElementName(const std::string& array, std::size_t i) {
  return fmt::format("{}[{}]", array, i + 1);
}

bool IsArrayOfTables(const toml::node& node) {
  const auto* array = node.as_array();
  return array && !array->empty() &&
         std::all_of(array->begin(), array->end(),
                     [](const toml::node& e) { return e.is_table(); });
}

using KeyList = std::vector<std::pair<std::string, toml::source_position>>;

// Every leaf key under `node` (named `dotted`) in document order: tables and arrays of tables
// recurse (elements named ElementName), other arrays count as one leaf, an empty table as one.
void CollectKeys(const toml::node& node, const std::string& dotted, KeyList& out) {
  auto join = [](const std::string& prefix, std::string_view key) {
    return prefix.empty() ? std::string(key) : prefix + "." + std::string(key);
  };
  if (const auto* table = node.as_table()) {
    if (table->empty() && !dotted.empty()) out.emplace_back(dotted, node.source().begin);
    for (const auto& [key, sub] : *table) CollectKeys(sub, join(dotted, key.str()), out);
  } else if (IsArrayOfTables(node)) {
    const auto& array = *node.as_array();
    for (std::size_t i = 0; i < array.size(); ++i)
      CollectKeys(array[i], ElementName(dotted, i), out);
  } else {
    out.emplace_back(dotted, node.source().begin);
  }
}
}  // namespace

void TomlDocument::finish() const {
  KeyList keys;
  CollectKeys(table_, "", keys);
  std::sort(keys.begin(), keys.end(), [](const auto& a, const auto& b) {
    return a.second.line != b.second.line ? a.second.line < b.second.line
                                          : a.second.column < b.second.column;
  });
  for (const auto& [dotted, pos] : keys) {
    if (read_.count(dotted)) continue;
    // A table that was read as a whole (an empty table) counts as read too.
    const auto dot = dotted.rfind('.');
    const std::string table = dot == std::string::npos ? "" : dotted.substr(0, dot);
    const std::string key = dot == std::string::npos ? dotted : dotted.substr(dot + 1);
    const bool table_known = table.empty() || read_.count(table);
    throw InputError(
        fmt::format("{}:{}: {}{}: unknown {} (check the spelling; silotwin never ignores a key)",
                    source_, pos.line, table.empty() ? "" : "[" + table + "] ", key,
                    table_known ? "key" : "table or key"));
  }
}

// ---- TomlSection
// ---------------------------------------------------------------------------------

std::string TomlSection::where(std::string_view key) const {
  return fmt::format("{}: {}{}", doc_->source(), path_.empty() ? "" : "[" + path_ + "] ", key);
}

void TomlSection::fail(std::string_view key, std::string_view rule) const {
  throw InputError(fmt::format("{}: {}", where(key), rule));
}

const toml::node* TomlSection::lookup(std::string_view key) const {
  const toml::node* node = table_->get(key);
  if (node) doc_->mark_read(path_.empty() ? std::string(key) : path_ + "." + std::string(key));
  return node;
}

namespace {
std::size_t EditDistance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diag = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  return row[b.size()];
}
}  // namespace

void TomlSection::fail_missing(std::string_view key) const {
  // A required key that is missing is often a typo of a key that is present: say which.
  for (const auto& [other, node] : *table_) {
    const std::string_view name = other.str();
    if (name != key && !table_->contains(key) && EditDistance(name, key) <= 2)
      fail(key, fmt::format("missing (required); the file has an unknown key '{}' (line {}) — a "
                            "typo?",
                            name, node.source().begin.line));
  }
  fail(key, "missing (required)");
}

bool TomlSection::has(std::string_view key) const { return table_->contains(key); }

namespace {
void Check(const TomlSection& s, std::string_view key, double x,
           std::initializer_list<NumberRule> rules) {
  if (!std::isfinite(x)) s.fail(key, fmt::format("must be a finite number (got {})", x));
  for (const auto& rule : rules)
    if (!rule.accepts(x)) s.fail(key, fmt::format("{} (got {:g})", rule.describe, x));
}
}  // namespace

std::optional<double> TomlSection::optional_number(std::string_view key,
                                                   std::initializer_list<NumberRule> rules) const {
  const toml::node* node = lookup(key);
  if (!node) return std::nullopt;
  double x = 0;
  if (const auto* f = node->as_floating_point()) {
    x = f->get();
  } else if (const auto* i = node->as_integer()) {
    x = static_cast<double>(i->get());
  } else {
    fail(key, fmt::format("must be a number (got a {})",
                          toml::impl::node_type_friendly_names[static_cast<int>(node->type())]));
  }
  Check(*this, key, x, rules);
  return x;
}

double TomlSection::number(std::string_view key, std::initializer_list<NumberRule> rules) const {
  auto x = optional_number(key, rules);
  if (!x) fail_missing(key);
  return *x;
}

double TomlSection::number_or(std::string_view key, double fallback,
                              std::initializer_list<NumberRule> rules) const {
  return optional_number(key, rules).value_or(fallback);
}

std::optional<long long> TomlSection::optional_integer(std::string_view key, long long lo,
                                                       long long hi) const {
  const toml::node* node = lookup(key);
  if (!node) return std::nullopt;
  const auto* i = node->as_integer();
  if (!i) fail(key, "must be an integer");
  const long long v = i->get();
  if (v < lo || v > hi) fail(key, fmt::format("must be between {} and {} (got {})", lo, hi, v));
  return v;
}

long long TomlSection::integer(std::string_view key, long long lo, long long hi) const {
  auto v = optional_integer(key, lo, hi);
  if (!v) fail_missing(key);
  return *v;
}

std::optional<std::string> TomlSection::optional_string(std::string_view key) const {
  const toml::node* node = lookup(key);
  if (!node) return std::nullopt;
  const auto* s = node->as_string();
  if (!s) fail(key, "must be a string");
  return s->get();
}

std::string TomlSection::string(std::string_view key) const {
  auto s = optional_string(key);
  if (!s) fail_missing(key);
  return *s;
}

std::string TomlSection::choice(std::string_view key, const std::vector<std::string>& choices,
                                std::optional<std::string> fallback) const {
  auto s = optional_string(key);
  if (!s) {
    if (fallback) return *fallback;
    fail_missing(key);
  }
  for (const auto& c : choices)
    if (*s == c) return *s;
  fail(key, fmt::format("must be one of {} (got \"{}\")", fmt::join(choices, ", "), *s));
}

std::optional<bool> TomlSection::optional_bool(std::string_view key) const {
  const toml::node* node = lookup(key);
  if (!node) return std::nullopt;
  const auto* b = node->as_boolean();
  if (!b) fail(key, "must be true or false");
  return b->get();
}

std::optional<TomlSection> TomlSection::optional_table(std::string_view key) const {
  const toml::node* node = lookup(key);
  if (!node) return std::nullopt;
  const auto* t = node->as_table();
  if (!t) fail(key, "must be a table");
  return TomlSection(doc_, t, path_.empty() ? std::string(key) : path_ + "." + std::string(key));
}

std::vector<TomlSection> TomlSection::tables(std::string_view key) const {
  const toml::node* node = lookup(key);
  if (!node) return {};
  if (!IsArrayOfTables(*node))
    fail(key, fmt::format("must be an array of tables ([[{}]] entries)", key));
  const std::string dotted = path_.empty() ? std::string(key) : path_ + "." + std::string(key);
  std::vector<TomlSection> out;
  const auto& array = *node->as_array();
  for (std::size_t i = 0; i < array.size(); ++i) {
    doc_->mark_read(ElementName(dotted, i));  // its unknown keys are "unknown key", not "table"
    out.push_back(TomlSection(doc_, array[i].as_table(), ElementName(dotted, i)));
  }
  return out;
}

const toml::node* TomlSection::optional_node(std::string_view key) const {
  const toml::node* node = lookup(key);
  if (!node) return nullptr;
  KeyList keys;
  CollectKeys(*node, path_.empty() ? std::string(key) : path_ + "." + std::string(key), keys);
  for (const auto& entry : keys) doc_->mark_read(entry.first);
  return node;
}

TomlSection TomlSection::table(std::string_view key) const {
  auto t = optional_table(key);
  if (!t)
    throw InputError(fmt::format("{}: [{}{}]: missing table (required)", doc_->source(),
                                 path_.empty() ? "" : path_ + ".", key));
  return *t;
}

}  // namespace silotwin
