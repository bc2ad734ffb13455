// The study file (STUDY.toml): a base scene and a table of variations, one DEM run per row.
//
//   name = "reduced"              optional: else the file's stem
//   scene = "base.toml"           the base scene, relative to the study file
//   energy_balance = true         optional: the energy tallies (W_D, P_mean; the claims need them)
//   [set]                         optional: settings of every row
//   [[axis]]                      the grid: every combination of the axes' values, the first axis
//   name = "mu"                   outermost. The name heads the axis's column in the summary and
//   key = "material.friction"     prefixes the labels; one key with plain values (labels "mu0.3",
//   values = [0.3, 0.5, 1.0]      ... unless `labels` are given) or, without `key`, values that
//   [[axis]]                      are tables of settings, with their `labels`
//   name = "load"
//   labels = ["unforced", "heavy"]
//   values = [{ piston.present = false }, { piston.present = true, piston.overweight_g = 130 }]
//   [[row]]                       rows after the grid: a name, optionally `like` an earlier row
//   name = "D12"                  (its settings), and settings of its own on top
//   like = "mu0.5_unforced"
//   set = { experiment.silo.orifice_mm = 12 }
//
// A setting is a dotted key and a TOML value. Keys name a scene key (material.friction, fill.seed,
// piston.overweight_g, run.duration_s, scaling.stiffness_softening) or, under `experiment.`, a key
// of the experiment file the scene names (experiment.silo.orifice_mm,
// experiment.grains.density_kg_m3); `experiment` alone names another experiment file (relative to
// the study). A row's name is its labels joined by "_": the run is runs/<name>.h5.
//
// Every row is checked as the scene and experiment files it makes, by their own parsers: an
// unknown or mistyped key, a value out of range or inconsistent settings are InputErrors naming
// the study file and the row, like the study's own unknown keys, two axes (or an axis and [set])
// setting one key, a duplicate row name, or a name unsafe as a file name.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <toml++/toml.h>

#include "silotwin/twin/scene.hpp"

namespace silotwin::study {

// Dotted keys to values, as literal keys of one flat table.
using Settings = toml::table;

struct StudyRow {
  std::string name;
  std::vector<std::string> labels;  // a grid row's label on each axis; empty for a [[row]]
  Settings settings;                // everything the row sets over the base scene
  std::string scene_text;           // the row's scene file, naming experiment.toml beside it
  std::string experiment_text;      // and that experiment file
  // Digest of both texts: a finished row of an earlier sweep is kept while its files are the same.
  std::string identity;
  twin::Scene scene;  // the row's scene as parsed (its experiment_path names a scratch copy)
};

struct Study {
  std::string name;
  std::string source_path;
  std::string source_text;
  std::filesystem::path base_scene;
  bool energy_balance = true;
  std::vector<std::string> axes;        // names, in order
  std::vector<std::string> parameters;  // every key some row sets, in order of first appearance
  std::vector<StudyRow> rows;
};

Study LoadStudy(const std::filesystem::path& file);

// True for a TOML file with a top-level `scene` key (a scene names an `experiment` instead).
bool LooksLikeStudy(const std::filesystem::path& file);

// Writes the row's scene.toml and experiment.toml into `dir` (created); returns the scene's path.
std::filesystem::path WriteRowFiles(const StudyRow& row, const std::filesystem::path& dir);

// A setting's value as the summary shows it: numbers in their shortest exact form, strings as they
// are, true / false.
std::string ValueText(const toml::node& value);

}  // namespace silotwin::study
