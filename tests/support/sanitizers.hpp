// What the sanitizer build (scripts/test --sanitize, CI's second step) leaves out. A test whose
// worth is the physics of a whole small silo (a fill and a discharge of thousands of grains, one
// or more times) runs 20 to 50x slower under ASan+UBSan, and the code it runs is also run by
// smaller tests of the same suite. Such a test starts with SILOTWIN_SKIP_UNDER_SANITIZERS("those
// tests"), and still runs in the Release suite.
#pragma once

#include <gtest/gtest.h>

namespace silotwin::testing {

#if defined(__SANITIZE_ADDRESS__)
inline constexpr bool kUnderSanitizers = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
inline constexpr bool kUnderSanitizers = true;
#else
inline constexpr bool kUnderSanitizers = false;
#endif
#else
inline constexpr bool kUnderSanitizers = false;
#endif

}  // namespace silotwin::testing

#define SILOTWIN_SKIP_UNDER_SANITIZERS(covered_by)                                        \
  do {                                                                                    \
    if (::silotwin::testing::kUnderSanitizers)                                            \
      GTEST_SKIP() << "a physics check at size: under the sanitizers its code is run by " \
                   << covered_by;                                                         \
  } while (0)
