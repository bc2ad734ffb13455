// AnalyseReport: numbers and plotly figures from checked inputs (see report.hpp), as a short
// pipeline over the figures (figures.hpp).
#include <algorithm>

#include "figures.hpp"
#include "silotwin/report/report.hpp"

namespace silotwin::report {

ReportAnalysis AnalyseReport(const ReportInputs& in) {
  ReportAnalysis a;
  if (in.mixed_apparatus)
    a.warnings.emplace_back(
        "Runs of different apparatus are shown together (--allow-different-apparatus); each "
        "simulation is compared only with measurements of its own apparatus and overweight.");
  const SharedCurves curves = ReduceCurves(in, in.request.bin_width_mm);
  a.bins = curves.cells;
  a.comparisons = CompareWithMeasurements(in, curves, a.warnings);

  // The page's order: the flow curves and their residual first (is the twin right?), then what
  // only the simulation knows, then the calibration.
  a.figures.push_back(FlowRateFigure(in, curves));
  a.figures.push_back(HeightTimeFigure(in, curves));
  a.figures.push_back(ResidualFigure(in, curves, a.comparisons));
  a.figures.push_back(PressureFigure(in, curves, "P_bottom_Pa"));
  a.figures.push_back(PressureFigure(in, curves, "P_mean_Pa"));
  a.figures.push_back(DissipationFigure(in, curves, a));
  if (in.calibration) a.figures.push_back(CalibrationCostFigure(*in.calibration));
  return a;
}

}  // namespace silotwin::report
