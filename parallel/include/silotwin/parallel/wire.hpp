// Bytes for a job's input and output (job_pool.hpp): integers, doubles (their exact bits), strings
// and whole time-series runs, in a fixed little-endian layout, so that what a worker computed
// arrives unchanged whichever process decodes it.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "silotwin/core/timeseries.hpp"

namespace silotwin::parallel {

class WireWriter {
 public:
  WireWriter& u64(std::uint64_t v);
  WireWriter& f64(double v);  // the double's bits, NaN payloads included
  WireWriter& str(std::string_view s);
  WireWriter& doubles(std::span<const double> v);
  const std::string& bytes() const { return out_; }
  std::string take() { return std::move(out_); }

 private:
  std::string out_;
};

// Reads what a WireWriter wrote, in the same order. RunError ("truncated message") if the bytes
// run out, and from expect_end() if some are left over: either is a mismatch of the two sides.
class WireReader {
 public:
  explicit WireReader(std::string_view bytes) : in_(bytes) {}
  std::uint64_t u64();
  double f64();
  std::string str();
  std::vector<double> doubles();
  void expect_end() const;

 private:
  std::string_view take(std::size_t n);
  std::string_view in_;
};

// A whole run (name, kind, columns with units and descriptions, files, info, numbers).
void WriteRun(WireWriter& w, const Run& run);
Run ReadRun(WireReader& r);

}  // namespace silotwin::parallel
