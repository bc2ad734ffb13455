#include "response_surface.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include <spdlog/spdlog.h>

#include "parameter_errors.hpp"
#include "search_space.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::calib {

Eigen::VectorXd ResponseSurface::Step(const std::vector<ParameterSpec>& specs,
                                      const std::vector<double>& u,
                                      const std::vector<double>& steps) const {
  const auto n = static_cast<Eigen::Index>(u.size());
  Eigen::VectorXd res(n);
  for (Eigen::Index i = 0; i < n; ++i) res(i) = specs[static_cast<std::size_t>(i)].resolution;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(res.asDiagonal() * information *
                                                     res.asDiagonal());
  Eigen::MatrixXd pinv = Eigen::MatrixXd::Zero(n, n);
  for (Eigen::Index k = 0; k < n; ++k)
    if (eig.eigenvalues()(k) > 1)  // 1 sigma below one resolution unit
      pinv +=
          eig.eigenvectors().col(k) * eig.eigenvectors().col(k).transpose() / eig.eigenvalues()(k);
  pinv = res.asDiagonal() * pinv * res.asDiagonal();
  const Eigen::VectorXd gradient = G.transpose() * W * a;  // of half the GLS cost, per unit u
  Eigen::VectorXd delta = -pinv * gradient;
  // Along a direction the information leaves undetermined the slope can still say, beyond its
  // noise (3 sigma, the meat), which way is down: far from the minimum, where a failure boundary
  // thins the replays, or at a bound. There the step is the Newton step of the curvature as
  // fitted (the noise's part kept: it only shortens the step), within the box.
  for (Eigen::Index k = 0; k < n; ++k) {
    if (eig.eigenvalues()(k) > 1) continue;
    const Eigen::VectorXd d = res.asDiagonal() * eig.eigenvectors().col(k);
    const double slope = d.dot(gradient), noise = std::sqrt(std::max(0.0, d.dot(meat * d)));
    const double curvature = d.dot(raw_information * d);
    if (!(std::abs(slope) > 3 * noise) || !(curvature > 0)) continue;
    delta -= slope / curvature * d;
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto& p = specs[static_cast<std::size_t>(i)];
    const double s = steps[static_cast<std::size_t>(i)];
    const double ui = u[static_cast<std::size_t>(i)];
    delta(i) = std::clamp(delta(i), -s, s);
    delta(i) = std::clamp(ui + delta(i), ToInternal(p, p.lower), ToInternal(p, p.upper)) - ui;
  }
  return delta;
}

namespace {

// The distinct successful replays within the box around u0. A point met twice (Ceres revisiting
// it, the design reusing a stencil point) is one replay, not two realisations.
std::vector<const Evaluator::Evaluated*> NearbyReplays(
    const std::vector<Evaluator::Evaluated>& evaluated, const std::vector<double>& u0,
    const std::vector<double>& steps, std::size_t residuals) {
  std::vector<const Evaluator::Evaluated*> near;
  for (const auto& e : evaluated) {
    bool inside = e.residuals.size() == residuals;
    for (std::size_t i = 0; i < u0.size() && inside; ++i)
      inside = std::abs(e.u[i] - u0[i]) <= 1.001 * steps[i];
    if (inside &&
        std::none_of(near.begin(), near.end(), [&](const auto* o) { return o->u == e.u; }))
      near.push_back(&e);
  }
  return near;
}

// The quadratic's design in units of the steps, so that X^T X is well scaled: intercept, slopes,
// the diagonal curvatures and (`cross`) the cross terms. Without the curvature the intercept of a
// symmetric stencil would be biased by (step^2 / 3) r'' — with steps kept above the noise, larger
// than the error it is meant to have; without the cross terms a corner of the box, where friction
// and stiffness trade, would bend the slopes.
Eigen::MatrixXd QuadraticDesign(const std::vector<const Evaluator::Evaluated*>& near,
                                const std::vector<double>& u0, const std::vector<double>& steps,
                                bool cross) {
  const auto n = static_cast<Eigen::Index>(u0.size());
  const Eigen::Index pairs = n * (n - 1) / 2;
  Eigen::MatrixXd X(static_cast<Eigen::Index>(near.size()), 2 * n + 1 + (cross ? pairs : 0));
  for (std::size_t k = 0; k < near.size(); ++k) {
    const auto kk = static_cast<Eigen::Index>(k);
    Eigen::VectorXd x(n);
    for (Eigen::Index i = 0; i < n; ++i)
      x(i) = (near[k]->u[static_cast<std::size_t>(i)] - u0[static_cast<std::size_t>(i)]) /
             steps[static_cast<std::size_t>(i)];
    X(kk, 0) = 1;
    X.block(kk, 1, 1, n) = x.transpose();
    X.block(kk, n + 1, 1, n) = x.cwiseAbs2().transpose();
    Eigen::Index c = 2 * n + 1;
    for (Eigen::Index i = 0; cross && i < n; ++i)
      for (Eigen::Index j = i + 1; j < n; ++j) X(kk, c++) = x(i) * x(j);
  }
  return X;
}

// The least-squares quadratic through the replays: a and G of the surface, (X^T X)^-1, and each
// replay's misfit to it with its degrees of freedom. The full quadratic where the replays
// determine it, else the curvatures alone (no corners yet, or their replays failed); false where
// not even that is determined.
struct QuadraticFit {
  Eigen::MatrixXd XtX_inv;
  Eigen::MatrixXd misfit;  // replays x residuals
  double dof = 0;
};
bool FitQuadratic(const std::vector<const Evaluator::Evaluated*>& near,
                  const std::vector<double>& u0, const std::vector<double>& steps, Eigen::Index m,
                  ResponseSurface& s, QuadraticFit& fit) {
  const auto n = static_cast<Eigen::Index>(u0.size());
  Eigen::MatrixXd R(static_cast<Eigen::Index>(near.size()), m);
  for (std::size_t k = 0; k < near.size(); ++k)
    for (Eigen::Index j = 0; j < m; ++j)
      R(static_cast<Eigen::Index>(k), j) = near[k]->residuals[static_cast<std::size_t>(j)];
  Eigen::MatrixXd X;
  bool full_rank = false;
  for (const bool cross : {true, false}) {
    if (cross && n < 2) continue;
    X = QuadraticDesign(near, u0, steps, cross);
    full_rank = X.rows() >= X.cols() &&
                Eigen::FullPivLU<Eigen::MatrixXd>(X.transpose() * X).rank() == X.cols();
    if (full_rank) break;
  }
  fit.XtX_inv = Eigen::MatrixXd::Zero(X.cols(), X.cols());
  if (!full_rank) return false;
  Eigen::VectorXd inv_steps(n);
  for (Eigen::Index i = 0; i < n; ++i) inv_steps(i) = 1 / steps[static_cast<std::size_t>(i)];
  fit.XtX_inv = (X.transpose() * X).inverse();
  const Eigen::MatrixXd B = fit.XtX_inv * X.transpose() * R;  // cols x m
  s.a = B.row(0).transpose();
  s.G = B.middleRows(1, n).transpose() * inv_steps.asDiagonal();
  fit.misfit = R - X * B;
  fit.dof = static_cast<double>(static_cast<Eigen::Index>(near.size()) - X.cols());
  return true;
}

// Each replay's misfit to the surface, per curve: its projection on the modes is the replay's
// common offset, tilt and bend, the rest its cells' own noise. The rest's scatter over what the
// cells' errors predict for it (N - cols degrees of freedom per curve) scales the cells' noise;
// the modes' scatter, less what the scaled cell noise gives them, is one replay's mode variance.
void EstimateReplayScatter(const QuadraticFit& fit, const NoiseModel& model,
                           OffsetVariances& offsets) {
  const Eigen::MatrixXd& E = fit.misfit;
  const double dof = fit.dof;
  const auto& curves = model.curves;
  std::array<double, kCurveKinds> rest_ss{}, rest_expected{};
  std::vector<Eigen::VectorXd> amplitude_ss(curves.size(), Eigen::VectorXd::Zero(kCurveModes));
  for (std::size_t ci = 0; ci < curves.size() && dof > 0; ++ci) {
    const CurveOffset& c = curves[ci];
    const auto off = static_cast<Eigen::Index>(c.offset), len = static_cast<Eigen::Index>(c.count);
    for (Eigen::Index k = 0; k < E.rows(); ++k) {
      const Eigen::VectorXd e = E.row(k).segment(off, len).transpose();
      const Eigen::VectorXd amplitudes = c.projector * e;
      amplitude_ss[ci] += amplitudes.cwiseAbs2();
      rest_ss[c.kind] += (e - c.modes * amplitudes).squaredNorm();
    }
    for (Eigen::Index j = 0; j < len; ++j) {
      const double v = model.noise[static_cast<std::size_t>(off + j)];
      rest_expected[c.kind] += dof * v * v * (1 - c.leverage(j));
    }
  }
  for (int k = 0; k < kCurveKinds; ++k)
    if (rest_expected[k] > 0) offsets.cell_scale_sq[k] = rest_ss[k] / rest_expected[k];
  std::array<std::array<double, kCurveModes>, kCurveKinds> sum{};
  std::array<double, kCurveKinds> count{};
  for (std::size_t ci = 0; ci < curves.size() && dof > 0; ++ci) {
    const CurveOffset& c = curves[ci];
    for (int mode = 0; mode < kCurveModes; ++mode)
      sum[c.kind][mode] +=
          amplitude_ss[ci](mode) - dof * offsets.cell_scale_sq[c.kind] * c.independent_var(mode);
    count[c.kind] += dof;
  }
  for (int k = 0; k < kCurveKinds; ++k)
    for (int mode = 0; mode < kCurveModes; ++mode)
      offsets.replay[k][mode] = count[k] > 0 ? std::max(0.0, sum[k][mode] / count[k]) : 0.0;
}

// The residuals' covariance in weighted units: each cell's own noise (the measurement's part,
// sqrt(1 - noise_j^2), common to all replays; the replays' part as the surface averages it, by
// `replay_factor` = (X^T X)^-1_00) and every curve's common modes (the measured run's, and the
// replays' as averaged); and the covariance of the slopes' noise per unit of their variance. A
// measured run's offset is taken to vary at least as much as the twin's (its repeats, when there
// are any, may say more): a run that is itself an average of repeats is then given a
// conservative error.
struct ResidualCovariance {
  Eigen::MatrixXd measured, replay, slope_noise;
};
ResidualCovariance CovarianceOfResiduals(const NoiseModel& model, double replay_factor,
                                         OffsetVariances& offsets) {
  const auto m = static_cast<Eigen::Index>(model.noise.size());
  for (int k = 0; k < kCurveKinds; ++k) {
    offsets.measured[k] = offsets.replay[k];
    offsets.measured[k][0] = std::max(
        model.repeat_spread[k].OffsetVariance(offsets.cell_scale_sq[k]), offsets.replay[k][0]);
  }
  ResidualCovariance v{Eigen::MatrixXd::Zero(m, m), Eigen::MatrixXd::Zero(m, m),
                       Eigen::MatrixXd::Zero(m, m)};
  Eigen::VectorXd cell_scale_sq = Eigen::VectorXd::Ones(m);
  for (const auto& c : model.curves)
    cell_scale_sq.segment(static_cast<Eigen::Index>(c.offset), static_cast<Eigen::Index>(c.count))
        .setConstant(offsets.cell_scale_sq[c.kind]);
  for (Eigen::Index j = 0; j < m; ++j) {
    const double noise = model.noise[static_cast<std::size_t>(j)];
    const double v2 = noise * noise;
    v.measured(j, j) = cell_scale_sq(j) * (1 - v2);
    v.replay(j, j) = cell_scale_sq(j) * v2 * replay_factor;
    v.slope_noise(j, j) = cell_scale_sq(j) * v2;
  }
  for (const auto& c : model.curves) {
    const auto off = static_cast<Eigen::Index>(c.offset), len = static_cast<Eigen::Index>(c.count);
    for (int mode = 0; mode < kCurveModes; ++mode) {
      const Eigen::MatrixXd mm = c.modes.col(mode) * c.modes.col(mode).transpose();
      v.measured.block(off, off, len, len) += offsets.measured[c.kind][mode] / c.repeats * mm;
      v.replay.block(off, off, len, len) += offsets.replay[c.kind][mode] * replay_factor * mm;
      v.slope_noise.block(off, off, len, len) += offsets.replay[c.kind][mode] * mm;
    }
  }
  return v;
}

// A parameter moves a whole curve smoothly in h: its slopes are projected on the curve's modes
// (offset, tilt, bend), so that each of the twenty cells' own replay noise does not enter
// G^T W G on its own. Fitted cell by cell, that noise made up 62 % of the friction's G^T W G
// and 40 % of the stiffness's (the twin, seeds 11 and 12, every replay in the surface), and the
// noise correction left too little to resolve friction from stiffness; projected, 12 % and 15 %.
void ProjectSlopesOnModes(const std::vector<CurveOffset>& curves, Eigen::MatrixXd& G,
                          Eigen::MatrixXd& slope_noise) {
  for (const auto& c : curves) {
    const auto off = static_cast<Eigen::Index>(c.offset), len = static_cast<Eigen::Index>(c.count);
    const Eigen::MatrixXd hat = c.modes * c.projector;
    G.middleRows(off, len) = hat * G.middleRows(off, len);
    slope_noise.block(off, off, len, len) =
        hat * slope_noise.block(off, off, len, len) * hat.transpose();
  }
}

// Generalised least squares, W = V^-1: the cells of a curve that move together carry one
// offset's worth of information, not their number's; the plain sum of squares would let the
// smooth Q(h) cells (small independent errors, a common offset far beyond them) outweigh the
// bottom pressure that separates friction from stiffness, and pull the minimum with them. The
// information is corrected for the noise in the slopes: E[G^T W G] = G0^T W G0 + sum_jk W_jk
// Cov(G_j, G_k); its share is removed, keeping the matrix >= 0.
void WeighByCovariance(const ResidualCovariance& cov, const Eigen::MatrixXd& slope_cov,
                       ResponseSurface& s) {
  const auto m = cov.measured.rows();
  const Eigen::MatrixXd V = cov.measured + cov.replay;
  s.W = V.ldlt().solve(Eigen::MatrixXd::Identity(m, m));
  const Eigen::MatrixXd WG = s.W * s.G;
  s.information = s.G.transpose() * WG;
  s.raw_information = s.information;
  s.meat = WG.transpose() * V * WG;
  s.replay_meat = WG.transpose() * cov.replay * WG;
  const double noise_sq = s.W.cwiseProduct(cov.slope_noise).sum();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(s.information - noise_sq * slope_cov);
  const Eigen::VectorXd clipped = eig.eigenvalues().cwiseMax(0.0);
  s.information = eig.eigenvectors() * clipped.asDiagonal() * eig.eigenvectors().transpose();
}

// The points of a central composite design around u: the centre, +-scale * step along each axis
// and the 2^n corners, clamped into the bounds (duplicates the clamping makes dropped). The
// corners let the surface fit the cross terms; a replicate design at another scale adds
// independent replays inside the same box.
std::vector<std::vector<double>> CompositeDesign(const std::vector<ParameterSpec>& specs,
                                                 const std::vector<double>& u,
                                                 const std::vector<double>& steps, double scale) {
  const std::size_t n = u.size();
  std::vector<std::vector<double>> points{u};
  auto add = [&](std::vector<double> q) {
    for (std::size_t i = 0; i < n; ++i)
      q[i] = std::clamp(q[i], ToInternal(specs[i], specs[i].lower),
                        ToInternal(specs[i], specs[i].upper));
    if (std::find(points.begin(), points.end(), q) == points.end()) points.push_back(q);
  };
  for (std::size_t i = 0; i < n; ++i)
    for (const double sign : {-1.0, 1.0}) {
      auto q = u;
      q[i] += sign * scale * steps[i];
      add(q);
    }
  for (std::size_t corner = 0; n > 1 && corner < (std::size_t{1} << n); ++corner) {
    auto q = u;
    for (std::size_t i = 0; i < n; ++i) q[i] += ((corner >> i) & 1 ? 1.0 : -1.0) * scale * steps[i];
    add(q);
  }
  return points;
}

}  // namespace

ResponseSurface FitResponseSurface(const std::vector<Evaluator::Evaluated>& evaluated,
                                   const std::vector<double>& u0, const std::vector<double>& steps,
                                   const NoiseModel& noise, const ReplayCallback& fallback) {
  const auto n = static_cast<Eigen::Index>(u0.size());
  const auto m = static_cast<Eigen::Index>(noise.noise.size());
  const auto near = NearbyReplays(evaluated, u0, steps, noise.noise.size());
  ResponseSurface s;
  s.points = near.size();
  QuadraticFit fit;
  if (FitQuadratic(near, u0, steps, m, s, fit)) {
    EstimateReplayScatter(fit, noise, s.offsets);
  } else {
    // Not enough distinct replays (failed stencil points): the centre and its differences.
    spdlog::warn("response surface: only {} usable replays near the solution; using the stencil",
                 near.size());
    s.a = Eigen::Map<const Eigen::VectorXd>(fallback.centre().residuals.data(), m);
    s.G = fallback.jacobian_matrix();
    fit.XtX_inv(0, 0) = 1;
    for (Eigen::Index i = 1; i <= n; ++i) fit.XtX_inv(i, i) = 0.5;  // a central difference
  }
  // Each replay residual carries the replay noise noise_j (independent between replays); the
  // measured part of the weighted error, sqrt(1 - noise_j^2), is common to all replays.
  Eigen::VectorXd inv_steps(n);
  for (Eigen::Index i = 0; i < n; ++i) inv_steps(i) = 1 / steps[static_cast<std::size_t>(i)];
  const Eigen::MatrixXd slope_cov =
      inv_steps.asDiagonal() * fit.XtX_inv.block(1, 1, n, n) * inv_steps.asDiagonal();
  ResidualCovariance cov = CovarianceOfResiduals(noise, fit.XtX_inv(0, 0), s.offsets);
  ProjectSlopesOnModes(noise.curves, s.G, cov.slope_noise);
  WeighByCovariance(cov, slope_cov, s);
  return s;
}

Polish PolishOnResponseSurface(Evaluator& evaluator, const ReplayCallback& callback,
                               const CalibrationOptions& options, const NoiseModel& noise,
                               std::vector<double>& u) {
  // Ceres walked on single replays, and its last point can sit on a replay's noise; a local
  // quadratic response surface fitted to every replay within a box around the current point
  // averages that noise out, and its generalised-least-squares minimum (no robust loss) is the
  // answer. Each round evaluates a composite design in the box (centre, axes, corners) and moves
  // at most a box's half-width; once the minimum stays put, replicate designs at smaller scales
  // add replays inside the box until the replays' noise is at most `max_replay_share` of a
  // parameter's variance (or `replicate_designs` were added): with one replay per coefficient it
  // is as large as the measurement's own.
  // The box's half-width is the stencil's step, but at least the parameter's resolution: far from
  // the minimum a stencil shrinks its steps (the slope is strong there), and a box that small
  // would see nothing but the replays' common offsets, which the stencil's noise estimate (the
  // cells' own scatter) does not count.
  const std::size_t n = options.parameters.size();
  const Eigen::VectorXd resolution = Resolutions(options.parameters);
  constexpr std::array<double, 4> kDesignScales = {1.0, 0.5, 0.75, 0.25};
  Polish polish;
  polish.box = callback.steps();
  for (std::size_t i = 0; i < n; ++i)
    polish.box[i] = std::max(
        polish.box[i], std::min(options.parameters[i].resolution, options.parameters[i].max_step));
  // The surface is fitted to every replay within twice the box, not the design's points alone:
  // nine points (fewer where the bounds clamp them) leave a six-coefficient quadratic per cell
  // little to average, and its minimum follows the replays' noise. On the twin (216 cached
  // replays of one calibration, offline) boxes one step apart put the minimum at friction
  // 0.48-0.56; twice the box, at 0.485-0.49 from every centre. Where the quadratic fits the
  // wider region less well, the replays' scatter about it grows, and so does the error.
  constexpr double kSurfaceReach = 2;
  std::vector<double> region = polish.box;
  for (double& x : region) x *= kSurfaceReach;
  int replicates = 0;
  for (int round = 0; round < 6 + options.replicate_designs; ++round) {
    const double scale = kDesignScales[static_cast<std::size_t>(replicates) % kDesignScales.size()];
    evaluator.Evaluate(CompositeDesign(options.parameters, u, polish.box, scale), Role::kDesign);
    ++polish.designs;
    polish.surface = FitResponseSurface(evaluator.evaluated(), u, region, noise, callback);
    const Eigen::VectorXd delta = polish.surface.Step(options.parameters, u, polish.box);
    bool converged = true;
    for (std::size_t i = 0; i < n; ++i) {
      converged = converged && std::abs(delta(static_cast<Eigen::Index>(i))) < 0.2 * polish.box[i];
      u[i] += delta(static_cast<Eigen::Index>(i));
    }
    polish.surface.Shift(delta);
    polish.replay_share = ReplayShareOfVariance(polish.surface, resolution);
    spdlog::info(
        "response surface over {} replays: {}; the replays' share of the variance {:.0f} %",
        polish.surface.points, evaluator.Describe(ToPhysical(options.parameters, u)),
        100 * polish.replay_share);
    if (!converged) {
      replicates = 0;  // moved: a fresh design around the new point
      continue;
    }
    if (polish.replay_share <= options.max_replay_share || replicates >= options.replicate_designs)
      break;
    ++replicates;
  }
  return polish;
}

}  // namespace silotwin::calib
