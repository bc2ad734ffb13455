// The claims analysis (claims.hpp) written out: a text account for the terminal, every number as
// JSON (DIR/claims.json), and a page in the report's style (DIR/claims.html) with the verdicts, a
// table of the runs' measures and the plots: Q(h) unforced and forced, the rises with their
// errors, the bottom pressure, and W_D* against 4 h/Ds with the fitted master curve.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "silotwin/report/report.hpp"
#include "silotwin/study/claims.hpp"

namespace silotwin::study {

std::string ClaimsText(const ClaimsAnalysis& a);
nlohmann::json ClaimsJson(const ClaimsAnalysis& a);
std::vector<report::PageSection> ClaimsPage(const ClaimsAnalysis& a);

}  // namespace silotwin::study
