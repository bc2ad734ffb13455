#include "ceres_search.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "search_space.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::calib {

void ReplayCallback::Prepare(bool with_jacobian, Role role) {
  const std::vector<double> u(u_, u_ + n_);
  if (u != centre_u_) {
    centre_u_ = u;
    jacobian_ready_ = false;
    auto result = evaluator_.Evaluate({u}, role);
    centre_ = std::move(result.front());
  }
  if (with_jacobian && centre_.ok && !jacobian_ready_) ComputeJacobian();
}

void ReplayCallback::ComputeJacobian() {
  const std::size_t m = centre_.residuals.size();
  jacobian_ = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(m), static_cast<Eigen::Index>(n_));
  snr_.assign(n_, 0.0);
  double noise_norm = 0;
  for (double s : noise_) noise_norm += s * s;
  noise_norm = std::sqrt(2 * noise_norm);  // of r(+) - r(-)
  std::vector<std::size_t> pending(n_);
  for (std::size_t i = 0; i < n_; ++i) pending[i] = i;
  for (int round = 0; !pending.empty() && round < 6; ++round) {
    std::vector<std::vector<double>> points;
    std::vector<std::pair<double, double>> span;  // (u-, u+) per pending direction
    for (std::size_t i : pending) {
      const auto& p = options_.parameters[i];
      const double lo = ToInternal(p, p.lower), hi = ToInternal(p, p.upper);
      const double up = std::min(centre_u_[i] + steps_[i], hi);
      const double down = std::max(centre_u_[i] - steps_[i], lo);
      span.emplace_back(down, up);
      for (double v : {down, up}) {
        auto q = centre_u_;
        q[i] = v;
        points.push_back(q);
      }
    }
    const auto results = evaluator_.Evaluate(points, Role::kStencil);
    std::vector<std::size_t> again;
    for (std::size_t k = 0; k < pending.size(); ++k) {
      const std::size_t i = pending[k];
      const PointResult& minus = results[2 * k];
      const PointResult& plus = results[2 * k + 1];
      // A failed side falls back to the one-sided difference with the centre.
      const PointResult* a = minus.ok ? &minus : &centre_;
      const PointResult* b = plus.ok ? &plus : &centre_;
      const double ua = minus.ok ? span[k].first : centre_u_[i];
      const double ub = plus.ok ? span[k].second : centre_u_[i];
      if (a == b || !(ub > ua)) {
        spdlog::warn("derivative in {}: both stencil points failed; treated as flat",
                     options_.parameters[i].name);
        continue;
      }
      double signal = 0;
      for (std::size_t j = 0; j < m; ++j) {
        const double d = b->residuals[j] - a->residuals[j];
        jacobian_(static_cast<Eigen::Index>(j), static_cast<Eigen::Index>(i)) = d / (ub - ua);
        signal += d * d;
      }
      snr_[i] = noise_norm > 0 ? std::sqrt(signal) / noise_norm : INFINITY;
      const double max_step = options_.parameters[i].max_step;
      // Far above the noise, a smaller step measures the local slope better (less curvature
      // in the stencil); it is used from the next derivative on.
      const double min_step = options_.parameters[i].step / 16;
      if (snr_[i] > 4 * options_.min_signal_to_noise && steps_[i] > min_step)
        steps_[i] = std::max(steps_[i] / 2, min_step);
      if (snr_[i] < options_.min_signal_to_noise && steps_[i] < max_step) {
        steps_[i] = std::min(2 * steps_[i], max_step);
        spdlog::info("derivative in {}: signal {:.2g}x the noise; step raised to {:.3g}",
                     options_.parameters[i].name, snr_[i], steps_[i]);
        again.push_back(i);
      }
    }
    pending = again;
  }
  jacobian_ready_ = true;
}

namespace {

// One observation: residual i of the callback's current point.
class ThinResidual : public ceres::CostFunction {
 public:
  ThinResidual(const ReplayCallback& callback, std::size_t index, int parameters)
      : callback_(callback), index_(index) {
    set_num_residuals(1);
    mutable_parameter_block_sizes()->push_back(parameters);
  }
  bool Evaluate(double const* const* /*parameters*/, double* residuals,
                double** jacobians) const override {
    if (!callback_.ok()) return false;  // the replay failed: Ceres rejects the step
    residuals[0] = callback_.residual(index_);
    if (jacobians && jacobians[0])
      for (int j = 0; j < parameter_block_sizes()[0]; ++j)
        jacobians[0][j] = callback_.jacobian(index_, static_cast<std::size_t>(j));
    return true;
  }

 private:
  const ReplayCallback& callback_;
  std::size_t index_;
};

// Counts iterations for the progress display, and ends the search once a successful step gains
// less than the replay noise can fake: twice the standard deviation of the cost difference between
// two replays at the current point, sqrt(2 sum_j noise_j^2 r_j^2). Beyond that Ceres would be
// chasing noise; the response-surface polish takes over.
class IterationCounter : public ceres::IterationCallback {
 public:
  IterationCounter(Evaluator& e, const ReplayCallback& callback, const std::vector<double>& noise)
      : evaluator_(e), callback_(callback), noise_(noise) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    evaluator_.set_iteration(s.iteration + 1);
    if (s.iteration == 0 || !s.step_is_successful || !callback_.ok()) return ceres::SOLVER_CONTINUE;
    double var = 0;
    for (std::size_t j = 0; j < noise_.size(); ++j) {
      const double r = callback_.residual(j);
      var += 2 * noise_[j] * noise_[j] * r * r;
    }
    if (s.cost_change < 2 * std::sqrt(var)) {
      spdlog::info("iteration {}: cost gain {:.3g} is within the replay noise ({:.3g}); stopping",
                   s.iteration, s.cost_change, 2 * std::sqrt(var));
      return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    }
    return ceres::SOLVER_CONTINUE;
  }

 private:
  Evaluator& evaluator_;
  const ReplayCallback& callback_;
  const std::vector<double>& noise_;
};

}  // namespace

ceres::Solver::Summary SearchWithCeres(Evaluator& evaluator, ReplayCallback& callback,
                                       const CalibrationOptions& options, std::vector<double>& u,
                                       const std::vector<double>& noise) {
  const std::size_t n = options.parameters.size(), m = noise.size();
  ceres::Problem::Options problem_options;
  problem_options.evaluation_callback = &callback;
  ceres::Problem problem(problem_options);
  for (std::size_t i = 0; i < m; ++i)
    problem.AddResidualBlock(new ThinResidual(callback, i, static_cast<int>(n)),
                             new ceres::HuberLoss(options.huber_sigmas), u.data());
  for (std::size_t i = 0; i < n; ++i) {
    const auto& p = options.parameters[i];
    problem.SetParameterLowerBound(u.data(), static_cast<int>(i), ToInternal(p, p.lower));
    problem.SetParameterUpperBound(u.data(), static_cast<int>(i), ToInternal(p, p.upper));
  }
  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::DENSE_QR;
  solver.max_num_iterations = options.max_iterations;
  solver.function_tolerance = 1e-4;  // the cost is noisy: resolving it further chases noise
  solver.parameter_tolerance = 1e-4;
  solver.num_threads = 1;  // replays are the parallel part
  solver.logging_type = ceres::SILENT;
  IterationCounter counter(evaluator, callback, noise);
  solver.callbacks.push_back(&counter);
  solver.update_state_every_iteration = true;
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  if (!summary.IsSolutionUsable())
    throw RunError(fmt::format("Ceres found no usable solution: {}", summary.message));
  return summary;
}

}  // namespace silotwin::calib
