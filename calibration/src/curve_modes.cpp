#include "curve_modes.hpp"

#include <cmath>

namespace silotwin::calib {

namespace {

std::vector<CurveOffset> CurveOffsets(const std::vector<MeasuredTarget>& targets,
                                      const ResidualOptions& o, const std::vector<double>& noise) {
  std::vector<CurveOffset> curves;
  std::size_t offset = 0;
  auto add = [&](std::size_t t, int kind, const CellMeans& measured,
                 const std::vector<double>& sim_err) {
    CurveOffset c;
    c.target = t;
    c.offset = offset;
    c.count = measured.mean.size();
    c.kind = kind;
    c.repeats = static_cast<double>(targets[t].repeats.size());
    const auto len = static_cast<Eigen::Index>(c.count);
    c.modes.resize(len, kCurveModes);
    Eigen::VectorXd v2(len);
    for (Eigen::Index j = 0; j < len; ++j) {
      const auto jj = static_cast<std::size_t>(j);
      const double w = measured.mean[jj] / std::hypot(measured.error[jj], sim_err[jj]);
      const double x =
          len > 1 ? 2.0 * static_cast<double>(j) / static_cast<double>(len - 1) - 1 : 0;
      c.modes(j, 0) = w;
      c.modes(j, 1) = w * x;
      c.modes(j, 2) = w * (1.5 * x * x - 0.5);
      v2(j) = noise[offset + jj] * noise[offset + jj];
    }
    const Eigen::MatrixXd MtM = c.modes.transpose() * c.modes;
    c.projector = MtM.ldlt().solve(c.modes.transpose());
    c.independent_var = (c.projector * v2.asDiagonal() * c.projector.transpose()).diagonal();
    c.leverage = (c.modes * c.projector).diagonal();
    curves.push_back(std::move(c));
  };
  for (std::size_t t = 0; t < targets.size(); ++t) {
    const MeasuredTarget& target = targets[t];
    const std::size_t cells = target.cells.count;
    if (o.use_Q_of_h) add(t, 0, target.measured, target.sim_Q_err);
    offset += o.use_Q_of_h ? cells : 0;
    offset += o.use_h_of_t ? cells : 0;
    if (target.measured_P_bottom) add(t, 1, *target.measured_P_bottom, target.sim_P_err);
    offset += target.measured_P_bottom ? cells : 0;
  }
  return curves;
}

std::array<RepeatSpread, kCurveKinds> MeasuredRepeatSpread(
    const std::vector<MeasuredTarget>& targets) {
  std::array<RepeatSpread, kCurveKinds> spread{};
  for (const MeasuredTarget& target : targets) {
    const std::size_t n = target.repeats.size();
    if (n < 2) continue;
    for (int kind = 0; kind < kCurveKinds; ++kind) {
      if (kind == 1 && !target.measured_P_bottom) continue;
      const CellMeans& mean = kind == 0 ? target.measured : *target.measured_P_bottom;
      auto curve = [&](const MeasuredRun& r) -> const CellMeans& {
        return kind == 0 ? r.Q : *r.P_bottom;
      };
      std::vector<double> w(mean.mean.size());
      double W = 0;
      for (std::size_t j = 0; j < w.size(); ++j) {
        double var = 0;
        for (const MeasuredRun& r : target.repeats) var += std::pow(curve(r).error[j], 2);
        w[j] = mean.mean[j] * mean.mean[j] / (var / static_cast<double>(n));
        W += w[j];
      }
      for (const MeasuredRun& r : target.repeats) {
        double e = 0;
        for (std::size_t j = 0; j < w.size(); ++j)
          e += w[j] * (curve(r).mean[j] - mean.mean[j]) / mean.mean[j];
        spread[kind].squares += std::pow(e / W, 2);
      }
      spread[kind].cells += static_cast<double>(n - 1) / W;
      spread[kind].dof += static_cast<double>(n - 1);
    }
  }
  return spread;
}

// What the response surface predicts a target's load simulates, per cell, by inverting its

}  // namespace

NoiseModel MakeNoiseModel(const std::vector<MeasuredTarget>& targets, const ResidualOptions& o) {
  NoiseModel model;
  for (const auto& t : targets) {
    for (std::size_t c = 0; c < t.cells.count && o.use_Q_of_h; ++c)
      model.noise.push_back(t.sim_Q_err[c] / std::hypot(t.measured.error[c], t.sim_Q_err[c]));
    for (std::size_t c = 0; c < t.cells.count && o.use_h_of_t; ++c) model.noise.push_back(0.0);
    for (std::size_t c = 0; c < t.cells.count && t.measured_P_bottom; ++c)
      model.noise.push_back(t.sim_P_err[c] /
                            std::hypot(t.measured_P_bottom->error[c], t.sim_P_err[c]));
  }
  model.curves = CurveOffsets(targets, o, model.noise);
  model.repeat_spread = MeasuredRepeatSpread(targets);
  return model;
}

}  // namespace silotwin::calib
