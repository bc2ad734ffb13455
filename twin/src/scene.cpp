#include "silotwin/twin/scene.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <thread>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/core/toml_reader.hpp"

namespace silotwin::twin {

namespace {

// Restitution e in (0, 1]: e = 0 makes the damping formula's ln e infinite.
NumberRule Restitution() {
  return {[](double e) { return e > 0 && e <= 1; }, "must be > 0 and <= 1"};
}

std::filesystem::path Resolve(const std::filesystem::path& base_dir, const std::string& p) {
  const std::filesystem::path path(p);
  return path.is_absolute() ? path : (base_dir / path).lexically_normal();
}

MaterialSettings ReadMaterial(const TomlSection& root) {
  const TomlSection t = root.table("material");
  MaterialSettings m;
  m.young_modulus_Pa = t.number("young_modulus_Pa", {Positive()});
  // Thermodynamic bounds of an isotropic solid: -1 < nu < 0.5.
  m.poisson_ratio = t.number("poisson_ratio", {InOpenRange(-1.0, 0.5)});
  m.restitution = t.number("restitution", {Restitution()});
  m.friction = t.number("friction", {NonNegative()});
  m.wall_friction = t.number_or("wall_friction", m.friction, {NonNegative()});
  m.wall_friction_follows_friction = !t.has("wall_friction");
  m.piston_friction = t.optional_number("piston_friction", {NonNegative()});
  m.rolling_friction = t.number_or("rolling_friction", 0.0, {NonNegative()});
  return m;
}

TimeStepSettings ReadTimeStep(const TomlSection& root) {
  const TomlSection t = root.table("time_step");
  TimeStepSettings s;
  s.step_s = t.optional_number("step_s", {Positive()});
  s.fraction_of_limit = t.optional_number("fraction_of_limit", {Positive()});
  s.allow_above_limit = t.optional_bool("allow_above_limit").value_or(false);
  if (s.step_s && s.fraction_of_limit)
    t.fail("step_s", "give either step_s or fraction_of_limit, not both");
  if (!s.step_s && !s.fraction_of_limit)
    t.fail("step_s", "missing: give step_s (seconds) or fraction_of_limit (of the stable step)");
  if (s.fraction_of_limit && *s.fraction_of_limit > 1 && !s.allow_above_limit)
    t.fail("fraction_of_limit",
           fmt::format("must be <= 1 (got {:g}); a step above the stable limit needs "
                       "allow_above_limit = true",
                       *s.fraction_of_limit));
  return s;
}

FillSettings ReadFill(const TomlSection& root, const std::filesystem::path& base_dir,
                      const Experiment& exp) {
  FillSettings f;
  const std::optional<TomlSection> t = root.optional_table("fill");
  if (!t) {
    if (!exp.silo.fill_height_mm)
      root.fail("fill",
                "missing: the experiment has no [silo] fill_height_mm, so the scene needs "
                "[fill] height_mm or grains");
    return f;
  }
  f.height_mm = t->optional_number("height_mm", {Positive()});
  f.grains = t->optional_integer("grains", 1, 100'000'000);
  const auto packing = t->optional_string("packing");
  if (f.height_mm && f.grains) t->fail("grains", "give either height_mm or grains, not both");
  if (packing && (f.height_mm || f.grains))
    t->fail("packing", "an imported packing fixes the grains: drop height_mm and grains");
  if (!packing && !f.height_mm && !f.grains && !exp.silo.fill_height_mm)
    t->fail("height_mm",
            "missing: the experiment has no [silo] fill_height_mm, so give height_mm "
            "or grains (or a packing file)");
  if (f.height_mm && *f.height_mm >= exp.silo.height_mm)
    t->fail("height_mm", fmt::format("must be below the tube height ([silo] height_mm = {:g}, "
                                     "got {:g})",
                                     exp.silo.height_mm, *f.height_mm));

  const std::string method = t->choice("method", {"lattice", "deposition"}, std::string("lattice"));
  f.method = method == "deposition" ? FillMethod::kDeposition : FillMethod::kLattice;
  if (packing && t->has("method"))
    t->fail("method", "an imported packing is its own fill: drop method or packing");
  const std::string dist =
      t->choice("size_distribution", {"monodisperse", "uniform"}, std::string("monodisperse"));
  f.size_distribution =
      dist == "uniform" ? SizeDistribution::kUniform : SizeDistribution::kMonodisperse;
  if (f.size_distribution == SizeDistribution::kUniform) {
    // Above +-50 % the small grains pass between the large ones: a different material.
    f.size_spread = t->number("size_spread", {InOpenRange(0.0, 0.5)});
  } else if (t->has("size_spread")) {
    t->fail("size_spread", "only applies with size_distribution = \"uniform\"");
  }
  f.seed = static_cast<std::uint64_t>(
      t->optional_integer("seed", 0, std::numeric_limits<long long>::max()).value_or(1));
  f.settle_ke_per_grain_J = t->number_or("settle_ke_per_grain_J", 1e-10, {Positive()});
  f.settle_max_s = t->number_or("settle_max_s", 2.0, {Positive()});
  if (packing) {
    f.packing = Resolve(base_dir, *packing);
    if (!IsRegularFile(*f.packing))
      t->fail("packing", fmt::format("file not found: {}", f.packing->string()));
    const std::string unit = t->choice("packing_unit", {"m", "mm"}, std::string("m"));
    f.packing_unit_m = unit == "mm" ? 1e-3 : 1.0;
  } else if (t->has("packing_unit")) {
    t->fail("packing_unit", "only applies with a packing file");
  }
  return f;
}

PistonSettings ReadPiston(const TomlSection& root, const Experiment& exp) {
  PistonSettings p;
  p.overweight_g = exp.piston.overweight_g;
  const std::optional<TomlSection> t = root.optional_table("piston");
  if (!t) return p;
  p.present = t->optional_bool("present").value_or(false);
  if (t->has("overweight_g")) {
    if (!p.present) t->fail("overweight_g", "only applies with present = true");
    p.overweight_g = t->number("overweight_g", {NonNegative()});
  }
  p.settle_s = t->number_or("settle_s", p.settle_s, {Positive()});
  return p;
}

RunSettings ReadRun(const TomlSection& root, bool piston_present) {
  const TomlSection t = root.table("run");
  RunSettings r;
  const std::string until = t.choice("until", {"empty", "piston_landed", "time"},
                                     std::string(piston_present ? "piston_landed" : "empty"));
  r.until = until == "time"    ? StopRule::kTime
            : until == "empty" ? StopRule::kEmpty
                               : StopRule::kPistonLanded;
  if (r.until == StopRule::kPistonLanded && !piston_present)
    t.fail("until", "\"piston_landed\" needs a piston: set [piston] present = true");
  r.duration_s = t.number("duration_s", {Positive()});
  r.stall_s = t.number_or("stall_s", r.stall_s, {Positive()});
  if (r.stall_s >= r.duration_s)
    t.fail("stall_s", fmt::format("must be shorter than duration_s = {:g} (got {:g})", r.duration_s,
                                  r.stall_s));
  r.threads = static_cast<int>(t.optional_integer("threads", 0, 1024).value_or(1));
  // 0: all the machine has (resolved here, so that the engine, the packing key and the cost
  // estimate see the count the run uses).
  if (r.threads == 0)
    r.threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  r.double_springs =
      t.choice("spring_precision", {"float", "double"}, std::string("float")) == "double";
  r.balance_every =
      static_cast<std::uint64_t>(t.optional_integer("balance_every", 1, 1000000).value_or(10));
  return r;
}

OutputSettings ReadOutput(const TomlSection& root, const RunSettings& run) {
  OutputSettings o;
  const std::optional<TomlSection> t = root.optional_table("output");
  if (!t) return o;
  o.interval_s = t->number_or("interval_s", o.interval_s, {Positive()});
  if (o.interval_s > run.duration_s)
    t->fail("interval_s", fmt::format("must not exceed [run] duration_s = {:g} (got {:g})",
                                      run.duration_s, o.interval_s));
  o.Q_window_s = t->number_or("Q_window_s", o.Q_window_s, {Positive()});
  if (o.Q_window_s < o.interval_s)
    t->fail("Q_window_s", fmt::format("must be at least interval_s = {:g}, or samples of Q would "
                                      "skip crossings (got {:g})",
                                      o.interval_s, o.Q_window_s));
  o.checkpoint_min = t->optional_number("checkpoint_min", {NonNegative()});
  return o;
}

SnapshotSettings ReadSnapshots(const TomlSection& root) {
  SnapshotSettings s;
  const std::optional<TomlSection> t = root.optional_table("snapshots");
  if (!t) return s;
  s.interval_s = t->number_or("interval_s", 0.0, {NonNegative()});
  s.during_fill = t->optional_bool("during_fill").value_or(false);
  if (s.during_fill && s.interval_s == 0)
    t->fail("during_fill", "needs interval_s > 0 (snapshots are off)");
  return s;
}

ScalingSettings ReadScaling(const TomlSection& root, const Experiment& exp) {
  ScalingSettings s;
  const std::optional<TomlSection> t = root.optional_table("scaling");
  if (!t) return s;
  s.stiffness_softening = t->number_or("stiffness_softening", 1.0, {InRange(1.0, 1e6)});
  s.coarse_graining = t->number_or("coarse_graining", 1.0, {InRange(1.0, 10.0)});
  if (s.coarse_graining * exp.grains.diameter_mm >= exp.silo.orifice_mm)
    t->fail("coarse_graining",
            fmt::format("parcels of {:g} x {:g} mm would not pass the {:g} mm orifice",
                        s.coarse_graining, exp.grains.diameter_mm, exp.silo.orifice_mm));
  return s;
}

}  // namespace

double Scene::grains_per_parcel() const {
  const double c = scaling.coarse_graining;
  return c * c * c;
}

double Scene::fill_height_mm() const {
  if (fill.height_mm) return *fill.height_mm;
  if (fill.grains) return static_cast<double>(*fill.grains) / experiment.grains_per_mm();
  return experiment.silo.fill_height_mm.value_or(0.0);
}

long long Scene::parcel_count() const {
  const double grains = fill.grains ? static_cast<double>(*fill.grains)
                                    : experiment.grains_in_column(fill_height_mm());
  return std::max(1LL, std::llround(grains / grains_per_parcel()));
}

double Scene::piston_total_mass_kg() const {
  return (experiment.piston.mass_g + piston.overweight_g) * 1e-3;
}

Scene ParseScene(std::string text, std::string source_name, const std::filesystem::path& base_dir) {
  TomlDocument doc(text, source_name);
  const TomlSection root = doc.root();
  Scene s;
  s.source_path = source_name;
  s.source_text = std::move(text);
  s.name =
      root.optional_string("name").value_or(std::filesystem::path(source_name).stem().string());

  s.experiment_path = Resolve(base_dir, root.string("experiment"));
  if (!IsRegularFile(s.experiment_path))
    root.fail("experiment", fmt::format("file not found: {}", s.experiment_path.string()));
  s.experiment = LoadExperiment(s.experiment_path);

  s.material = ReadMaterial(root);
  s.time_step = ReadTimeStep(root);
  s.piston = ReadPiston(root, s.experiment);
  s.fill = ReadFill(root, base_dir, s.experiment);
  s.run = ReadRun(root, s.piston.present);
  s.output = ReadOutput(root, s.run);
  s.snapshots = ReadSnapshots(root);
  s.scaling = ReadScaling(root, s.experiment);
  doc.finish();

  // Cross-table rule: the fill, and the piston on top of it, must fit in the tube.
  const double column_mm =
      s.fill_height_mm() + (s.piston.present ? s.experiment.piston.height_mm : 0);
  if (!s.fill.packing && column_mm >= s.experiment.silo.height_mm)
    throw InputError(fmt::format(
        "{}: [fill] height_mm: the column ({:.1f} mm{}) must fit in the tube ([silo] height_mm = "
        "{:g} in {})",
        source_name, s.fill_height_mm(),
        s.piston.present ? fmt::format(" plus the {:g} mm piston", s.experiment.piston.height_mm)
                         : "",
        s.experiment.silo.height_mm, s.experiment_path.string()));
  return s;
}

Scene LoadScene(const std::filesystem::path& file) {
  return ParseScene(ReadTextFile(file), file.string(), file.parent_path());
}

bool LooksLikeScene(const std::filesystem::path& file) {
  try {
    const TomlDocument doc = TomlDocument::FromFile(file);
    return doc.root().has("experiment");
  } catch (const InputError&) {
    return false;  // unreadable or not TOML: let the experiment loader say why
  }
}

std::string ToString(StopRule rule) {
  switch (rule) {
    case StopRule::kEmpty:
      return "empty";
    case StopRule::kPistonLanded:
      return "piston_landed";
    case StopRule::kTime:
      return "time";
  }
  return "?";
}

std::string ToString(SizeDistribution d) {
  return d == SizeDistribution::kUniform ? "uniform" : "monodisperse";
}

std::string ToString(FillMethod m) {
  return m == FillMethod::kDeposition ? "deposition" : "lattice";
}

}  // namespace silotwin::twin
