#include "silotwin/study/study.hpp"

#include <unistd.h>
#include <algorithm>
#include <cctype>
#include <fstream>
#include <set>
#include <sstream>

#include <fmt/format.h>

#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/core/toml_reader.hpp"
#include "silotwin/report/sha256.hpp"
#include "silotwin/twin/scene.hpp"

namespace silotwin::study {

namespace {

constexpr std::string_view kExperimentPrefix = "experiment.";

std::filesystem::path Resolve(const std::filesystem::path& base_dir, const std::string& p) {
  const std::filesystem::path path(p);
  return path.is_absolute() ? path : (base_dir / path).lexically_normal();
}

std::vector<std::string> SplitKey(std::string_view key) {
  std::vector<std::string> parts;
  std::size_t start = 0;
  while (true) {
    const std::size_t dot = key.find('.', start);
    parts.emplace_back(key.substr(start, dot - start));
    if (dot == std::string_view::npos) break;
    start = dot + 1;
  }
  return parts;
}

// Adds every leaf under `node` to `out` as a dotted key; nested tables (material.friction = 0.3
// written as a table or as a quoted "material.friction") give the same key.
void Flatten(const toml::node& node, const std::string& key, Settings& out) {
  if (const auto* table = node.as_table()) {
    for (const auto& [k, sub] : *table)
      Flatten(sub, key.empty() ? std::string(k.str()) : key + "." + std::string(k.str()), out);
    return;
  }
  out.insert_or_assign(key, node);
}

Settings SettingsTable(const TomlSection& section, std::string_view key, const toml::node& node) {
  if (!node.is_table()) section.fail(key, "must be a table of settings (key = value)");
  Settings out;
  Flatten(node, "", out);
  for (const auto& [k, value] : out) {
    for (const auto& part : SplitKey(k.str()))
      if (part.empty()) section.fail(key, fmt::format("'{}' is not a dotted key", k.str()));
    if (value.is_array())
      section.fail(key, fmt::format("{}: arrays are not scene values", k.str()));
  }
  return out;
}

// Labels name the run's file, and '_' joins them into a row's name: a [[row]]'s own name may
// hold '_', an axis's label may not.
void CheckName(const TomlSection& section, std::string_view key, const std::string& name,
               bool underscore) {
  const bool safe = !name.empty() && std::all_of(name.begin(), name.end(), [&](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '+' || c == '-' ||
           (underscore && c == '_');
  });
  if (!safe)
    section.fail(key, fmt::format("'{}' must be letters, digits, '.', '+', '-'{} (it names the "
                                  "run's file{})",
                                  name, underscore ? " or '_'" : "",
                                  underscore ? "" : "; '_' joins the labels of a row"));
}

struct Axis {
  std::string name;
  std::vector<std::string> labels;
  std::vector<Settings> values;
};

Axis ReadAxis(const TomlSection& t) {
  Axis axis;
  axis.name = t.string("name");
  const std::optional<std::string> key = t.optional_string("key");
  const toml::node* values = t.optional_node("values");
  if (!values) t.fail_missing("values");
  const auto* array = values->as_array();
  if (!array || array->empty()) t.fail("values", "must be a non-empty array");
  for (const toml::node& v : *array) {
    if (key) {
      if (v.is_table() || v.is_array())
        t.fail("values",
               "with `key`, the values are plain values (without it, tables of settings)");
      Settings s;
      s.insert_or_assign(*key, v);
      SettingsTable(t, "key", s);  // checks the key itself
      axis.values.push_back(std::move(s));
      axis.labels.push_back(axis.name + ValueText(v));
    } else {
      axis.values.push_back(SettingsTable(t, "values", v));
    }
  }
  if (const toml::node* labels = t.optional_node("labels")) {
    const auto* list = labels->as_array();
    if (!list || list->size() != array->size() ||
        !std::all_of(list->begin(), list->end(), [](const toml::node& l) { return l.is_string(); }))
      t.fail("labels", fmt::format("must be {} strings, one per value", array->size()));
    axis.labels.clear();
    for (const toml::node& l : *list) axis.labels.push_back(*l.value<std::string>());
  } else if (!key) {
    t.fail_missing("labels");
  }
  for (const auto& l : axis.labels) CheckName(t, "labels", l, false);
  if (std::set<std::string>(axis.labels.begin(), axis.labels.end()).size() != axis.labels.size())
    t.fail("labels", "two values have the same label");
  return axis;
}

std::set<std::string> Keys(const Settings& s) {
  std::set<std::string> keys;
  for (const auto& [k, v] : s) keys.insert(std::string(k.str()));
  return keys;
}

void Overlay(Settings& onto, const Settings& what) {
  for (const auto& [k, v] : what) onto.insert_or_assign(k, v);
}

// The grid rows: every combination of the axes' values, the first axis outermost.
std::vector<StudyRow> GridRows(const std::vector<Axis>& axes, const Settings& common) {
  std::vector<StudyRow> rows;
  if (axes.empty()) return rows;
  std::vector<std::size_t> pick(axes.size(), 0);
  while (true) {
    StudyRow row;
    row.settings = common;
    for (std::size_t a = 0; a < axes.size(); ++a) {
      row.labels.push_back(axes[a].labels[pick[a]]);
      Overlay(row.settings, axes[a].values[pick[a]]);
    }
    row.name = fmt::format("{}", fmt::join(row.labels, "_"));
    rows.push_back(std::move(row));
    std::size_t a = axes.size();
    while (a > 0 && ++pick[a - 1] == axes[a - 1].values.size()) pick[--a] = 0;
    if (a == 0) return rows;
  }
}

void CheckAxesDisjoint(const TomlSection& root, const std::vector<Axis>& axes,
                       const Settings& common) {
  std::vector<std::set<std::string>> keys;
  for (const auto& axis : axes) {
    std::set<std::string> k;
    for (const auto& v : axis.values) k.merge(Keys(v));
    keys.push_back(std::move(k));
  }
  const std::set<std::string> common_keys = Keys(common);
  for (std::size_t a = 0; a < axes.size(); ++a) {
    for (const auto& k : keys[a]) {
      if (common_keys.count(k))
        root.fail("axis",
                  fmt::format("{} is set by [set] and by axis '{}': say it once", k, axes[a].name));
      for (std::size_t b = a + 1; b < axes.size(); ++b)
        if (keys[b].count(k))
          root.fail("axis", fmt::format("{} is set by axis '{}' and by axis '{}': a row would "
                                        "hold two values",
                                        k, axes[a].name, axes[b].name));
    }
  }
}

void ReadExtraRows(const TomlSection& root, const Settings& common, std::vector<StudyRow>& rows) {
  for (const TomlSection& t : root.tables("row")) {
    StudyRow row;
    row.name = t.string("name");
    CheckName(t, "name", row.name, true);
    row.settings = common;
    if (const auto like = t.optional_string("like")) {
      const auto it = std::find_if(rows.begin(), rows.end(),
                                   [&](const StudyRow& r) { return r.name == *like; });
      if (it == rows.end()) t.fail("like", fmt::format("no earlier row is named '{}'", *like));
      row.settings = it->settings;
    }
    const toml::node* set = t.optional_node("set");
    if (!set) t.fail_missing("set");
    Overlay(row.settings, SettingsTable(t, "set", *set));
    rows.push_back(std::move(row));
  }
}

// Sets `value` at the dotted `key` of `doc`, creating the tables on the way.
void SetKey(toml::table& doc, const std::string& key, const toml::node& value,
            const std::string& where) {
  const std::vector<std::string> parts = SplitKey(key);
  toml::table* table = &doc;
  for (std::size_t i = 0; i + 1 < parts.size(); ++i) {
    toml::node* next = table->get(parts[i]);
    if (!next) next = &table->insert_or_assign(parts[i], toml::table{}).first->second;
    table = next->as_table();
    if (!table)
      throw InputError(fmt::format("{}: {}: {} is a value, not a table", where, key, parts[i]));
  }
  table->insert_or_assign(parts.back(), value);
}

std::string TomlText(const toml::table& doc, const std::string& header) {
  std::ostringstream out;
  out << header << doc << "\n";
  return out.str();
}

// The base everything starts from: the scene and its experiment as TOML trees, with the paths
// they hold made absolute (the row's files live elsewhere).
struct Base {
  std::filesystem::path study_dir;
  toml::table scene;
  toml::table experiment;
};

Base LoadBase(const std::filesystem::path& study_dir, const std::filesystem::path& scene_file) {
  const twin::Scene scene = twin::LoadScene(scene_file);  // the base itself must be valid
  Base b;
  b.study_dir = study_dir;
  b.scene = toml::parse(scene.source_text, scene_file.string());
  b.experiment = toml::parse(scene.experiment.source_text, scene.experiment_path.string());
  if (scene.fill.packing)
    b.scene["fill"].as_table()->insert_or_assign("packing", scene.fill.packing->string());
  return b;
}

void Materialise(StudyRow& row, const Base& base, const std::string& study_file) {
  toml::table scene = base.scene, experiment = base.experiment;
  const std::string where = fmt::format("{}: row {}", study_file, row.name);
  if (const toml::node* file = row.settings.get("experiment")) {
    const auto path = file->value<std::string>();
    if (!path) throw InputError(fmt::format("{}: experiment: must be a file name", where));
    const Experiment other = LoadExperiment(Resolve(base.study_dir, *path));  // valid itself
    experiment = toml::parse(other.source_text, other.source_path);
  }
  for (const auto& [k, value] : row.settings) {
    const std::string key(k.str());
    if (key == "experiment") continue;
    if (key.starts_with(kExperimentPrefix))
      SetKey(experiment, key.substr(kExperimentPrefix.size()), value, where);
    else
      SetKey(scene, key, value, where);
  }
  if (const auto packing = scene.at_path("fill.packing").value<std::string>();
      packing && row.settings.contains("fill.packing"))
    SetKey(scene, "fill.packing",
           toml::value<std::string>(Resolve(base.study_dir, *packing).string()), where);
  scene.insert_or_assign("name", row.name);
  scene.insert_or_assign("experiment", "experiment.toml");
  const std::string made =
      fmt::format("# row {} of the study {} (silotwin sweep)\n", row.name, study_file);
  row.scene_text = TomlText(scene, made);
  row.experiment_text = TomlText(experiment, made);
  row.identity = report::Sha256Hex(row.scene_text + '\0' + row.experiment_text).substr(0, 16);
}

// Parses the row's files with the scene's and the experiment's own rules.
// Parses the row's files with the scene's and the experiment's own rules. Their messages name the
// study and the row; a line number would point into a file the user never wrote, so it goes.
void ParseRow(StudyRow& row, const std::string& study_file, const std::filesystem::path& scratch) {
  const std::string where = fmt::format("{}: row {}", study_file, row.name);
  const std::string experiment = where + " (experiment)";
  try {
    ParseExperiment(row.experiment_text, experiment);
    const std::filesystem::path dir = scratch / row.name;
    WriteRowFiles(row, dir);
    row.scene = twin::ParseScene(row.scene_text, where, dir);
  } catch (const InputError& e) {
    std::string msg = e.what();
    for (const std::string& source : {experiment, where}) {
      const std::size_t digits = source.size() + 1;
      if (msg.starts_with(source + ":") && digits < msg.size() && std::isdigit(msg[digits])) {
        const std::size_t end = msg.find(':', digits);
        if (end != std::string::npos) msg.erase(source.size(), end - source.size());
        break;
      }
    }
    throw InputError(msg);
  }
}

}  // namespace

std::string ValueText(const toml::node& value) {
  if (const auto* s = value.as_string()) return s->get();
  if (const auto* i = value.as_integer()) return fmt::format("{}", i->get());
  if (const auto* f = value.as_floating_point()) return fmt::format("{}", f->get());
  if (const auto* b = value.as_boolean()) return b->get() ? "true" : "false";
  std::ostringstream out;
  value.visit([&](const auto& v) { out << v; });
  return out.str();
}

std::filesystem::path WriteRowFiles(const StudyRow& row, const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  WriteFileAtomically(dir / "experiment.toml", row.experiment_text);
  WriteFileAtomically(dir / "scene.toml", row.scene_text);
  return dir / "scene.toml";
}

bool LooksLikeStudy(const std::filesystem::path& file) {
  try {
    return TomlDocument::FromFile(file).root().has("scene");
  } catch (const InputError&) {
    return false;
  }
}

Study LoadStudy(const std::filesystem::path& file) {
  const TomlDocument doc = TomlDocument::FromFile(file);
  const TomlSection root = doc.root();
  Study s;
  s.source_path = file.string();
  s.source_text = doc.text();
  s.name = root.optional_string("name").value_or(file.stem().string());
  s.base_scene = Resolve(file.parent_path(), root.string("scene"));
  if (!IsRegularFile(s.base_scene))
    root.fail("scene", fmt::format("file not found: {}", s.base_scene.string()));
  s.energy_balance = root.optional_bool("energy_balance").value_or(true);
  Settings common;
  if (const toml::node* set = root.optional_node("set")) common = SettingsTable(root, "set", *set);
  std::vector<Axis> axes;
  for (const TomlSection& t : root.tables("axis")) axes.push_back(ReadAxis(t));
  for (const auto& axis : axes) s.axes.push_back(axis.name);
  CheckAxesDisjoint(root, axes, common);
  s.rows = GridRows(axes, common);
  ReadExtraRows(root, common, s.rows);
  doc.finish();
  if (s.rows.empty()) root.fail("axis", "the study has no rows: give [[axis]] or [[row]] entries");
  std::set<std::string> names;
  for (const auto& row : s.rows)
    if (!names.insert(row.name).second)
      throw InputError(fmt::format("{}: two rows are named {}", s.source_path, row.name));

  const Base base = LoadBase(file.parent_path(), s.base_scene);
  const std::filesystem::path scratch =
      std::filesystem::temp_directory_path() / fmt::format("silotwin-study-{}", ::getpid());
  struct Cleanup {
    std::filesystem::path dir;
    ~Cleanup() {
      std::error_code ec;
      std::filesystem::remove_all(dir, ec);
    }
  } cleanup{scratch};
  for (auto& row : s.rows) {
    Materialise(row, base, s.source_path);
    ParseRow(row, s.source_path, scratch);
    for (const auto& [k, v] : row.settings)
      if (std::find(s.parameters.begin(), s.parameters.end(), k.str()) == s.parameters.end())
        s.parameters.emplace_back(k.str());
  }
  return s;
}

}  // namespace silotwin::study
