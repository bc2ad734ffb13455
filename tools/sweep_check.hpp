// `silotwin check STUDY.toml`: a study's rows and what each will cost, printed by check.cpp.
#pragma once

#include "silotwin/study/study.hpp"

namespace silotwin::cli {

void PrintStudy(const study::Study& study);

}  // namespace silotwin::cli
