// The Ceres stage of the calibration: Levenberg-Marquardt over thin per-observation residuals,
// each with a Huber loss, fed by an EvaluationCallback that replays the point Ceres is about to
// evaluate and (on request) its derivative stencil.
#pragma once

#include <cstddef>
#include <vector>

#include <ceres/ceres.h>
#include <Eigen/Dense>

#include "evaluator.hpp"

namespace silotwin::calib {

// Computes residuals and (on request) the stencil Jacobian at the point Ceres is about to evaluate;
// the thin per-observation cost functions copy from it. The point is the one `u` points to.
class ReplayCallback : public ceres::EvaluationCallback {
 public:
  ReplayCallback(Evaluator& evaluator, const CalibrationOptions& options, double* u,
                 std::vector<double> noise, std::vector<double> steps)
      : evaluator_(evaluator),
        options_(options),
        u_(u),
        n_(options.parameters.size()),
        noise_(std::move(noise)),
        steps_(std::move(steps)) {}

  void PrepareForEvaluation(bool evaluate_jacobians, bool /*new_evaluation_point*/) override {
    Prepare(evaluate_jacobians, Role::kTrial);
  }
  // Replays the current point unless it is the last one replayed; the Jacobian if asked for.
  void Prepare(bool with_jacobian, Role role);

  bool ok() const { return centre_.ok; }
  const PointResult& centre() const { return centre_; }
  double residual(std::size_t i) const { return centre_.residuals[i]; }
  double jacobian(std::size_t i, std::size_t j) const {
    return jacobian_(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j));
  }
  const Eigen::MatrixXd& jacobian_matrix() const { return jacobian_; }
  const std::vector<double>& steps() const { return steps_; }
  std::vector<double> signal_to_noise() const { return snr_; }

 private:
  // Central differences on the star stencil, all 2n points at once; a direction whose difference
  // does not stand `min_signal_to_noise` above the replay noise is redone with double the step.
  void ComputeJacobian();

  Evaluator& evaluator_;
  const CalibrationOptions& options_;
  double* u_;
  std::size_t n_;
  std::vector<double> noise_;  // replay noise per residual, weighted units
  std::vector<double> steps_;
  std::vector<double> centre_u_;
  PointResult centre_;
  Eigen::MatrixXd jacobian_;
  bool jacobian_ready_ = false;
  std::vector<double> snr_;
};

// Ceres from `u` (moved to its answer) over `m` residuals: the Huber loss at `huber_sigmas`, the
// parameters' bounds, until a step gains less than the replay noise can fake. RunError if Ceres
// finds no usable solution.
ceres::Solver::Summary SearchWithCeres(Evaluator& evaluator, ReplayCallback& callback,
                                       const CalibrationOptions& options, std::vector<double>& u,
                                       const std::vector<double>& noise);

}  // namespace silotwin::calib
