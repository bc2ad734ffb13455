// The silotwin version, stored in every output file's provenance.
#pragma once

namespace silotwin {
const char* Version();        // "0.1.0"
const char* VersionDetail();  // version, git revision, build type and -march
}  // namespace silotwin
