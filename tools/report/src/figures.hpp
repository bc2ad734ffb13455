// The report's figures, one function each, over the curves every figure shares (report.hpp's
// AnalyseReport calls them in the page's order).
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "silotwin/core/curves.hpp"
#include "silotwin/report/report.hpp"

namespace silotwin::report {

// Each measured condition's and each simulation's Q on the shared cells, with its flowing part
// and its series' style.
struct ConditionCurve {
  RepeatAverage Q;  // Q.mean.mean and Q.spread per cell
  std::optional<HeightSpan> span;
  std::size_t style = 0;
};
struct SimulationCurve {
  std::vector<double> Q;
  std::optional<HeightSpan> span;
  std::size_t style = 0;
};
struct SharedCurves {
  HeightCells cells;
  std::vector<double> centers;
  double h_max_mm = 0;  // the highest h of any run: where the reference lines end
  std::vector<ConditionCurve> conditions;
  std::vector<SimulationCurve> simulations;
};

// Every run's Q on cells of `width_mm` over all their heights.
SharedCurves ReduceCurves(const ReportInputs& in, double width_mm);

// Each simulation against the measured condition of its apparatus and overweight; what cannot be
// compared is said in `warnings`.
std::vector<Comparison> CompareWithMeasurements(const ReportInputs& in, const SharedCurves& c,
                                                std::vector<std::string>& warnings);

Figure FlowRateFigure(const ReportInputs& in, const SharedCurves& c);
Figure HeightTimeFigure(const ReportInputs& in, const SharedCurves& c);
// `column` is P_bottom_Pa or P_mean_Pa.
Figure PressureFigure(const ReportInputs& in, const SharedCurves& c, const std::string& column);
// Sets the analysis' master curve (and its warning, if it cannot be fitted).
Figure DissipationFigure(const ReportInputs& in, const SharedCurves& c, ReportAnalysis& a);
Figure ResidualFigure(const ReportInputs& in, const SharedCurves& c,
                      const std::vector<Comparison>& comparisons);
// Drawn only with a calibration file.
Figure CalibrationCostFigure(const CalibrationResult& calibration);

}  // namespace silotwin::report
